"""Tests for rl.ppo, each against a slow, obvious reference (plain loops, hand-computed numbers)."""

from __future__ import annotations

import copy
import io
import math
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from torch import nn

from rl.ppo import (
    PPO,
    GymVectorEnv,
    MLPActorCritic,
    NonFiniteLossError,
    PolicyOutput,
    PPOConfig,
    clipped_surrogate_loss,
    compute_gae,
    ppo_loss,
    value_loss,
)

torch.set_num_threads(1)


# --------------------------------------------------------------------------------------------
# A tiny torch vector env (optionally multi-agent) with terminations and time limits
# --------------------------------------------------------------------------------------------


class ToyEnv:
    """E envs (of N agents when ``n_agents``): obs [E, (N,) 3] = (x0, x1, step / max_steps);
    Discrete(2) actions; reward 1 for action = [x0 > 0] plus 0.1 x1; each env terminates with
    probability ``p_term`` per step and is truncated after ``max_steps`` steps. SAME_STEP
    autoreset with ``info["final_observations"]``. Its randomness is its own generator."""

    def __init__(self, n_envs=4, n_agents=None, max_steps=5, p_term=0.1, nan_at=None):
        self.n_envs, self.n_agents, self.max_steps, self.p_term = (
            n_envs,
            n_agents,
            max_steps,
            p_term,
        )
        self.nan_at = nan_at
        self.gen = torch.Generator().manual_seed(0)
        self.shape = (n_envs,) if n_agents is None else (n_envs, n_agents)
        self.total_steps = 0

    def _obs(self):
        frac = (self.steps.double() / self.max_steps).view(-1, *([1] * (len(self.shape) - 1)))
        return torch.cat([self.x, frac.expand(*self.shape).unsqueeze(-1)], -1)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.gen.manual_seed(seed)
        self.x = torch.randn(*self.shape, 2, generator=self.gen, dtype=torch.float64)
        self.steps = torch.zeros(self.n_envs, dtype=torch.long)
        return self._obs(), {}

    def step(self, actions):
        assert actions.shape == self.shape
        reward = (actions == (self.x[..., 0] > 0)).double() + 0.1 * self.x[..., 1]
        self.total_steps += 1
        if self.nan_at is not None and self.total_steps == self.nan_at:
            reward[0] = math.nan
        self.steps += 1
        self.x = 0.9 * self.x + 0.3 * torch.randn(self.x.shape, generator=self.gen).double()
        term = torch.rand(self.n_envs, generator=self.gen) < self.p_term
        trunc = (self.steps >= self.max_steps) & ~term
        done = term | trunc
        final = None
        if bool(done.any()):
            final = self._obs()
            fresh = torch.randn(self.x.shape, generator=self.gen, dtype=torch.float64)
            self.x = torch.where(done.view(-1, *([1] * (self.x.dim() - 1))), fresh, self.x)
            self.steps = torch.where(done, 0, self.steps)
        return self._obs(), reward, term, trunc, {"final_observations": final}


def toy_policy(seed=0, hidden=(8,)):
    torch.manual_seed(seed)
    return MLPActorCritic(3, gym.spaces.Discrete(2), hidden=hidden).double()


def params(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()])


# --------------------------------------------------------------------------------------------
# GAE
# --------------------------------------------------------------------------------------------


def gae_reference(r, v, nv, term, ended, gamma, lam):
    """Plain loops over envs e (and agents n) and backwards over t, in Python floats.
    ``term`` and ``ended`` are [T, E] (one flag per env row)."""
    T, E = r.shape[:2]
    agents = [None] if r.dim() == 2 else list(range(r.shape[2]))
    adv = torch.zeros_like(r)
    for e in range(E):
        for n in agents:
            at = (lambda x, t: x[t, e]) if n is None else (lambda x, t: x[t, e, n])  # noqa: B023
            a = 0.0
            for t in reversed(range(T)):
                boot = 0.0 if term[t, e] else gamma * float(at(nv, t))
                delta = float(at(r, t)) + boot - float(at(v, t))
                a = delta if ended[t, e] else delta + gamma * lam * a
                if n is None:
                    adv[t, e] = a
                else:
                    adv[t, e, n] = a
    return adv, adv + v


