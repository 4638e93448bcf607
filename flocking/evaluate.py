"""Evaluate a trained run: ``python -m flocking.evaluate --run runs/<name> --episodes 10``.

Loads ``runs/<name>/policy.pt`` (written by ``python -m flocking.train``), runs it through the one
evaluation path of `flocking.evaluation` on each configuration (default: the report's seven, or
``--configs "10,20 30,50"``), and prints the success rate, flocking order and tracking distance
(mean ± std over episodes) beside the classical controllers on the same episodes (``--no-controllers``
leaves them out). It then records one episode of the policy (Figure 6.2's view; by default 30
robots among 50 obstacles) to ``runs/<name>/episode.rrd``.

A policy with per-robot parameters (``--independent`` in training) drives only flocks of its own
size; its other configurations are skipped with a note.

Every argument is checked before any work, each refusal naming its flag; a damaged ``policy.pt``,
or one beside another run's ``run.json``, is refused naming the file (`flocking.train.load_policy`).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from flocking.config import REPORT_CONFIGURATIONS, FlockingConfig
from flocking.evaluation import (
    EVALUATION_SEED,
    VALIDATION_SEED,
    Evaluation,
    PolicyActor,
    compare,
    evaluate,
    evaluate_controllers,
    format_table,
)

__all__ = ["actor_for_run", "main"]


def actor_for_run(run: str | Path, deterministic: bool | None = None) -> tuple[PolicyActor, dict]:
    """The run's trained policy as an evaluation actor, and the run's description (run.json).

    ``deterministic=None`` (the tables' rule) acts with the policy's expected behaviour: the
    Gaussian MLP with its mean action; the categorical attention policy by sampling, because its
    argmax collapses a choice between neighbouring directions of A_i,d onto one of them, while
    sampling realises their average over steps (in our runs argmax lowered flocking order and
    tracking on every configuration tried). ``True``/``False`` force the mode or sampling.
    """
    from flocking.train import (
        RunError,
        TrainConfig,
        flocking_from_description,
        load_policy,
        make_base,
        reward_from_description,
    )

    policy, desc = load_policy(run)
    try:
        train = desc["train"]
        TrainConfig.from_dict(train)  # a training run's description, or damaged
        flock = flocking_from_description(desc)
        reward_from_description(desc, flock.n_agents, flock.n_obstacles)
    except (KeyError, TypeError, ValueError) as exc:
        raise RunError(
            f"{Path(run) / 'policy.pt'} is damaged: its description is not a training run's "
            f"({type(exc).__name__}: {exc}); retrain the run"
        ) from None

    def reward(config: FlockingConfig) -> Any:
        """The run's own training reward as its run.json records it (scheme, constants,
        coefficients, energies, form) for ``config``'s robots and obstacles, so the return
        reported is the return it trained on, whatever today's defaults are."""
        return reward_from_description(desc, config.n_agents, config.n_obstacles)

    attention = train["policy"] == "attention"
    if deterministic is None:
        deterministic = not attention
    options = {}
    if train.get("base", "none") != "none":  # a residual policy corrects its training's controller
        options = {
            "base": make_base(train["base"], flock),
            "residual_bound": train["residual_bound"],
        }
    actor = PolicyActor(
        policy,
        "discrete" if attention else "continuous",
        "neighbourhood" if attention else "vector",
        reward=reward,
        deterministic=deterministic,
        env_options=options,
    )
    return actor, desc


def parse_configs(text: str, flag: str = "--configs") -> tuple[tuple[int, int], ...]:
    """``"all"`` or ``"5,10 30,50"`` -> ((5, 10), (30, 50)): robots >= 1, obstacles >= 0; a
    refusal (SystemExit) names ``flag``."""
    if text == "all":
        return REPORT_CONFIGURATIONS
    try:
        out = tuple(tuple(int(x) for x in c.split(",")) for c in text.split())
    except ValueError:
        out = ()
    if not out or any(len(c) != 2 or c[0] < 1 or c[1] < 0 for c in out):
        raise SystemExit(
            f"{flag} must be 'all' or robots,obstacles pairs like '10,20 30,50' (robots >= 1, "
            f"obstacles >= 0), got {text!r}"
        )
    return out  # type: ignore[return-value]


