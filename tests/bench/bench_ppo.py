"""Benchmark: our PPO (rl.ppo) against Stable-Baselines3's PPO on CartPole-v1.

For each seed: environment steps and wall-clock seconds until the mean return of the last 20
finished episodes reaches 475, each run capped at a step budget (when the budget runs out first the
best 20-episode mean is shown instead). Three configurations, the same seeds:

* ``sb3``          -- ``stable_baselines3.PPO("MlpPolicy", "CartPole-v1")`` with all its defaults
                      (1 env, n_steps 2048, 10 epochs of minibatch 64, lr 3e-4, gamma 0.99,
                      lambda 0.95, no value clipping, 64x64 tanh MLP).
* ``ours-sb3-hp``  -- rl.ppo with SB3's hyperparameters (1 env, the same network size): the
                      like-for-like comparison of implementations and speed.
* ``ours-tuned``   -- rl.ppo with the configuration of tests/rl/test_ppo.py (8 envs x 32 steps,
                      20 epochs, lr 1e-3 annealed, gamma 0.98, lambda 0.8; rl-zoo's CartPole PPO).

Then a table of medians and the ratios to SB3. One torch thread everywhere (2-core machines). Our
PPO checks the target after each iteration; with one env the exact step at which the 20-episode
mean crossed is recovered from the episode lengths (with 8 envs it is the iteration's end, at most
255 steps late); the seconds are to the end of that iteration (SB3 stops at the exact step).

Run: ``.venv/bin/python tests/bench/bench_ppo.py`` (``--quick`` for a smoke run, ``--seeds 0 1``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from rl.ppo import PPO, GymVectorEnv, MLPActorCritic, PPOConfig

TARGET, WINDOW = 475.0, 20

SB3_HP = PPOConfig(
    n_steps=2048, n_minibatches=32, update_epochs=10, learning_rate=3e-4, anneal_lr=False,
    gamma=0.99, gae_lambda=0.95, clip_coef=0.2, clip_vloss=False, ent_coef=0.0, vf_coef=0.5,
    max_grad_norm=0.5, adam_eps=1e-5,
)  # fmt: skip
TUNED = PPOConfig(
    n_steps=32, n_minibatches=1, update_epochs=20, learning_rate=1e-3, gamma=0.98, gae_lambda=0.8
)


@dataclass
class Result:
    solved_at: int | None  # env steps when the 20-episode mean first reached TARGET
    seconds: float  # wall-clock to that point (or to the end of the budget)
    steps: int  # env steps taken
    best_mean: float


def _best_mean(returns: list[float]) -> float:
    if len(returns) < WINDOW:
        return float("nan")
    c = np.convolve(returns, np.ones(WINDOW) / WINDOW, mode="valid")
    return float(c.max())


def run_ours(cfg: PPOConfig, n_envs: int, seed: int, budget: int) -> Result:
    torch.manual_seed(seed)
    env = GymVectorEnv(
        gym.make_vec(
            "CartPole-v1",
            num_envs=n_envs,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        )  # fmt: skip
    )
    iterations = max(1, budget // (cfg.n_steps * n_envs))
    ppo = PPO(env, MLPActorCritic.for_env(env), cfg, total_iterations=iterations)
    ppo.reset(seed=seed)
    t0 = time.perf_counter()
    solved = None
    for _ in range(iterations):
        ppo.train_iteration()
        r = ppo.episode_returns
        if len(r) >= WINDOW and np.mean(r[-WINDOW:]) >= TARGET:
            solved = ppo.global_step
            break
    seconds = time.perf_counter() - t0
    if solved is not None and n_envs == 1:  # the exact step, as SB3's per-step callback sees it
        ends = np.cumsum(ppo.episode_lengths)  # one env from a reset: episode k ends at ends[k]
        means = np.convolve(ppo.episode_returns, np.ones(WINDOW) / WINDOW, mode="valid")
        solved = int(ends[WINDOW - 1 + int(np.argmax(means >= TARGET))])
    return Result(solved, seconds, ppo.global_step, _best_mean(ppo.episode_returns))


def run_sb3(seed: int, budget: int) -> Result:
    from stable_baselines3 import PPO as SB3PPO
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAtTarget(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []
            self.solved: int | None = None

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:  # the Monitor wrapper's record of a finished episode
                    self.returns.append(float(info["episode"]["r"]))
            if len(self.returns) >= WINDOW and np.mean(self.returns[-WINDOW:]) >= TARGET:
                self.solved = self.num_timesteps
                return False
            return True

    model = SB3PPO("MlpPolicy", "CartPole-v1", seed=seed, device="cpu", verbose=0)
    cb = StopAtTarget()
    t0 = time.perf_counter()
    model.learn(total_timesteps=budget, callback=cb)
    return Result(cb.solved, time.perf_counter() - t0, model.num_timesteps, _best_mean(cb.returns))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--budget", type=int, default=100_000, help="env steps per run (SB3 / 1 env)")
    ap.add_argument("--tuned-budget", type=int, default=100_000, help="env steps, ours-tuned")
    ap.add_argument("--quick", action="store_true", help="tiny budgets: a smoke run")
    args = ap.parse_args()
    torch.set_num_threads(1)
    budget, tuned_budget = (4096, 2048) if args.quick else (args.budget, args.tuned_budget)
    runners: dict[str, Callable[[int], Result]] = {
        "sb3": lambda s: run_sb3(s, budget),
        "ours-sb3-hp": lambda s: run_ours(SB3_HP, 1, s, budget),
        "ours-tuned": lambda s: run_ours(TUNED, 8, s, tuned_budget),
    }
    results: dict[str, list[Result]] = {k: [] for k in runners}
    print(f"CartPole-v1: env steps and seconds to a {WINDOW}-episode mean return of {TARGET:g}")
    print(f"{'config':<12} {'seed':>4} {'steps to 475':>13} {'seconds':>8} {'best mean':>10}")
    for name, fn in runners.items():
        for seed in args.seeds:
            r = fn(seed)
            results[name].append(r)
            at = f"{r.solved_at}" if r.solved_at is not None else f"> {r.steps}"
            print(
                f"{name:<12} {seed:>4} {at:>13} {r.seconds:>8.1f} {r.best_mean:>10.1f}", flush=True
            )

    def med(rs: list[Result], attr: str) -> float:
        if any(r.solved_at is None for r in rs):
            return float("nan")  # not every seed solved: no median to compare
        return statistics.median(getattr(r, attr) for r in rs)

    base_steps, base_s = med(results["sb3"], "solved_at"), med(results["sb3"], "seconds")
    print(f"\nmedians over seeds {args.seeds} (nan: some seed did not reach {TARGET:g})")
    print(
        f"{'config':<12} {'solved':>7} {'steps':>9} {'seconds':>8} {'steps/SB3':>10} {'s/SB3':>7}"
    )
    for name, rs in results.items():
        n_ok = sum(r.solved_at is not None for r in rs)
        steps, secs = med(rs, "solved_at"), med(rs, "seconds")
        print(
            f"{name:<12} {n_ok:>3}/{len(rs):<3} {steps:>9.0f} {secs:>8.1f} "
            f"{steps / base_steps:>10.2f} {secs / base_s:>7.2f}"
        )


if __name__ == "__main__":
    main()