@pytest.mark.parametrize("shape", [(9, 3), (9, 3, 4)])
def test_gae_matches_double_loop(shape):
    g = torch.Generator().manual_seed(1)
    T, E = shape[:2]
    r = torch.randn(shape, generator=g, dtype=torch.float64)
    v = torch.randn(shape, generator=g, dtype=torch.float64)
    nv = torch.randn(shape, generator=g, dtype=torch.float64)
    u = torch.rand(T, E, generator=g)
    term, trunc = u < 0.2, (u >= 0.2) & (u < 0.4)
    assert term.any() and trunc.any()
    ended = term | trunc
    adv, ret = compute_gae(r, v, nv, term, ended, 0.97, 0.9)
    ref_adv, ref_ret = gae_reference(r, v, nv, term, ended, 0.97, 0.9)
    torch.testing.assert_close(adv, ref_adv, rtol=0, atol=1e-12)
    torch.testing.assert_close(ret, ref_ret, rtol=0, atol=1e-12)
    # a value at a terminal state is ignored, even NaN; the truncated one is used
    nv_nan = nv.clone()
    nv_nan[_pad(term, shape)] = math.nan
    adv2, _ = compute_gae(r, v, nv_nan, term, ended, 0.97, 0.9)
    torch.testing.assert_close(adv2, adv, rtol=0, atol=0)
    nv_trunc = nv.clone()
    nv_trunc[_pad(trunc, shape)] += 1.0
    adv3, _ = compute_gae(r, v, nv_trunc, term, ended, 0.97, 0.9)
    assert not torch.allclose(adv3, adv)


def _pad(mask, shape):
    return mask.reshape(*mask.shape, *([1] * (len(shape) - mask.dim()))).expand(shape)


def test_gae_trace_is_cut_at_truncation():
    # episode boundary after t = 1 (truncated): A_1 does not see the rewards of t = 2
    r = torch.tensor([0.0, 0.0, 100.0])
    v = torch.zeros(3)
    nv = torch.tensor([0.0, 5.0, 0.0])
    ended = torch.tensor([False, True, False])
    adv, _ = compute_gae(r, v, nv, torch.zeros(3, dtype=torch.bool), ended, 1.0, 1.0)
    assert adv.tolist() == [5.0, 5.0, 100.0]


def test_gae_rejects_bad_input():
    x = torch.zeros(4, 2)
    f = torch.zeros(4, 2, dtype=torch.bool)
    with pytest.raises(ValueError, match="NaN"):
        compute_gae(torch.full((4, 2), math.nan), x, x, f, f, 0.9, 0.9)
    with pytest.raises(ValueError, match="shape"):
        compute_gae(x, torch.zeros(4, 3), x, f, f, 0.9, 0.9)
    with pytest.raises(ValueError, match="terminated"):
        compute_gae(x, x, x, torch.zeros(3, dtype=torch.bool), f, 0.9, 0.9)
    with pytest.raises(ValueError, match="gamma"):
        compute_gae(x, x, x, f, f, 1.5, 0.9)
    with pytest.raises(ValueError, match="gae_lambda"):
        compute_gae(x, x, x, f, f, 0.9, -0.1)


# --------------------------------------------------------------------------------------------
# Losses against hand-computed numbers
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "ratio, adv, expected",
    [
        (0.5, 1.0, -0.5),  # A > 0: min(rho, clip(rho)) = rho below the range
        (0.9, 1.0, -0.9),
        (1.1, 1.0, -1.1),
        (1.5, 1.0, -1.2),  # clipped at 1 + eps
        (1.5, 2.0, -2.4),
        (0.5, -1.0, 0.8),  # A < 0: clipped at 1 - eps
        (0.9, -1.0, 0.9),
        (1.1, -1.0, 1.1),
        (1.5, -1.0, 1.5),  # A < 0 above the range: not clipped (pessimistic bound)
    ],
)
def test_clipped_surrogate_by_hand(ratio, adv, expected):
    new = torch.tensor([math.log(ratio)], dtype=torch.float64)
    loss = clipped_surrogate_loss(
        new, torch.zeros(1, dtype=torch.float64), torch.tensor([adv]), 0.2
    )
    assert float(loss) == pytest.approx(expected, abs=1e-12)


