"""Tables 6.1 and 6.2 (and the tracking distance) from real runs: ``python -m flocking.tables``.

Rows, for the report's seven (robots, obstacles) configurations:

- the report's published PPO-AA and simple-method rows, labelled as the report's data;
- the classical controllers (Reynolds, Olfati-Saber), computed now;
- our learned methods (`METHODS`): the simple method (§5.1) with the report's constants and with
  ours, our PPO-AA (Gibbs rewards, action-attention policy, §5.2) with the report's energy
  coefficients and with ours, and PPO-AA with a centralised critic (CTDE, Chapter 7).

Every learned row is an evaluation run of trained checkpoints — never a typed number: by default
the checkpoints shipped in ``results/`` (each directory holds ``policy.pt``, ``run.json``,
``metrics.csv`` and ``command.txt``, the exact command that produced it); ``--train`` regenerates
them all from scratch into ``--runs`` first. A shared policy is trained on a mix of configurations
(`TRAIN_CONFIGURATIONS`, one round of episodes each in turn) and evaluated on all seven (it drives
flocks of any size). Every row meets
the same evaluation episodes (``flocking.evaluation.EVALUATION_SEED``, never used in training);
the Gaussian MLP acts with its mean action, the categorical attention policy by sampling
(``flocking.evaluate.actor_for_run`` says why).

The training jobs (method × seed) are independent: ``--workers N`` runs them as Ray tasks on a local
Ray instance (``--address`` joins an existing cluster); without ``--workers`` they run one after
another in this process. Evaluation is parallelised the same way.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import shutil
import sys
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import torch

from flocking.config import REPORT_CONFIGURATIONS, FlockingConfig
from flocking.evaluation import (
    EVALUATION_SEED,
    EpisodeMetrics,
    Evaluation,
    compare,
    evaluate_controllers,
    format_table,
    rollout,
    summarise,
)

__all__ = ["METHODS", "Method", "evaluate_runs", "main", "run_job", "train_jobs"]

RESULTS = Path(__file__).resolve().parent.parent / "results"
METRICS = tuple(f.name for f in fields(EpisodeMetrics))  # success, order, tracking, returns
# One shared policy per run, trained on these configurations in turn (flocking.train --mix).
TRAIN_CONFIGURATIONS: tuple[tuple[int, int], ...] = ((10, 20), (30, 50))


@dataclass(frozen=True)
class Method:
    """A learned row: its name, the `flocking.train` arguments and the training seeds."""

    name: str
    args: tuple[str, ...]
    seeds: tuple[int, ...] = (0, 1, 2)
    train_on: tuple[tuple[int, int], ...] = TRAIN_CONFIGURATIONS
    budget: float | None = None  # agent-steps per run; None: the tables' --budget

    def run_name(self, seed: int) -> str:
        slug = self.name.lower()
        for a, b in ((" ", "_"), ("(", ""), (")", ""), (",", ""), ("+", "plus"), ("-", "")):
            slug = slug.replace(a, b)
        return f"{slug}_s{seed}"

    def command(self, seed: int, runs: str, budget: float, envs: int) -> list[str]:
        (n, o), *_ = self.train_on
        sizes = ["--agents", str(n), "--obstacles", str(o)]
        if len(self.train_on) > 1:
            sizes = ["--mix", " ".join(f"{a},{b}" for a, b in self.train_on)]
        return [
            sys.executable,
            "-m",
            "flocking.train",
            *self.args,
            *sizes,
            "--seed",
            str(seed),
            "--envs",
            str(envs),
            "--agent-steps",
            f"{self.budget if self.budget is not None else budget:g}",
            "--threads",
            "1",
            "--name",
            self.run_name(seed),
            "--runs",
            runs,
        ]


METHODS: tuple[Method, ...] = (
    Method(
        "Simple method (ours, report constants)",
        ("--scheme", "simple", "--policy", "mlp", "--simple-constants", "report"),
        seeds=(0,),
    ),
    Method(
        "Simple method (ours, tuned)",
        ("--scheme", "simple", "--policy", "mlp", "--simple-constants", "tuned"),
    ),
    Method(
        "PPO-AA (ours, report coefficients)",
        ("--scheme", "gibbs", "--policy", "attention", "--coefficients", "report"),
        seeds=(0,),
    ),
    Method(
        "PPO-AA (ours, tuned)",
        ("--scheme", "gibbs", "--policy", "attention", "--coefficients", "tuned"),
    ),
    Method(
        "PPO-AA + central critic (ours)",
        (
            "--scheme",
            "gibbs",
            "--policy",
            "attention",
            "--coefficients",
            "tuned",
            "--critic",
            "central",
        ),
    ),
    # Issue 21: Reynolds plus a learned, bounded correction (flocking.train --base reynolds),
    # trained with PPO on the tuned Gibbs reward. The design (no entropy bonus, σ0 = 0.1,
    # velocity matching c_k = 0.5) was chosen one change at a time on the validation episodes;
    # the ablation table is in the note.
    Method(
        "Residual Reynolds (ours)",
        (
            "--scheme",
            "gibbs",
            "--policy",
            "mlp",
            "--coefficients",
            "tuned",
            "--base",
            "reynolds",
            "--init-std",
            "0.1",
            "--ppo",
            "ent_coef=0.0",
            "--gibbs",
            "c_k=0.5",
        ),
        budget=6e6,
    ),
)


def run_job(argv: list[str]) -> dict[str, Any]:
    """Train one run in this process (``argv`` as for ``python -m flocking.train``)."""
    from flocking.train import main as train_main

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    code = train_main(argv)
    return {"argv": argv, "code": code, "seconds": time.perf_counter() - t0}


def _evaluate_job(
    run: str,
    configurations: list[tuple[int, int]],
    episodes: int,
    seed: int,
    steps: int | None = None,
) -> dict[str, Any]:
    """Evaluate one run's policy on each configuration; plain lists, so Ray can return it."""
    torch.set_num_threads(1)
    from flocking.evaluate import actor_for_run

    actor, _ = actor_for_run(run)
    base = FlockingConfig()
    out = {}
    for n, o in configurations:
        config = replace(base, n_agents=n, n_obstacles=o)
        m = rollout(actor, config, episodes, steps=steps, seed=seed)
        out[f"{n},{o}"] = {k: getattr(m, k).tolist() for k in METRICS}
    return out