def parse_record(text: str) -> tuple[int, int] | None:
    """``--record``: ``"none"`` or one robots,obstacles pair like ``"30,50"``."""
    if text == "none":
        return None
    try:
        n, o = (int(x) for x in text.split(","))
    except ValueError:
        n, o = 0, -1
    if n < 1 or o < 0:
        raise SystemExit(
            f"--record must be 'none' or one robots,obstacles pair like '30,50' (robots >= 1, "
            f"obstacles >= 0), got {text!r}"
        )
    return n, o


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m flocking.evaluate", description=__doc__.split("\n")[0]
    )
    p.add_argument("--run", required=True, help="a run directory (runs/<name> or results/<name>)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--configs", default="all", help="'all' or e.g. '10,20 30,50'")
    p.add_argument("--steps", type=int, default=None, help="steps per episode (default T = 500)")
    p.add_argument("--seed", type=int, default=EVALUATION_SEED)
    p.add_argument(
        "--validation",
        action="store_true",
        help=f"the validation episodes (seed {VALIDATION_SEED}), for choosing designs",
    )
    p.add_argument("--no-controllers", action="store_true")
    p.add_argument(
        "--act",
        choices=("default", "mode", "sample"),
        default="default",
        help="mode, sampling, or the tables' rule (MLP: mean; attention: sample)",
    )
    p.add_argument("--record", default="30,50", help="configuration to record, or 'none'")
    p.add_argument("--record-steps", type=int, default=300)
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args(argv)
    # every argument is checked before any work, each refusal naming its own flag
    try:
        configs = parse_configs(args.configs)
        record = parse_record(args.record)
    except SystemExit as exc:
        p.error(str(exc.code))
    for flag, value in (
        ("--episodes", args.episodes),
        ("--steps", args.steps),
        ("--record-steps", args.record_steps),
        ("--threads", args.threads),
    ):
        if value is not None and value < 1:
            p.error(f"{flag} must be >= 1, got {value}")
    run = Path(args.run)
    if not run.is_dir():
        p.error(f"--run {run}: no such directory")
    if not (run / "policy.pt").is_file():
        p.error(f"--run {run}: no policy.pt there (the run has not finished, or is not a run)")
    if args.validation:
        args.seed = VALIDATION_SEED
    if args.threads:
        torch.set_num_threads(args.threads)
    from flocking.train import RunError

    try:
        actor, desc = actor_for_run(
            run, deterministic={"default": None, "mode": True, "sample": False}[args.act]
        )
    except RunError as exc:  # a damaged policy.pt, or one beside another run's run.json
        p.error(f"--run {run}: {exc}")
    train = desc["train"]
    if not train.get("shared", True):
        own = (train["agents"], train["obstacles"])
        skipped = [c for c in configs if c[0] != train["agents"]]
        configs = tuple(c for c in configs if c[0] == train["agents"]) or (own,)
        if skipped:
            print(f"per-robot parameters for {train['agents']} robots: skipping {skipped}")
    name = run.name
    results: list[Evaluation] = evaluate(
        {name: actor}, configs, episodes=args.episodes, steps=args.steps, seed=args.seed
    )
    if not args.no_controllers:
        results = (
            evaluate_controllers(
                configurations=configs,
                episodes=args.episodes,
                steps=args.steps,
                seed=args.seed,
                verbose=False,
            )
            + results
        )
        results = compare(results)
    print(
        format_table(
            results,
            notes={
                name: f"{train['scheme']} scheme, {train['policy']} policy, seed {train['seed']}"
            },
        )
    )
    if record is not None:
        from flocking.render import record_episode

        n, o = record
        config = replace(FlockingConfig(), n_agents=n, n_obstacles=o)
        if train.get("shared", True) or n == train["agents"]:
            path = record_episode(
                run / "episode.rrd", actor, config, steps=args.record_steps, seed=args.seed
            )
            print(f"recorded {path} ({n} robots, {o} obstacles, {args.record_steps} steps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