def test_clipped_surrogate_batch_is_mean():
    ratios = torch.tensor([0.5, 1.5, 0.5, 1.5], dtype=torch.float64)
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0], dtype=torch.float64)
    loss = clipped_surrogate_loss(ratios.log(), torch.zeros(4, dtype=torch.float64), adv, 0.2)
    assert float(loss) == pytest.approx((-0.5 - 1.2 + 0.8 + 1.5) / 4, abs=1e-12)


def test_value_loss_by_hand():
    new = torch.tensor([1.1, 0.5], dtype=torch.float64)
    old = torch.tensor([0.0, 0.4], dtype=torch.float64)
    ret = torch.tensor([1.0, 1.0], dtype=torch.float64)
    # unclipped: 0.5 * ((0.1)^2 + (0.5)^2) / 2
    assert float(value_loss(new, old, ret, None)) == pytest.approx(0.5 * (0.01 + 0.25) / 2)
    # clipped: V_clip = (0.2, 0.5); max(0.01, 0.64) = 0.64, max(0.25, 0.25) = 0.25
    assert float(value_loss(new, old, ret, 0.2)) == pytest.approx(0.5 * (0.64 + 0.25) / 2)


def test_ppo_loss_combines_parts():
    new_lp = torch.tensor([math.log(1.5), math.log(0.9)], dtype=torch.float64)
    old_lp = torch.zeros(2, dtype=torch.float64)
    adv = torch.tensor([1.0, -1.0], dtype=torch.float64)
    new_v = torch.tensor([1.1, 0.5], dtype=torch.float64)
    old_v = torch.tensor([0.0, 0.4], dtype=torch.float64)
    ret = torch.tensor([1.0, 1.0], dtype=torch.float64)
    ent = torch.tensor([0.6, 0.4], dtype=torch.float64)
    loss, st = ppo_loss(
        new_lp, old_lp, adv, new_v, old_v, ret, ent, clip_coef=0.2, ent_coef=0.01, vf_coef=0.5
    )
    pg = (-1.2 + 0.9) / 2
    vl = 0.5 * (0.64 + 0.25) / 2
    assert float(st["policy_loss"]) == pytest.approx(pg)
    assert float(st["value_loss"]) == pytest.approx(vl)
    assert float(st["entropy"]) == pytest.approx(0.5)
    assert float(loss) == pytest.approx(pg + 0.5 * vl - 0.01 * 0.5)
    kl = ((0.5 - math.log(1.5)) + (-0.1 - math.log(0.9))) / 2
    assert float(st["approx_kl"]) == pytest.approx(kl)
    assert float(st["clipfrac"]) == pytest.approx(0.5)  # |1.5 - 1| > 0.2, |0.9 - 1| is not
    _, st2 = ppo_loss(new_lp, old_lp, adv, new_v, old_v, ret, ent, clip_coef=0.2, clip_vloss=False)
    assert float(st2["value_loss"]) == pytest.approx(0.5 * (0.01 + 0.25) / 2)


# --------------------------------------------------------------------------------------------
# One update against a loop version
# --------------------------------------------------------------------------------------------