def _map(fn: Any, jobs: list[tuple], workers: int | None, address: str | None) -> list[Any]:
    """Run ``fn(*job)`` for every job: in-process, or as Ray tasks (one CPU each)."""
    if not workers:
        return [fn(*job) for job in jobs]
    import ray

    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=workers, include_dashboard=False)
    remote = ray.remote(num_cpus=1)(fn)
    return ray.get([remote.remote(*job) for job in jobs])


def train_jobs(
    methods: tuple[Method, ...],
    runs: str,
    budget: float,
    envs: int,
    workers: int | None = None,
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Train every (method, seed) run into ``runs``; returns each job's argv, exit code, seconds."""
    runs = str(Path(runs).resolve())  # Ray workers need not share this process's directory
    jobs = []
    for m in methods:
        for s in m.seeds:
            jobs.append((m.command(s, runs, budget, envs)[3:],))
    results = _map(run_job, jobs, workers, address)
    for r in results:
        if r["code"] != 0:
            raise RuntimeError(f"training failed: {shlex.join(r['argv'])}")
    return results


def evaluate_runs(
    methods: tuple[Method, ...],
    runs: str | Path,
    configurations: tuple[tuple[int, int], ...] = REPORT_CONFIGURATIONS,
    episodes: int = 10,
    seed: int = EVALUATION_SEED,
    workers: int | None = None,
    address: str | None = None,
    steps: int | None = None,
) -> tuple[list[Evaluation], dict[str, str]]:
    """Each method's rows (episodes pooled over its seeds) and a note on its budget and seeds."""
    runs = Path(runs)
    jobs, owners = [], []
    for m in methods:
        for s in m.seeds:
            path = runs / m.run_name(s)
            if not (path / "policy.pt").exists():
                raise FileNotFoundError(
                    f"{path}/policy.pt is missing: train it (python -m flocking.tables --train)"
                )
            jobs.append((str(path.resolve()), list(configurations), episodes, seed, steps))
            owners.append((m, s, path))
    outs = _map(_evaluate_job, jobs, workers, address)
    results: list[Evaluation] = []
    notes: dict[str, str] = {}
    for m in methods:
        mine = [(out, path) for out, (mm, _, path) in zip(outs, owners, strict=True) if mm is m]
        for n, o in configurations:
            metrics = [
                EpisodeMetrics(*(torch.tensor(out[f"{n},{o}"][k]) for k in METRICS))
                for out, _ in mine
            ]
            results.append(
                summarise(m.name, n, o, metrics, steps or FlockingConfig().episode_length)
            )
        steps, secs = [], []
        for _, path in mine:
            rows = (path / "metrics.csv").read_text().splitlines()
            last = dict(zip(rows[0].split(","), rows[-1].split(","), strict=False))
            steps.append(float(last["agent_steps"]))
            secs.append(float(last["wall_s"]))
        sizes = " + ".join(f"({n}, {o})" for n, o in m.train_on)
        notes[m.name] = (
            f"trained on {sizes}, seeds {list(m.seeds)}, "
            f"{sum(steps) / len(steps) / 1e6:.1f}M agent-steps and "
            f"{sum(secs) / len(secs) / 60:.1f} min per seed (1 CPU thread)"
        )
    return results, notes


def ship(methods: tuple[Method, ...], runs: str | Path, dest: Path = RESULTS, **cmd: Any) -> None:
    """Copy each run's small final files (policy, config, metrics, curves) into ``dest``."""
    for m in methods:
        for s in m.seeds:
            src = Path(runs) / m.run_name(s)
            out = dest / m.run_name(s)
            out.mkdir(parents=True, exist_ok=True)
            for f in ("policy.pt", "run.json", "metrics.csv", "training.rrd"):
                if (src / f).exists():
                    shutil.copy2(src / f, out / f)
            argv = m.command(s, "runs", **cmd)
            (out / "command.txt").write_text(shlex.join(["python", *argv[1:]]) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m flocking.tables", description=__doc__.split("\n")[0]
    )
    p.add_argument("--train", action="store_true", help="regenerate every checkpoint first")
    p.add_argument("--workers", type=int, default=None, help="Ray tasks in parallel")
    p.add_argument("--address", default=None, help="an existing Ray cluster")
    p.add_argument(
        "--runs", default=None, help="checkpoints (default: results/, or runs/tables with --train)"
    )
    p.add_argument("--out", default="runs/tables", help="where tables.txt and tables.json go")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--budget", type=float, default=4e6, help="agent-steps per training run")
    p.add_argument("--envs", type=int, default=32)
    p.add_argument("--methods", nargs="*", default=None, help="substrings of method names")
    p.add_argument("--configs", default="all", help="'all' or e.g. '10,20 30,50'")
    p.add_argument(
        "--ship", action="store_true", help="copy the trained runs and tables.txt into results/"
    )
    args = p.parse_args(argv)
    from flocking.evaluate import parse_configs

    methods = METHODS
    if args.methods:
        methods = tuple(m for m in METHODS if any(s in m.name for s in args.methods))
        if not methods:
            p.error(
                f"--methods {' '.join(args.methods)!r} matches no method; the methods are: "
                + "; ".join(m.name for m in METHODS)
            )
    configs = parse_configs(args.configs)
    runs = args.runs or ("runs/tables" if args.train else str(RESULTS))
    t0 = time.perf_counter()
    if args.train:
        print(f"training {sum(len(m.seeds) for m in methods)} runs into {runs}", flush=True)
        train_jobs(methods, runs, args.budget, args.envs, args.workers, args.address)
        print(f"trained in {(time.perf_counter() - t0) / 60:.1f} min", flush=True)
        if args.ship:
            ship(methods, runs, budget=args.budget, envs=args.envs)
    t1 = time.perf_counter()
    controllers = evaluate_controllers(
        configurations=configs, episodes=args.episodes, verbose=False
    )
    learned, notes = evaluate_runs(
        methods, runs, configs, args.episodes, workers=args.workers, address=args.address
    )
    rows = compare(controllers + learned)
    text = "\n".join(
        [
            format_table(rows, notes=notes),
            "Our simulator is not the report's modified VMAS (same constants where the report "
            "gives them, see flocking.config);\nthe report's rows are its published data, not "
            "rerun here. Reproducibility across CPUs: a crowd of robots is chaotic, so a 1-ulp\n"
            "difference in one square root (another CPU's vector code) grows into another "
            "trajectory; on another x86-64 CPU the shipped\ntables reproduced to about 0.03 in "
            "order and 0.14 m in tracking, inside the 95 % intervals (issue 24).",
            f"evaluation took {(time.perf_counter() - t1) / 60:.1f} min"
            + (
                f", the whole regeneration {(time.perf_counter() - t0) / 60:.1f} min"
                if args.train
                else ""
            ),
        ]
    )
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "tables.txt").write_text(text + "\n")
    (out / "tables.json").write_text(json.dumps([dataclasses.asdict(r) for r in rows], indent=1))
    print(f"wrote {out / 'tables.txt'} and {out / 'tables.json'}")
    if args.ship:  # the shipped tables beside the shipped checkpoints
        (RESULTS / "tables.txt").write_text(text + "\n")
        print(f"wrote {RESULTS / 'tables.txt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
