"""Benchmark: Stable-Baselines3's PPO learns our environments through the ecosystem's own clients.

1. The treasure hunt (Example 3.1) through ``make_vec_env("gibbs_marl:gibbs_marl/TreasureHunt-v0")``
   with no other arguments than the number of envs (SB3 asks for ``render_mode="rgb_array"``; the id's
   module prefix registers the env, no import needed). PPO's greedy policy is printed beside
   ``rl.policy_iteration``'s; the stated return is exact: the greedy policy's expected return from
   the start, by ``rl.finite_horizon_values`` over the episode's 10 steps, must equal the optimal
   policy's (0.5 would be the untruncated v*; the 10-step value is what the env pays).
2. Flocking through its PettingZoo view and supersuit's vector conversion
   (``pettingzoo_env_to_vec_env_v1`` then ``concat_vec_envs_v1(..., base_class="stable_baselines3")``):
   each robot is one SB3 env row, all sharing one policy (3 robots, no obstacles, T = 100, the
   simple reward). Stated return: the learned policy's mean per-robot episode return, over 32
   fresh seeded episodes of the batched ``FlockingEnv``, reaches ``FLOCK_TARGET`` = 20, where the
   zero action and uniformly random accelerations score below 0 (printed beside it; seed 0 on a
   loaded 2-core machine: PPO 60.1, zero -0.59, random -2.74, 127 s of training; seed 1: 66.7,
   -0.60, -4.93, 91 s).

supersuit 3.11's SB3 wrapper has no ``seed()``, so ``PPO(..., seed=s)`` fails on it
(``AttributeError: 'ConcatVecEnv' object has no attribute 'seed'``), and ``concat_vec_envs_v1``
copies the env by pickling, so unseeded copies replay the same episodes: the run seeds SB3 with
``set_random_seed`` and the copies through the inner ``ConcatVecEnv.reset(seed=s)`` (copy i gets
s + i).

One torch thread (shared 2-core machines). Run: ``.venv/bin/python tests/bench/bench_sb3.py``
(``--quick`` for a smoke run).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

TREASURE_STEPS, FLOCK_STEPS = 20_000, 60_000
FLOCK_TARGET = 20.0  # mean per-robot return over a 100-step episode


def treasure_hunt(steps: int, seed: int) -> bool:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import rl

    t0 = time.perf_counter()
    vec = make_vec_env("gibbs_marl:gibbs_marl/TreasureHunt-v0", n_envs=4, seed=seed)
    model = PPO("MlpPolicy", vec, n_steps=128, batch_size=128, seed=seed, verbose=0)
    model.learn(steps)
    seconds = time.perf_counter() - t0

    mdp = rl.treasure_hunt()
    learned, _ = model.predict(np.arange(mdp.n_states), deterministic=True)
    pi_ppo = np.eye(mdp.n_actions)[learned]
    _, pi_opt = rl.policy_iteration(mdp)
    v_ppo = rl.finite_horizon_values(mdp, pi_ppo)[0]
    v_opt = rl.finite_horizon_values(mdp, pi_opt)[0]
    print(f"treasure hunt: SB3 PPO, {steps} steps from 4 envs in {seconds:.1f} s (seed {seed})")
    print(f"  {'state':>6}  {'PPO':>6}  {'policy_iteration':>16}")
    terminal = mdp.terminal
    for s in range(mdp.n_states):
        mark = "  (terminal)" if terminal[s] else ""
        a, b = mdp.actions[learned[s]], mdp.actions[pi_opt[s].argmax()]
        print(f"  {mdp.states[s]!s:>6}  {a:>6}  {b:>16}{mark}")
    ok = bool(abs(v_ppo - v_opt) < 1e-9)
    print(
        f"  expected 10-step return from the start: PPO {v_ppo:.4f}, optimal {v_opt:.4f} "
        f"-> {'OK' if ok else 'NOT REACHED'}"
    )
    return ok


def _flock_return(cfg, act, episodes: int, seed: int) -> float:
    """Mean per-robot episode return of ``act(obs [E, N, 18]) -> [E, N, 2]`` over one batch."""
    from flocking.env import FlockingEnv

    env = FlockingEnv(cfg, n_envs=episodes, seed=seed)
    obs, _ = env.reset(seed=seed)
    total = torch.zeros(episodes, cfg.n_agents)
    for _ in range(cfg.episode_length):
        obs, rew, _, _, _ = env.step(act(obs))
        total += rew
    return float(total.mean())


def flocking(steps: int, seed: int) -> bool:
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    from flocking.config import FlockingConfig
    from flocking.pettingzoo_env import FlockingParallelEnv

    cfg = FlockingConfig(n_agents=3, n_obstacles=0, episode_length=100)
    t0 = time.perf_counter()
    markov = ss.pettingzoo_env_to_vec_env_v1(FlockingParallelEnv(cfg, seed=seed))
    vec = ss.concat_vec_envs_v1(markov, 4, num_cpus=0, base_class="stable_baselines3")
    vec.venv.reset(seed=seed)  # its copies are pickled clones, one generator state: seed i + s each
    set_random_seed(seed)
    model = PPO("MlpPolicy", vec, n_steps=256, batch_size=256, verbose=0)
    model.learn(steps)
    seconds = time.perf_counter() - t0

    def learned(obs: torch.Tensor) -> torch.Tensor:
        flat = obs.reshape(-1, obs.shape[-1]).numpy()
        a, _ = model.predict(flat, deterministic=True)
        return torch.as_tensor(a, dtype=torch.float32).reshape(*obs.shape[:2], 2)

    g = torch.Generator().manual_seed(seed)
    policies = {
        "zero action": lambda obs: torch.zeros(*obs.shape[:2], 2),
        "random": lambda obs: torch.rand(*obs.shape[:2], 2, generator=g) * 6 - 3,
        "SB3 PPO": learned,
    }
    eval_seed = 10_000 + seed  # episodes the training never saw
    returns = {k: _flock_return(cfg, f, 32, eval_seed) for k, f in policies.items()}
    print(
        f"flocking ({cfg.n_agents} robots, {cfg.n_obstacles} obstacles, T = "
        f"{cfg.episode_length}): SB3 PPO through supersuit, {steps} steps "
        f"({vec.num_envs} robot rows) in {seconds:.1f} s (seed {seed})"
    )
    for k, v in returns.items():
        print(f"  {k:>12}: mean per-robot episode return {v:9.3f}  (32 episodes)")
    best_baseline = max(returns["zero action"], returns["random"])
    ok = returns["SB3 PPO"] >= FLOCK_TARGET > best_baseline
    print(f"  stated: PPO >= {FLOCK_TARGET} > both baselines -> {'OK' if ok else 'NOT REACHED'}")
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run (too short to learn)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    scale = 0.1 if args.quick else 1.0
    ok_th = treasure_hunt(int(TREASURE_STEPS * scale), args.seed)
    ok_fl = flocking(int(FLOCK_STEPS * scale), args.seed)
    if not args.quick and not (ok_th and ok_fl):
        raise SystemExit("bench_sb3: a stated return was not reached")


if __name__ == "__main__":
    main()