def reference_update(policy, rollout, cfg, lr):
    """Minibatch epochs with explicit loops over minibatch indices and per-sample losses."""
    opt = torch.optim.Adam(policy.parameters(), lr=lr, eps=cfg.adam_eps)
    T, E = rollout.rewards.shape[:2]
    B, M = T * E, T * E // cfg.n_minibatches
    flat = lambda x: x.reshape(B, *x.shape[2:])  # noqa: E731
    obs, act, old_lp = flat(rollout.obs), flat(rollout.actions), flat(rollout.log_probs)
    old_v, adv, ret = flat(rollout.values), flat(rollout.advantages), flat(rollout.returns)
    eps = cfg.clip_coef
    for _ in range(cfg.update_epochs):
        perm = torch.randperm(B).tolist()
        for m in range(cfg.n_minibatches):
            idx = perm[m * M : (m + 1) * M]
            a_all = [float(x) for i in idx for x in adv[i].reshape(-1)]
            mean = sum(a_all) / len(a_all)
            std = math.sqrt(sum((a - mean) ** 2 for a in a_all) / (len(a_all) - 1))
            pg_terms, v_terms, ent_terms = [], [], []
            for i in idx:
                out = policy(obs[i : i + 1], action=act[i : i + 1])
                lp, v, ent = (x.reshape(-1) for x in (out.log_prob, out.value, out.entropy))
                for j in range(lp.numel()):
                    a = (float(adv[i].reshape(-1)[j]) - mean) / (std + 1e-8)
                    ratio = torch.exp(lp[j] - old_lp[i].reshape(-1)[j])
                    pg_terms.append(torch.maximum(-a * ratio, -a * ratio.clamp(1 - eps, 1 + eps)))
                    v_old, R = old_v[i].reshape(-1)[j], ret[i].reshape(-1)[j]
                    v_clip = v_old + (v[j] - v_old).clamp(-eps, eps)
                    v_terms.append(torch.maximum((v[j] - R) ** 2, (v_clip - R) ** 2))
                    ent_terms.append(ent[j])
            n = len(pg_terms)
            loss = (
                sum(pg_terms) / n
                + cfg.vf_coef * 0.5 * sum(v_terms) / n
                - cfg.ent_coef * sum(ent_terms) / n
            )
            opt.zero_grad()
            loss.backward()
            norm = math.sqrt(sum(float((p.grad**2).sum()) for p in policy.parameters()))
            scale = min(1.0, cfg.max_grad_norm / (norm + 1e-6))
            for p in policy.parameters():
                p.grad.mul_(scale)
            opt.step()


@pytest.mark.parametrize("n_agents", [None, 3])
def test_update_matches_loop_version(n_agents):
    cfg = PPOConfig(
        n_steps=6, update_epochs=3, n_minibatches=4, ent_coef=0.01, max_grad_norm=0.5,
        learning_rate=1e-2, anneal_lr=False,
    )  # fmt: skip
    env = ToyEnv(n_envs=4, n_agents=n_agents)
    policy = toy_policy()
    ppo = PPO(env, policy, cfg)
    ppo.reset(seed=3)
    torch.manual_seed(5)
    rollout = ppo.collect()
    ref = copy.deepcopy(policy)
    before = params(policy).clone()
    torch.manual_seed(7)
    ppo.update(rollout)
    torch.manual_seed(7)
    reference_update(ref, rollout, cfg, cfg.learning_rate)
    assert (params(policy) - before).abs().max() > 1e-3  # it moved
    torch.testing.assert_close(params(policy), params(ref), rtol=0, atol=1e-6)


# --------------------------------------------------------------------------------------------
# Truncation: the value target bootstraps from V(final observation)
# --------------------------------------------------------------------------------------------


class FixedValuePolicy(nn.Module):
    """Uniform over 2 actions; V(o) = 10 + 100 * o[..., 2] (o[..., 2] = step / max_steps)."""

    def __init__(self):
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(()))

    def get_value(self, obs):
        return 10.0 + 100.0 * obs[..., 2]

    def forward(self, obs, action=None):
        shape = obs.shape[:-1]
        if action is None:
            action = torch.randint(0, 2, shape)
        lp = torch.full(shape, math.log(0.5), dtype=obs.dtype) + 0 * self.dummy
        return PolicyOutput(action, lp, torch.full_like(lp, math.log(2)), self.get_value(obs), {})


