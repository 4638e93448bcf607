"""Evaluate a trained run: ``python -m flocking.evaluate --run runs/<name> --episodes 10``.

Loads ``runs/<name>/policy.pt`` (written by ``python -m flocking.train``), runs it through the one
evaluation path of `flocking.evaluation` on each configuration (default: the report's seven, or
``--configs "10,20 30,50"``), and prints the success rate, flocking order and tracking distance
(mean ± std over episodes) beside the classical controllers on the same episodes (``--no-controllers``
leaves them out). It then records one episode of the policy (Figure 6.2's view; by default 30
robots among 50 obstacles) to ``runs/<name>/episode.rrd``.

A policy with per-robot parameters (``--independent`` in training) drives only flocks of its own
size; its other configurations are skipped with a note.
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
    from flocking.train import TrainConfig, load_policy, make_base, make_reward

    policy, desc = load_policy(run)
    train = desc["train"]
    cfg = TrainConfig.from_dict(train)

    def reward(config: FlockingConfig) -> Any:
        """The run's own training reward (scheme, constants, coefficients, energies, form) for
        ``config``'s robots and obstacles, so the return column is the return it trained on."""
        return make_reward(
            cfg,
            replace(
                cfg.flocking_config(), n_agents=config.n_agents, n_obstacles=config.n_obstacles
            ),
        )

    attention = train["policy"] == "attention"
    if deterministic is None:
        deterministic = not attention
    options = {}
    if train.get("base", "none") != "none":  # a residual policy corrects its training's controller
        options = {
            "base": make_base(train["base"], FlockingConfig(**desc["flocking"])),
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


def parse_configs(text: str) -> tuple[tuple[int, int], ...]:
    """``"all"`` or ``"5,10 30,50"`` -> ((5, 10), (30, 50))."""
    if text == "all":
        return REPORT_CONFIGURATIONS
    try:
        out = tuple(tuple(int(x) for x in c.split(",")) for c in text.split())
    except ValueError:
        out = ()
    if not out or any(len(c) != 2 for c in out):
        raise SystemExit(f"--configs must be 'all' or pairs like '10,20 30,50', got {text!r}")
    return out  # type: ignore[return-value]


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
    if args.validation:
        args.seed = VALIDATION_SEED
    if args.threads:
        torch.set_num_threads(args.threads)
    run = Path(args.run)
    actor, desc = actor_for_run(
        run, deterministic={"default": None, "mode": True, "sample": False}[args.act]
    )
    train = desc["train"]
    configs = parse_configs(args.configs)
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
    if args.record != "none":
        from flocking.render import record_episode

        (n, o), *_ = parse_configs(args.record)
        config = replace(FlockingConfig(), n_agents=n, n_obstacles=o)
        if train.get("shared", True) or n == train["agents"]:
            path = record_episode(
                run / "episode.rrd", actor, config, steps=args.record_steps, seed=args.seed
            )
            print(f"recorded {path} ({n} robots, {o} obstacles, {args.record_steps} steps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
