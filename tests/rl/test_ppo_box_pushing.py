"""rl.ppo is general: it trains the box-pushing Dec-POMDP of Chapter 4 (two robots, shared policy)
through a small torch adapter with Gymnasium's SAME_STEP autoreset, like CartPole and FlockingEnv."""

from __future__ import annotations

import math

import numpy as np
import torch
from gymnasium import spaces

from rl.envs.box_pushing import BoxPushingBatch
from rl.ppo import PPO, MLPActorCritic, PPOConfig


class TorchBoxPushing:
    """``BoxPushingBatch`` as a TorchVecEnv: one-hot observations [E, 2, D], rewards [E, 2]."""

    def __init__(self, n_envs: int, reward: str = "local", seed: int = 0) -> None:
        self.batch = BoxPushingBatch(n_envs, reward=reward)
        self.n_envs = n_envs
        self._seed = seed * 100_000
        self.dim = int(self.batch.nvec.sum())

    def _features(self, obs: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(self.batch.features(obs))

    def _next_seed(self) -> int:
        self._seed += 1
        return self._seed

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._seed = seed * 100_000
        seeds = [self._next_seed() for _ in range(self.n_envs)]
        return self._features(self.batch.reset(seeds)), {}

    def step(self, actions):
        obs, rew, term, trunc, _ = self.batch.step(actions.numpy())
        done = term | trunc
        info = {"final_observations": None}
        if done.any():
            info["final_observations"] = self._features(obs)
            single = self.batch._single
            for e in np.flatnonzero(done):  # autoreset the finished boards (SAME_STEP)
                single.reset(seed=self._next_seed())
                self.batch.load(int(e), single)
            obs = self.batch.observe()
        return (
            self._features(obs),
            torch.as_tensor(rew, dtype=torch.float32),
            torch.as_tensor(term),
            torch.as_tensor(trunc),
            info,
        )


def test_ppo_trains_the_box_pushing_dec_pomdp():
    torch.manual_seed(0)
    env = TorchBoxPushing(16)
    policy = MLPActorCritic(env.dim, spaces.Discrete(4), hidden=(32,))
    ppo = PPO(env, policy, PPOConfig(n_steps=30, n_minibatches=2), total_iterations=4)
    ppo.reset(seed=0)
    stats = [ppo.train_iteration() for _ in range(4)]
    assert ppo.agent_steps == 4 * 30 * 16 * 2  # both robots counted
    assert ppo.episode_returns and all(math.isfinite(r) for r in ppo.episode_returns)
    assert all(math.isfinite(s["policy_loss"]) and math.isfinite(s["value_loss"]) for s in stats)