def test_truncation_bootstraps_from_final_observation():
    env = ToyEnv(n_envs=2, max_steps=3, p_term=0.0)
    cfg = PPOConfig(n_steps=7, gamma=0.9, gae_lambda=0.5, n_minibatches=1, anneal_lr=False)
    ppo = PPO(env, FixedValuePolicy(), cfg)
    ppo.reset(seed=0)
    ro = ppo.collect()
    assert ro.truncated[2].all() and ro.truncated[5].all() and not ro.terminated.any()
    # V(final obs) = 10 + 100 * 3/3 = 110; the reset obs would give 10; termination would give 0
    torch.testing.assert_close(ro.next_values[2], torch.full((2,), 110.0, dtype=torch.float64))
    torch.testing.assert_close(ro.values[3], torch.full((2,), 10.0, dtype=torch.float64))
    # trace cut at t = 2: A_2 = r + gamma * 110 - V(s_2), V(s_2) = 10 + 100 * 2/3
    expected = ro.rewards[2] + 0.9 * 110.0 - (10.0 + 200.0 / 3)
    torch.testing.assert_close(ro.advantages[2], expected)
    torch.testing.assert_close(ro.returns[2], ro.rewards[2] + 0.9 * 110.0)
    # a step inside the episode bootstraps from the next step's value
    torch.testing.assert_close(ro.next_values[1], ro.values[2])


def make_cartpole(n_envs, **kwargs):
    return gym.make_vec(
        "CartPole-v1", num_envs=n_envs, vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kwargs,
    )  # fmt: skip


class Spy:
    """Records every step's info of a TorchVecEnv."""

    def __init__(self, env):
        self.env, self.n_envs, self.infos = env, env.n_envs, []

    def reset(self, seed=None, options=None):
        return self.env.reset(seed=seed, options=options)

    def step(self, actions, **kw):
        out = self.env.step(actions, **kw)
        self.infos.append(out[4])
        return out


def test_gym_vector_env_truncation_uses_final_obs():
    torch.manual_seed(0)
    env = Spy(GymVectorEnv(make_cartpole(2, max_episode_steps=5)))
    policy = MLPActorCritic(4, gym.spaces.Discrete(2))
    ppo = PPO(env, policy, PPOConfig(n_steps=8, n_minibatches=1), total_iterations=1)
    ppo.reset(seed=0)
    ro = ppo.collect()
    assert ro.truncated[4].all() and not ro.terminated[:5].any()
    info = env.infos[4]
    fo = info["final_observations"]
    expected_fo = torch.as_tensor(np.stack(list(info["final_obs"])), dtype=torch.float32)
    torch.testing.assert_close(fo, expected_fo)
    with torch.no_grad():
        v_final = policy.get_value(fo)
    torch.testing.assert_close(ro.next_values[4], v_final)
    assert not torch.allclose(ro.next_values[4], ro.values[5])  # not the reset obs
    assert (ro.next_values[4].abs() > 0).all()
    assert info["final_observations"] is not None and env.infos[3]["final_observations"] is None


