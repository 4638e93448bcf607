"""Search a learned flock's design on evaluation metrics: ``python -m flocking.tune``.

Issue 21: training return is not what the tables judge (a policy can earn more of a reward and
flock worse), so each trial here is scored on the tables' metrics, on the *validation* episodes
(`flocking.evaluation.VALIDATION_SEED`), which neither training (seeds below
`EVALUATION_SEED`) nor the tables (`EVALUATION_SEED`) use::

    score = mean over the validation configurations of
            4 Φ_s + Φ_coh + Φ_order − 0.5 · tracking (m)

Success is weighted most because a collision is the one failure the report counts (Definition
6.1; the goals ask Φ_s ≥ 0.99), cohesion and order say whether the robots flock, and tracking
(half a point per metre) keeps the flock on the target without letting it dominate.

The searcher is Ray Tune with Optuna's TPE sampler (`OptunaSearch`) and ASHA early stopping
(`ASHAScheduler`): each trial trains in ``--chunks`` pieces of its budget (``flocking.train``
resumes from its checkpoint), is scored after each, and ASHA stops the trials that trail at the
same budget. It runs on this machine's cores (``--workers``, one CPU and one torch thread each)
or joins a cluster (``--address``). Trials and their results go under ``--out`` (``runs/tune/``):
one training run per trial, ``trials.csv`` (each trial's parameters, score and metrics at its
last report) and ``best.json``.

The search space (`SPACE`) is the residual policy's (``flocking.train --base reynolds``): the
knobs the one-at-a-time ablations of issue 21 found to matter (entropy bonus, exploration noise,
the Gibbs reward's velocity-matching weight c_k and alignment energy, the correction's bound,
the learning rate). Install the search's libraries with ``make tune`` (the ``tune`` extra:
``ray[tune]``, ``optuna``); the trial itself (`run_trial`, `score`) needs neither.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from flocking.config import FlockingConfig
from flocking.evaluation import VALIDATION_SEED, Evaluation, rollout, summarise

__all__ = ["SPACE", "Param", "main", "run_trial", "score", "trial_config"]

VALIDATION_CONFIGURATIONS: tuple[tuple[int, int], ...] = ((10, 20), (30, 50))


@dataclass(frozen=True)
class Param:
    """One searched setting: a float range (``log`` for a log-uniform one) or choices."""

    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple[Any, ...] = ()

    def __post_init__(self) -> None:
        if self.choices:
            return
        if self.low is None or self.high is None or not self.low < self.high:
            raise ValueError(f"a range needs low < high, got {self.low}, {self.high}")
        if self.log and self.low <= 0:
            raise ValueError(f"a log range needs low > 0, got {self.low}")


SPACE: dict[str, Param] = {
    "ent_coef": Param(choices=(0.0, 1e-3, 1e-2)),
    "init_std": Param(0.05, 0.5, log=True),
    "residual_bound": Param(0.25, 1.5),
    "learning_rate": Param(1e-4, 1e-3, log=True),
    "c_k": Param(0.05, 2.0, log=True),
    "alignment_energy": Param(choices=(0.0, 0.1, 0.3)),
}


def trial_config(params: dict[str, Any], budget: float, seed: int = 0, **overrides: Any):
    """The `flocking.train.TrainConfig` of one trial: the residual policy on the tuned Gibbs
    reward, trained on (10, 20) and (30, 50) in turn, with ``params`` (names of `SPACE`);
    ``overrides`` replace other TrainConfig fields (tests shrink the run with them)."""
    from flocking.train import TrainConfig

    unknown = set(params) - set(SPACE)
    if unknown:
        raise ValueError(f"unknown parameters {sorted(unknown)}; the space is {sorted(SPACE)}")
    gibbs = {k: float(params[k]) for k in ("c_k", "alignment_energy") if k in params}
    ppo = {k: float(params[k]) for k in ("ent_coef", "learning_rate") if k in params}
    fields: dict[str, Any] = dict(
        scheme="gibbs",
        policy="mlp",
        coefficients="tuned",
        base="reynolds",
        mix=((10, 20), (30, 50)),
        seed=seed,
        n_envs=32,
        agent_steps=int(budget),
        checkpoint_every=1,
        init_std=float(params.get("init_std", 0.3)),
        residual_bound=float(params.get("residual_bound", 1.0)),
        gibbs=gibbs,
    )
    fields["ppo"] = {**ppo, **overrides.pop("ppo", {})}
    fields.update(overrides)
    return TrainConfig(**fields)


def score(results: list[Evaluation]) -> float:
    """The objective (module docstring): mean of 4 Φ_s + Φ_coh + Φ_order − 0.5 tracking.

    >>> from flocking.evaluation import Evaluation
    >>> cell = Evaluation("x", 10, 20, 8, 300, 1.0, 0.0, 0.8, 0.0, 0.5, 0.0, 1, 0.9, 0.0)
    >>> round(score([cell]), 6)                 # 4 + 0.9 + 0.8 − 0.25
    5.45
    """
    if not results:
        raise ValueError("score needs at least one evaluation")
    terms = []
    for r in results:
        order = 0.0 if math.isnan(r.order_mean) else r.order_mean
        terms.append(4 * r.success_mean + r.cohesion_mean + order - 0.5 * r.tracking_mean)
    return sum(terms) / len(terms)


def validate(
    run: str | Path,
    episodes: int,
    steps: int | None,
    configurations: tuple[tuple[int, int], ...] = VALIDATION_CONFIGURATIONS,
) -> list[Evaluation]:
    """The run's policy on the validation episodes of ``configurations``."""
    from flocking.evaluate import actor_for_run

    actor, _ = actor_for_run(run)
    out = []
    for n, o in configurations:
        config = replace(FlockingConfig(), n_agents=n, n_obstacles=o)
        m = rollout(actor, config, episodes, steps=steps, seed=VALIDATION_SEED)
        out.append(summarise("trial", n, o, [m], steps or config.episode_length))
    return out


