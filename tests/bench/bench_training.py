"""Benchmark: flocking training throughput (rollout + PPO update) and time to the (10, 20) goal.

Run by ``make bench`` (``.venv/bin/python tests/bench/bench_training.py``; ``--quick`` for a smoke
run, ``--threads N``). For the MLP policy on the simple scheme and the action-attention policy on
the Gibbs scheme, on (10 robots, 20 obstacles) with `flocking.train`'s default PPO settings, it
times a few whole PPO iterations (collect n_steps x n_envs steps, then the update epochs) after one
warm-up iteration and prints agent-steps per second (n_steps x n_envs x n_agents / seconds), at 32
and 64 environments, and the share of each iteration spent collecting.

It then reads the shipped runs' ``metrics.csv`` (``results/``) and prints, for each, the training
wall-clock and agent-steps at which the training episodes first reached the (10, 20) goal of the
learning issue (success >= 0.95 and flocking order >= 0.8; "-" where a run never did). Targets: >=
200k agent-steps/s for the MLP, >= 130k for attention, the goal within 10 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import torch

from flocking.train import EpisodeMetricsEnv, TrainConfig, build_policy, make_env
from rl.ppo import PPO

RESULTS = Path(__file__).resolve().parents[2] / "results"


def throughput(policy: str, n_envs: int, iterations: int) -> tuple[float, float]:
    cfg = TrainConfig(
        scheme="gibbs" if policy == "attention" else "simple",
        policy=policy,
        agents=10,
        obstacles=20,
        n_envs=n_envs,
    )
    torch.manual_seed(0)
    env = EpisodeMetricsEnv(make_env(cfg))
    net = build_policy(cfg, cfg.flocking_config())
    ppo = PPO(env, net, cfg.ppo_config(), total_iterations=1000)
    ppo.reset(seed=0)
    ppo.train_iteration()  # warm-up
    collect = total = 0.0
    for _ in range(iterations):
        t0 = time.perf_counter()
        rollout = ppo.collect()
        t1 = time.perf_counter()
        ppo.update(rollout)
        t2 = time.perf_counter()
        collect += t1 - t0
        total += t2 - t0
    steps = iterations * cfg.ppo_config().n_steps * n_envs * cfg.agents
    return steps / total, collect / total


def time_to_goal(path: Path) -> tuple[str, str]:
    with path.open() as f:
        for row in csv.DictReader(f):
            try:
                s, o = float(row["success"]), float(row["order"])
            except ValueError:
                continue
            if s >= 0.95 and o >= 0.8:
                return (
                    f"{float(row['wall_s']) / 60:.1f} min",
                    f"{float(row['agent_steps']) / 1e6:.1f}M",
                )
    return "-", "-"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    its = 1 if args.quick else 3
    print(f"training throughput on (10, 20), {args.threads} torch thread(s), rollout + update")
    print(f"{'policy':<28}{'envs':>6}{'agent-steps/s':>16}{'collect share':>15}{'target':>10}")
    for policy, target in (("mlp", 200e3), ("attention", 130e3)):
        for n_envs in (32,) if args.quick else (32, 64):
            sps, share = throughput(policy, n_envs, its)
            name = "MLP (simple scheme)" if policy == "mlp" else "attention (Gibbs scheme)"
            print(f"{name:<28}{n_envs:>6}{sps / 1e3:>14.1f}k{share:>14.0%}{target / 1e3:>9.0f}k")
    runs = sorted(RESULTS.glob("*/metrics.csv"))
    if runs:
        print("\ntime to the (10, 20) goal in training (success >= 0.95, order >= 0.8)")
        for path in runs:
            wall, steps = time_to_goal(path)
            print(f"  {path.parent.name:<48}{wall:>10}{steps:>8}")


if __name__ == "__main__":
    main()