def test_gym_vector_env_refuses_next_step_autoreset():
    with pytest.raises(ValueError, match="SAME_STEP"):
        GymVectorEnv(gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync"))


# --------------------------------------------------------------------------------------------
# Episode bookkeeping (multi-agent, autoreset)
# --------------------------------------------------------------------------------------------


def test_episode_returns_multi_agent():
    env = ToyEnv(n_envs=3, n_agents=2, max_steps=4, p_term=0.2)
    ppo = PPO(env, toy_policy(), PPOConfig(n_steps=10, n_minibatches=2, anneal_lr=False))
    ppo.reset(seed=1)
    ro = ppo.collect()
    expected, lengths = [], []  # per finished episode: the mean over agents of their returns
    acc, length = torch.zeros(3, 2, dtype=torch.float64), [0, 0, 0]
    for t in range(10):
        for e in range(3):
            for n in range(2):
                acc[e, n] += ro.rewards[t, e, n]
            length[e] += 1
            if ro.ended[t, e].all():
                expected.append(float(acc[e].mean()))
                lengths.append(length[e])
                acc[e], length[e] = 0.0, 0
    assert len(expected) >= 3
    assert ppo.episode_returns == pytest.approx(expected, abs=1e-12)
    assert ppo.episode_lengths == lengths
    stats = ppo.train_iteration()
    assert stats["agent_steps"] == 2 * 10 * 3 * 2 and stats["global_step"] == 2 * 30
    assert stats["iteration"] == 1 and "sps" in stats
    if stats["n_episodes"]:
        assert stats["episode_return"] == pytest.approx(
            np.mean(ppo.episode_returns[len(expected) :])
        )


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"clip_coef": 0.0}, "clip_coef"),
        ({"clip_coef": -0.1}, "clip_coef"),
        ({"gamma": 1.5}, "gamma"),
        ({"gamma": -0.1}, "gamma"),
        ({"gae_lambda": 2.0}, "gae_lambda"),
        ({"n_steps": 0}, "n_steps"),
        ({"n_minibatches": 2.5}, "n_minibatches"),
        ({"learning_rate": float("nan")}, "learning_rate"),
        ({"max_grad_norm": 0}, "max_grad_norm"),
        ({"target_kl": -1.0}, "target_kl"),
        ({"ent_coef": -0.01}, "ent_coef"),
        ({"norm_adv": 1}, "norm_adv"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PPOConfig(**kwargs)


def test_bad_trainer_arguments():
    env = ToyEnv(n_envs=3)
    with pytest.raises(ValueError, match="does not divide"):
        PPO(env, toy_policy(), PPOConfig(n_steps=5, n_minibatches=2, anneal_lr=False))
    with pytest.raises(ValueError, match="total_iterations"):
        PPO(env, toy_policy(), PPOConfig(n_steps=4, n_minibatches=2))
    with pytest.raises(ValueError, match="policy"):
        PPO(env, nn.Linear(3, 2), PPOConfig(anneal_lr=False, n_minibatches=1))


def test_nan_reward_raises():
    ppo = PPO(ToyEnv(n_envs=2, nan_at=3), toy_policy(), PPOConfig(n_steps=4, anneal_lr=False))
    ppo.reset(seed=0)
    with pytest.raises(ValueError, match=r"NaN or infinite rewards \(step 2, env 0\)"):
        ppo.collect()


def test_shape_mismatch_raises():
    # a single-agent policy on a 3-agent env: log_prob [E, 3] is fine, but a policy whose outputs
    # have one entry per env row does not match rewards [E, 3]
    class RowPolicy(FixedValuePolicy):
        def forward(self, obs, action=None):
            out = super().forward(obs[:, 0], action)
            return out._replace(action=torch.zeros(obs.shape[:2], dtype=torch.long))

    ppo = PPO(ToyEnv(n_envs=2, n_agents=3), RowPolicy(), PPOConfig(n_steps=4, anneal_lr=False))
    with pytest.raises(ValueError, match="log_prob has shape"):
        ppo.collect()


def test_non_finite_loss_raises_before_stepping():
    ppo = PPO(ToyEnv(n_envs=2), toy_policy(), PPOConfig(n_steps=4, anneal_lr=False))
    ppo.reset(seed=0)
    rollout = ppo.collect()
    with torch.no_grad():
        ppo.policy.critic[-1].bias.fill_(math.inf)
    before = params(ppo.policy).clone()
    with pytest.raises(NonFiniteLossError, match="optimizer was not stepped"):
        ppo.update(rollout)
    assert isinstance(NonFiniteLossError("x"), RuntimeError)
    torch.testing.assert_close(params(ppo.policy), before, equal_nan=True, rtol=0, atol=0)
    assert len(ppo.optimizer.state) == 0  # Adam never stepped
    assert ppo.iteration == 0


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def test_state_dict_round_trip_continues_identically():
    cfg = PPOConfig(n_steps=8, n_minibatches=4, normalize_rewards=True, target_kl=0.5)

    def fresh(seed):
        return PPO(ToyEnv(n_envs=4, n_agents=2), toy_policy(seed), cfg, total_iterations=6)

    # uninterrupted: 3 iterations, reset(seed=11), 3 more
    torch.manual_seed(0)
    a = fresh(0)
    a.reset(seed=10)
    for _ in range(3):
        a.train_iteration()
    a.reset(seed=11)
    for _ in range(3):
        a.train_iteration()
    # interrupted after 3 iterations: the checkpoint goes through torch.save / weights_only load
    torch.manual_seed(0)
    b = fresh(0)
    b.reset(seed=10)
    for _ in range(3):
        b.train_iteration()
    buf = io.BytesIO()
    torch.save(b.state_dict(), buf)
    del b
    torch.manual_seed(123)  # the global RNG moves on in between
    c = fresh(1)  # a differently initialised policy, overwritten by the checkpoint
    buf.seek(0)
    c.load_state_dict(torch.load(buf, weights_only=True))  # restores torch's RNG too
    assert c.iteration == 3 and c.global_step == 3 * 8 * 4 and c.agent_steps == 3 * 8 * 4 * 2
    assert c.reward_rms.count > 1
    c.reset(seed=11)
    for _ in range(3):
        c.train_iteration()
    assert torch.equal(params(a.policy), params(c.policy))
    assert a.reward_rms.state_dict() == c.reward_rms.state_dict()
    assert a.current_lr() == c.current_lr() == 0.0


# --------------------------------------------------------------------------------------------
# Learning: CartPole-v1 to a mean return of 475 within a fixed step budget on a fixed seed
# --------------------------------------------------------------------------------------------

# rl-zoo's tuned CartPole PPO: 8 envs x 32 steps, 20 epochs of one minibatch, lr 1e-3 annealed,
# gamma 0.98, lambda 0.8. On seed 0 it reaches a 20-episode mean of 475 after about 35k env steps.
CARTPOLE = PPOConfig(
    n_steps=32, n_minibatches=1, update_epochs=20, learning_rate=1e-3, gamma=0.98, gae_lambda=0.8
)
CARTPOLE_BUDGET = 100_000  # env steps
CARTPOLE_SEED = 0


def train_cartpole(seed, max_iterations=None, budget=CARTPOLE_BUDGET, target=475.0, window=20):
    torch.manual_seed(seed)
    env = GymVectorEnv(make_cartpole(8))
    policy = MLPActorCritic.for_env(env)
    iterations = budget // (CARTPOLE.n_steps * env.n_envs)
    ppo = PPO(env, policy, CARTPOLE, total_iterations=iterations)
    ppo.reset(seed=seed)
    for _ in range(iterations if max_iterations is None else max_iterations):
        ppo.train_iteration()
        r = ppo.episode_returns
        if len(r) >= window and np.mean(r[-window:]) >= target:
            return ppo, True
    return ppo, False


def test_cartpole_learns_within_budget():
    t0 = time.perf_counter()
    ppo, solved = train_cartpole(CARTPOLE_SEED)
    r = ppo.episode_returns
    assert solved, f"mean of the last 20 returns {np.mean(r[-20:]):.1f} after {ppo.global_step}"
    assert ppo.global_step <= CARTPOLE_BUDGET
    print(f"CartPole solved after {ppo.global_step} env steps in {time.perf_counter() - t0:.1f}s")


def test_cartpole_is_deterministic():
    a, _ = train_cartpole(CARTPOLE_SEED, max_iterations=4)
    b, _ = train_cartpole(CARTPOLE_SEED, max_iterations=4)
    assert a.episode_returns == b.episode_returns and len(a.episode_returns) > 0
    assert torch.equal(params(a.policy), params(b.policy))


# --------------------------------------------------------------------------------------------
# FlockingEnv (multi-agent, continuous actions): one iteration runs
# --------------------------------------------------------------------------------------------


def test_flocking_env_smoke():
    from flocking.env import FlockingConfig, FlockingEnv

    env = FlockingEnv(FlockingConfig(n_agents=3, n_obstacles=2), n_envs=2, seed=0)
    torch.manual_seed(0)
    policy = MLPActorCritic(18, gym.spaces.Box(-3.0, 3.0, (2,)), hidden=(16,))
    ppo = PPO(env, policy, PPOConfig(n_steps=4, n_minibatches=2), total_iterations=1)
    stats = ppo.train_iteration()
    assert stats["agent_steps"] == 4 * 2 * 3 and math.isfinite(stats["policy_loss"])