def run_trial(
    params: dict[str, Any],
    out_dir: str | Path,
    *,
    budget: float,
    chunks: int = 3,
    episodes: int = 8,
    steps: int | None = 300,
    report: Any = None,
    configurations: tuple[tuple[int, int], ...] = VALIDATION_CONFIGURATIONS,
    **overrides: Any,
) -> dict[str, float]:
    """Train one trial in ``chunks`` pieces (resuming), scoring it after each on the validation
    episodes; ``report(metrics)`` receives each piece's metrics (Ray Tune's ``tune.report``, or
    None). Returns the last metrics: score, then each configuration's four metrics.
    ``overrides`` go to `trial_config`."""
    from flocking.train import iterations, train

    cfg = trial_config(params, budget, **overrides)
    out = Path(out_dir)
    total = iterations(cfg)
    per_round = cfg.episode_length // cfg.ppo_config().n_steps
    per_chunk = max(1, math.ceil(total / chunks / per_round)) * per_round  # whole rounds
    metrics: dict[str, float] = {}
    done = 0
    while done < total:
        train(cfg, out, log=lambda _: None, stop_after=per_chunk, snapshot=True)
        done = min(done + per_chunk, total)
        results = validate(out, episodes, steps, configurations)
        metrics = {"score": score(results), "iterations": float(done)}
        for r in results:
            key = f"{r.n_agents}x{r.n_obstacles}"
            for name in ("success", "cohesion", "order", "tracking"):
                metrics[f"{name}_{key}"] = getattr(r, f"{name}_mean")
        if report is not None:
            report(metrics)
    return metrics


def _sample_space():
    from ray import tune

    out = {}
    for name, p in SPACE.items():
        if p.choices:
            out[name] = tune.choice(list(p.choices))
        elif p.log:
            out[name] = tune.loguniform(p.low, p.high)
        else:
            out[name] = tune.uniform(p.low, p.high)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m flocking.tune", description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--budget", type=float, default=2e6, help="agent-steps per trial")
    p.add_argument("--chunks", type=int, default=3, help="scored pieces of a trial (ASHA rungs)")
    p.add_argument("--episodes", type=int, default=8, help="validation episodes per configuration")
    p.add_argument("--steps", type=int, default=300, help="steps per validation episode")
    p.add_argument("--workers", type=int, default=2, help="trials at once on this machine")
    p.add_argument("--address", default=None, help="an existing Ray cluster (ray://host:10001)")
    p.add_argument("--out", default="runs/tune")
    p.add_argument("--seed", type=int, default=0, help="the sampler's seed")
    args = p.parse_args(argv)
    for name in ("trials", "chunks", "episodes", "workers"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if not (math.isfinite(args.budget) and args.budget >= 1):
        p.error(f"--budget must be a finite number >= 1, got {args.budget}")
    try:
        import ray
        from ray import tune
        from ray.tune.schedulers import ASHAScheduler
        from ray.tune.search.optuna import OptunaSearch
    except ImportError as exc:
        print(
            f"flocking.tune needs Ray Tune and Optuna ({exc}); install them with `make tune` "
            "(pip install -e '.[tune]')",
            file=sys.stderr,
        )
        return 2
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.workers, include_dashboard=False)

    def trainable(config: dict[str, Any]) -> None:
        torch.set_num_threads(1)
        name = "trial_" + "_".join(f"{k}={config[k]:.3g}" for k in sorted(config))
        run_trial(
            config,
            out / "trials" / name,
            budget=args.budget,
            chunks=args.chunks,
            episodes=args.episodes,
            steps=args.steps,
            report=tune.report,
        )

    tuner = tune.Tuner(
        tune.with_resources(trainable, {"cpu": 1}),
        param_space=_sample_space(),
        tune_config=tune.TuneConfig(
            metric="score",
            mode="max",
            num_samples=args.trials,
            max_concurrent_trials=args.workers,
            search_alg=OptunaSearch(seed=args.seed),
            scheduler=ASHAScheduler(
                time_attr="training_iteration", max_t=args.chunks, grace_period=1
            ),
        ),
        run_config=tune.RunConfig(storage_path=str(out / "ray"), name="search", verbose=1),
    )
    grid = tuner.fit()
    rows = []
    for result in grid:
        if result.metrics is None or "score" not in result.metrics:
            continue
        row = {f"param_{k}": v for k, v in (result.config or {}).items()}
        row.update({k: v for k, v in result.metrics.items() if isinstance(v, int | float)})
        rows.append(row)
    rows.sort(key=lambda r: -r["score"])
    if rows:
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with (out / "trials.csv").open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys, restval="")
            w.writeheader()
            w.writerows(rows)
        (out / "best.json").write_text(json.dumps(rows[0], indent=1))
        print(f"{len(rows)} trials; best score {rows[0]['score']:.3f}:")
        print(json.dumps({k: v for k, v in rows[0].items() if k.startswith("param_")}, indent=1))
        print(f"wrote {out / 'trials.csv'} and {out / 'best.json'}")
    ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
