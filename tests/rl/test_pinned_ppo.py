"""Values, checks and messages of rl.ppo that surviving mutants changed (issue 15).

Each test pins documented behaviour against an independent reference: hand-computed numbers,
plain loops, or the same quantity computed another way (pooled moments for the reward scaler,
torch.distributions for the actor-critic)."""

from __future__ import annotations

import collections
import dataclasses
import math
import re
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from torch import nn
from torch.distributions import Categorical, Normal

import rl.ppo
from rl.ppo import (
    PPO,
    GymVectorEnv,
    MLPActorCritic,
    NonFiniteLossError,
    PolicyOutput,
    PPOConfig,
    _RunningMeanStd,
    _tleading,
    _tmap,
    _twrite,
    clipped_surrogate_loss,
    compute_gae,
    explained_variance,
    normalize_advantages,
    ppo_loss,
    value_loss,
)

torch.set_num_threads(1)
F64 = torch.float64


def exactly(message):
    return "^" + re.escape(message) + "$"


# --------------------------------------------------------------------------------------------
# PPOConfig and its checks
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("field", ["n_steps", "update_epochs", "n_minibatches"])
def test_config_integer_fields(field):
    assert getattr(PPOConfig(**{field: 1}), field) == 1  # 1 is the smallest allowed
    assert getattr(PPOConfig(**{field: np.int64(3)}), field) == 3  # numpy integers count
    for bad in (0, -2, True, 2.0):
        with pytest.raises(
            ValueError, match=exactly(f"{field} must be an integer >= 1, got {bad!r}")
        ):
            PPOConfig(**{field: bad})


@pytest.mark.parametrize("field", ["gamma", "gae_lambda"])
def test_config_unit_fields(field):
    for good in (0.0, 1.0, 0, 1, 0.5):  # both ends of [0, 1] are allowed, ints too
        assert getattr(PPOConfig(**{field: good}), field) == good
    for bad in (1.0000001, -1e-9, True, "0.5", math.nan):
        with pytest.raises(ValueError, match=exactly(f"{field} must lie in [0, 1], got {bad!r}")):
            PPOConfig(**{field: bad})


@pytest.mark.parametrize(
    "field", ["learning_rate", "clip_coef", "max_grad_norm", "adam_eps", "target_kl"]
)
def test_config_positive_fields(field):
    for good in (1e-12, 5, 2.5):
        assert getattr(PPOConfig(**{field: good}), field) == good
    for bad in (0, 0.0, -1.0, math.inf, math.nan, True, "1"):
        message = f"{field} must be a positive finite number, got {bad!r}"
        with pytest.raises(ValueError, match=exactly(message)):
            PPOConfig(**{field: bad})


@pytest.mark.parametrize("field", ["ent_coef", "vf_coef"])
def test_config_nonnegative_fields(field):
    for good in (0, 0.0, 3, 0.25):
        assert getattr(PPOConfig(**{field: good}), field) == good
    for bad in (-1e-9, math.inf, math.nan, True):
        message = f"{field} must be a finite number >= 0, got {bad!r}"
        with pytest.raises(ValueError, match=exactly(message)):
            PPOConfig(**{field: bad})


@pytest.mark.parametrize("field", ["anneal_lr", "clip_vloss", "norm_adv", "normalize_rewards"])
def test_config_bool_fields(field):
    for good in (True, False):
        assert getattr(PPOConfig(**{field: good}), field) is good
    for bad in (1, 0, None, "yes"):
        with pytest.raises(ValueError, match=exactly(f"{field} must be a bool, got {bad!r}")):
            PPOConfig(**{field: bad})


def test_config_target_kl_may_be_none():
    assert PPOConfig().target_kl is None and PPOConfig(target_kl=None).target_kl is None


# --------------------------------------------------------------------------------------------
# GAE's input checks and conventions
# --------------------------------------------------------------------------------------------


def test_gae_input_checks_and_messages():
    x = torch.zeros(4, 2)
    f = torch.zeros(4, 2, dtype=torch.bool)
    cases = [
        (([0.0] * 4, x, x, f, f), "rewards must be a torch.Tensor, got list"),
        ((x, np.zeros((4, 2)), x, f, f), "values must be a torch.Tensor, got ndarray"),
        ((x, x, 0.0, f, f), "next_values must be a torch.Tensor, got float"),
        (
            (torch.tensor(1.0), torch.tensor(1.0), torch.tensor(1.0), True, True),
            "rewards must have a time dimension [T, ...]",
        ),
        (
            (x, torch.zeros(4, 3), x, f, f),
            "values (4, 3) and next_values (4, 2) must have the shape of rewards (4, 2)",
        ),
        (
            (x, x, torch.zeros(4, 3), f, f),
            "values (4, 2) and next_values (4, 3) must have the shape of rewards (4, 2)",
        ),
        ((torch.full((4, 2), math.inf), x, x, f, f), "rewards contain NaN or infinite entries"),
        ((x, torch.full((4, 2), -math.inf), x, f, f), "values contain NaN or infinite entries"),
        (
            (x, x, x, torch.zeros(3, dtype=torch.bool), f),
            "terminated has shape (3,); it must be the reward shape (4, 2) or a leading part of it",
        ),
        (
            (x, x, x, f, torch.zeros(4, 3, dtype=torch.bool)),
            "ended has shape (4, 3); it must be the reward shape (4, 2) or a leading part of it",
        ),
        (
            (x, x, torch.full((4, 2), math.nan), f, f),
            "next_values are NaN or infinite at a step that was not terminated",
        ),
    ]
    for args, message in cases:
        with pytest.raises(ValueError, match=exactly(message)):
            compute_gae(*args, 0.9, 0.9)
    with pytest.raises(ValueError, match=exactly("gamma must lie in [0, 1], got 1.5")):
        compute_gae(x, x, x, f, f, 1.5, 0.9)
    with pytest.raises(ValueError, match=exactly("gae_lambda must lie in [0, 1], got -0.1")):
        compute_gae(x, x, x, f, f, 0.9, -0.1)


def test_gae_docstring_example_and_flag_conventions():
    r, v = torch.ones(3, dtype=F64), torch.zeros(3, dtype=F64)
    nv = torch.tensor([0.0, 0.0, 2.0], dtype=F64)
    term = [False, False, False]  # flags may be lists (torch.as_tensor) ...
    ended = torch.tensor([0, 0, 1])  # ... or integer 0/1 tensors
    adv, ret = compute_gae(r, v, nv, term, ended, gamma=0.5, gae_lambda=0.5)
    assert adv.tolist() == [1.375, 1.5, 2.0] and ret.tolist() == [1.375, 1.5, 2.0]
    adv2, _ = compute_gae(r, v, nv, ended, ended, gamma=0.5, gae_lambda=0.5)
    assert adv2.tolist() == [1.3125, 1.25, 1.0]
    # a terminated step cuts the trace even when ``ended`` does not say so
    none = torch.zeros(3, dtype=torch.bool)
    adv3, _ = compute_gae(r, v, nv, ended.bool(), none, gamma=0.5, gae_lambda=0.5)
    assert adv3.tolist() == [1.3125, 1.25, 1.0]
    # integer gamma and lambda are numbers in [0, 1]: gamma = lambda = 1 sums the rewards
    adv4, _ = compute_gae(r, v, nv, none, none, 1, 1)
    assert adv4.tolist() == [5.0, 4.0, 3.0]


# --------------------------------------------------------------------------------------------
# Losses and statistics
# --------------------------------------------------------------------------------------------


def test_loss_clip_coef_checks():
    z = torch.zeros(2, dtype=F64)
    message = "clip_coef must be a positive finite number, got {!r}"
    for bad in (0, -1.0, math.inf):
        with pytest.raises(ValueError, match=exactly(message.format(bad))):
            clipped_surrogate_loss(z, z, z, bad)
        with pytest.raises(ValueError, match=exactly(message.format(bad))):
            value_loss(z, z, z, bad)
    assert float(value_loss(z + 1, z, z, None)) == 0.5  # no clip: clip_coef is not checked
    assert float(clipped_surrogate_loss(z, z, z + 1, 1)) == -1.0  # an int clip_coef


def test_normalize_advantages():
    one = torch.tensor([3.0], dtype=F64)
    assert torch.equal(normalize_advantages(one), one)  # one entry: unchanged
    assert torch.equal(normalize_advantages(torch.tensor(2.0)), torch.tensor(2.0))
    two = normalize_advantages(torch.tensor([1.0, 3.0], dtype=F64))  # unbiased std sqrt(2)
    torch.testing.assert_close(two, torch.tensor([-1.0, 1.0], dtype=F64) / (math.sqrt(2) + 1e-8))
    # the 1e-8 is added to the std: a spread of 1e-8 shows it
    tiny = normalize_advantages(torch.tensor([0.0, 1e-8], dtype=F64))
    std = 1e-8 / math.sqrt(2)
    expected = 5e-9 / (std + 1e-8)
    torch.testing.assert_close(tiny, torch.tensor([-expected, expected], dtype=F64))
    a = torch.tensor([[1.0, -2.0], [0.5, 4.0]], dtype=F64)
    ref = (a.numpy() - a.numpy().mean()) / (a.numpy().std(ddof=1) + 1e-8)
    torch.testing.assert_close(normalize_advantages(a), torch.from_numpy(ref))


def test_ppo_loss_defaults_and_clipfrac_boundary():
    new_lp = torch.tensor([math.log(1.5), math.log(0.9)], dtype=F64)
    old_lp = torch.zeros(2, dtype=F64)
    adv = torch.tensor([1.0, -1.0], dtype=F64)
    new_v = torch.tensor([1.1, 0.5], dtype=F64)
    old_v = torch.tensor([0.0, 0.4], dtype=F64)
    ret = torch.tensor([1.0, 1.0], dtype=F64)
    ent = torch.tensor([0.6, 0.4], dtype=F64)
    # defaults: clip_vloss True, ent_coef 0, vf_coef 0.5
    loss, st = ppo_loss(new_lp, old_lp, adv, new_v, old_v, ret, ent, clip_coef=0.2)
    pg = (-1.2 + 0.9) / 2
    vl = 0.5 * (0.64 + 0.25) / 2  # the clipped value loss
    assert float(loss) == pytest.approx(pg + 0.5 * vl, abs=1e-12)
    assert set(st) == {"policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac"}
    assert all(not v.requires_grad and v.dim() == 0 for v in st.values())
    # clipfrac counts |rho - 1| > eps strictly: eps set to exactly |rho - 1| counts nothing
    eps = float(((new_lp[:1] - old_lp[:1]).exp() - 1.0).abs())
    _, st2 = ppo_loss(new_lp[:1], old_lp[:1], adv[:1], new_v[:1], old_v[:1], ret[:1], ent[:1],
                      clip_coef=eps)  # fmt: skip
    assert float(st2["clipfrac"]) == 0.0
    _, st3 = ppo_loss(new_lp[:1], old_lp[:1], adv[:1], new_v[:1], old_v[:1], ret[:1], ent[:1],
                      clip_coef=eps * 0.999)  # fmt: skip
    assert float(st3["clipfrac"]) == 1.0


def test_explained_variance():
    p = torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=F64)
    t = torch.tensor([1.0, 3.0, 3.0, 5.0], dtype=F64)
    assert explained_variance(p, t) == pytest.approx(1 - (1 / 3) / (8 / 3), abs=1e-12)
    two = explained_variance(torch.tensor([0.0, 1.0]), torch.tensor([1.0, 3.0]))
    assert two == pytest.approx(0.75, abs=1e-7)  # Var[t - p] = 0.5, Var[t] = 2
    assert math.isnan(explained_variance(p, torch.full((4,), 2.0, dtype=F64)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one entry: NaN without computing a variance of 1 number
        assert math.isnan(explained_variance(torch.zeros(1), torch.ones(1)))


# --------------------------------------------------------------------------------------------
# GymVectorEnv on a recording Gymnasium vector env
# --------------------------------------------------------------------------------------------


class RecordingVecEnv(gym.vector.VectorEnv):
    """Two envs; obs float64 [2, 3] (or a Dict of two such) = step count + env index; rewards
    float64; ``script`` maps a step k = 1, 2, ... to (terminated, truncated) arrays; SAME_STEP
    ``info["final_obs"]`` (an object array, None where unfinished) with -(obs) as the final one."""

    def __init__(self, action_space, dict_obs=False, mode=AutoresetMode.SAME_STEP, script=None):
        self.num_envs = 2
        box = spaces.Box(-100.0, 100.0, (3,), np.float64)
        self.single_observation_space = spaces.Dict({"a": box, "b": box}) if dict_obs else box
        self.single_action_space = action_space
        self.metadata = {} if mode is None else {"autoreset_mode": mode}
        self.dict_obs, self.script = dict_obs, script or {}
        self.actions, self.resets, self.closed, self.k = [], [], False, 0

    def _one(self, k, e, sign=1.0):
        base = sign * (np.full(3, float(k)) + np.array([e, 0.5, 0.25]))
        return {"a": base, "b": 2 * base} if self.dict_obs else base

    def _batch(self):
        rows = [self._one(self.k, e) for e in range(2)]
        if self.dict_obs:
            return {key: np.stack([r[key] for r in rows]) for key in ("a", "b")}
        return np.stack(rows)

    def reset(self, seed=None, options=None):
        self.resets.append((seed, options))
        self.k = 0
        return self._batch(), {}

    def step(self, actions):
        self.actions.append(actions)
        self.k += 1
        term, trunc = self.script.get(self.k, (np.zeros(2, bool), np.zeros(2, bool)))
        info = {}
        done = term | trunc
        if done.any():
            fo = np.empty(2, dtype=object)
            for e in range(2):
                fo[e] = self._one(self.k, e, sign=-1.0) if done[e] else None
            info["final_obs"] = fo
        return self._batch(), np.array([0.5, -1.5]), term, trunc, info

    def close(self, **kwargs):
        self.closed = True


def test_gym_vector_env_checks_the_env_and_its_autoreset_mode():
    with pytest.raises(
        ValueError, match=exactly("env must be a gymnasium.vector.VectorEnv, got int")
    ):
        GymVectorEnv(3)
    message = (
        "GymVectorEnv needs autoreset_mode SAME_STEP, the env has {}; create it with "
        'gym.make_vec(..., vector_kwargs={{"autoreset_mode": AutoresetMode.SAME_STEP}})'
    )
    for mode, name in [
        (AutoresetMode.NEXT_STEP, "NEXT_STEP"),
        (None, "NEXT_STEP"),  # no mode in the metadata: Gymnasium's default, NEXT_STEP
        ("Disabled", "DISABLED"),  # a mode given by its value
    ]:
        with pytest.raises(ValueError, match=exactly(message.format(name))):
            GymVectorEnv(RecordingVecEnv(spaces.Discrete(2), mode=mode))
    env = GymVectorEnv(RecordingVecEnv(spaces.Discrete(2), mode="SameStep"))  # by value: fine
    assert env.n_envs == 2 and type(env.n_envs) is int
    assert env.device == torch.device("cpu")
    assert env.single_action_space == spaces.Discrete(2)
    assert env.single_observation_space == spaces.Box(-100.0, 100.0, (3,), np.float64)


def test_gym_vector_env_actions():
    genv = RecordingVecEnv(spaces.Discrete(3))
    env = GymVectorEnv(genv)
    env.reset()
    env.step(torch.tensor([2.0, 0.0]))  # a float tensor becomes int64
    env.step(np.array([1.0, 2.0]))  # so does an array (not a tensor)
    assert [a.dtype for a in genv.actions] == [np.int64, np.int64]
    assert [a.tolist() for a in genv.actions] == [[2, 0], [1, 2]]
    genv = RecordingVecEnv(spaces.MultiDiscrete([2, 3]))
    GymVectorEnv(genv).step(torch.tensor([[1.0, 2.0], [0.0, 1.0]]))
    assert genv.actions[0].dtype == np.int64 and genv.actions[0].tolist() == [[1, 2], [0, 1]]
    box = spaces.Box(np.array([-1.0, -2.0]), np.array([1.0, 2.0]), dtype=np.float64)
    genv = RecordingVecEnv(box)
    env = GymVectorEnv(genv)
    a = torch.tensor([[2.0, -3.0], [0.5, 1.5]], dtype=F64, requires_grad=True)
    env.step(a)  # float32, clipped to the bounds (a gradient-carrying tensor is detached)
    env.step([[-5.0, 5.0], [0.25, -0.25]])  # a list
    assert [x.dtype for x in genv.actions] == [np.float32, np.float32]
    np.testing.assert_array_equal(genv.actions[0], np.float32([[1.0, -2.0], [0.5, 1.5]]))
    np.testing.assert_array_equal(genv.actions[1], np.float32([[-1.0, 2.0], [0.25, -0.25]]))
    with pytest.raises(
        ValueError, match=exactly("GymVectorEnv.step takes no keyword arguments, got ['a', 'b']")
    ):
        env.step(a, b=1, a=2)
    env.close()
    assert genv.closed


def test_gym_vector_env_observations_and_final_observations():
    # integer 0/1 flags (step 2) become bool tensors like bool ones (step 3)
    script = {2: (np.array([0, 1]), np.array([0, 0])),
              3: (np.array([False, False]), np.array([True, False]))}  # fmt: skip
    genv = RecordingVecEnv(spaces.Discrete(2), script=script)
    env = GymVectorEnv(genv)
    obs, _ = env.reset(seed=7, options={"x": 1})
    assert genv.resets == [(7, {"x": 1})]
    assert obs.dtype == torch.float32
    torch.testing.assert_close(obs, torch.tensor([[0.0, 0.5, 0.25], [1.0, 0.5, 0.25]]))
    obs, rew, term, trunc, info = env.step(torch.tensor([0, 1]))
    assert info["final_observations"] is None
    assert rew.dtype == torch.float32 and rew.tolist() == [0.5, -1.5]
    assert term.dtype == trunc.dtype == torch.bool and term.tolist() == trunc.tolist() == [0, 0]
    obs, rew, term, trunc, info = env.step(torch.tensor([0, 1]))
    assert term.tolist() == [False, True] and trunc.tolist() == [False, False]
    assert term.dtype == trunc.dtype == torch.bool
    fo = info["final_observations"]  # the current obs, env 1's row replaced by its final obs
    assert fo.dtype == torch.float32
    torch.testing.assert_close(fo, torch.tensor([[2.0, 2.5, 2.25], [-3.0, -2.5, -2.25]]))
    torch.testing.assert_close(obs, torch.tensor([[2.0, 2.5, 2.25], [3.0, 2.5, 2.25]]))
    _, _, term, trunc, info = env.step(torch.tensor([0, 1]))
    assert trunc.tolist() == [True, False]
    torch.testing.assert_close(
        info["final_observations"], torch.tensor([[-3.0, -3.5, -3.25], [4.0, 3.5, 3.25]])
    )


def test_gym_vector_env_dict_observations():
    script = {1: (np.array([True, False]), np.array([False, False]))}
    genv = RecordingVecEnv(spaces.Discrete(2), dict_obs=True, script=script)
    env = GymVectorEnv(genv)
    obs, _ = env.reset()
    assert set(obs) == {"a", "b"} and all(v.dtype == torch.float32 for v in obs.values())
    torch.testing.assert_close(obs["b"], 2 * obs["a"])
    obs, _, _, _, info = env.step(torch.tensor([0, 1]))
    fo = info["final_observations"]
    assert set(fo) == {"a", "b"}
    torch.testing.assert_close(fo["a"], torch.tensor([[-1.0, -1.5, -1.25], [2.0, 1.5, 1.25]]))
    torch.testing.assert_close(fo["b"], 2 * fo["a"])
    torch.testing.assert_close(obs["a"][0], torch.tensor([1.0, 1.5, 1.25]))


# --------------------------------------------------------------------------------------------
# MLPActorCritic
# --------------------------------------------------------------------------------------------


def _linears(seq):
    return [m for m in seq if isinstance(m, nn.Linear)]


def test_actor_critic_architecture_and_init():
    torch.manual_seed(0)
    p = MLPActorCritic(3, spaces.Discrete(2))  # hidden (64, 64) by default
    for net, out, head_gain in ((p.actor, 2, 0.01), (p.critic, 1, 1.0)):
        kinds = [type(m) for m in net]
        assert kinds == [nn.Linear, nn.Tanh, nn.Linear, nn.Tanh, nn.Linear]
        shapes = [tuple(m.weight.shape) for m in _linears(net)]
        assert shapes == [(64, 3), (64, 64), (out, 64)]
        for layer, gain in zip(
            _linears(net), (math.sqrt(2.0), math.sqrt(2.0), head_gain), strict=True
        ):
            sv = torch.linalg.svdvals(layer.weight.detach().double())  # orthogonal times gain
            torch.testing.assert_close(sv, torch.full_like(sv, gain), rtol=1e-5, atol=1e-7)
            assert torch.equal(layer.bias, torch.zeros_like(layer.bias))
    assert p.discrete and p.obs_dim == 3 and p.n_out == 2 and p.action_start == 0
    assert not hasattr(p, "log_std")
    q = MLPActorCritic(4, spaces.Box(-1.0, 1.0, (2,)), hidden=(5,))
    assert not q.discrete and q.n_out == 2 and q.obs_dim == 4
    assert [tuple(m.weight.shape) for m in _linears(q.actor)] == [(5, 4), (2, 5)]
    assert torch.equal(q.log_std, torch.zeros(2)) and isinstance(q.log_std, nn.Parameter)
    lin = MLPActorCritic(4, spaces.Discrete(3), hidden=())  # no hidden layer: linear
    assert [type(m) for m in lin.actor] == [nn.Linear]
    assert MLPActorCritic(np.int64(2), spaces.Discrete(2), hidden=[np.int64(1)]).obs_dim == 2


def test_actor_critic_checks():
    for args, message in [
        ((0, spaces.Discrete(2)), "obs_dim must be an integer >= 1, got 0"),
        ((3, spaces.Discrete(2), (4, 0)), "hidden layer size must be an integer >= 1, got 0"),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            MLPActorCritic(*args)
    for space in (spaces.Box(-1.0, 1.0, (2, 2)), spaces.MultiDiscrete([2, 2])):
        with pytest.raises(
            ValueError, match=exactly(f"action_space must be Discrete or a 1-d Box, got {space}")
        ):
            MLPActorCritic(3, space)


class _SpacesOnly:
    def __init__(self, obs_space, action_space):
        self.single_observation_space, self.single_action_space = obs_space, action_space


def test_actor_critic_for_env():
    env = _SpacesOnly(spaces.Box(-1.0, 1.0, (2, 3)), spaces.Discrete(4))
    p = MLPActorCritic.for_env(env, hidden=(7,))
    assert p.obs_dim == 6 and p.n_out == 4
    assert [tuple(m.weight.shape) for m in _linears(p.critic)] == [(7, 6), (1, 7)]
    assert [tuple(m.weight.shape) for m in _linears(MLPActorCritic.for_env(env).critic)] == [
        (64, 6), (64, 64), (1, 64),
    ]  # fmt: skip
    with pytest.raises(
        ValueError, match=exactly("observation space must be a Box, got Discrete(3)")
    ):
        MLPActorCritic.for_env(_SpacesOnly(spaces.Discrete(3), spaces.Discrete(2)))


def _fixed_logits(policy, logits):
    with torch.no_grad():
        policy.actor[-1].weight.zero_()
        policy.actor[-1].bias.copy_(torch.as_tensor(logits))


def test_discrete_actor_samples_softmax_and_evaluates_with_start():
    probs = torch.tensor([0.5, 0.3, 0.2])
    torch.manual_seed(0)
    p = MLPActorCritic(2, spaces.Discrete(3, start=2), hidden=(4,))
    _fixed_logits(p, probs.log())
    obs = torch.randn(20000, 2)
    out = p(obs)
    assert out.action.dtype == torch.long and set(out.action.unique().tolist()) == {2, 3, 4}
    freq = torch.bincount(out.action - 2, minlength=3).float() / 20000
    torch.testing.assert_close(freq, probs, rtol=0, atol=0.02)  # Gumbel-max draws softmax
    torch.testing.assert_close(out.log_prob, probs.log()[out.action - 2], rtol=0, atol=1e-6)
    assert out.env_kwargs == {}
    # evaluating given actions (offset by start) and the entropy
    given = torch.tensor([4, 2, 3])
    ev = p(obs[:3], action=given)
    assert torch.equal(ev.action, given)
    torch.testing.assert_close(ev.log_prob, probs.log()[[2, 0, 1]], rtol=0, atol=1e-6)
    ref = Categorical(probs=probs).entropy()
    torch.testing.assert_close(ev.entropy, ref.expand(3), rtol=0, atol=1e-6)
    torch.testing.assert_close(ev.value, p.critic(obs[:3])[:, 0])
    assert ev.value.shape == (3,)
    # without an offset the sampled actions are the indices themselves
    q = MLPActorCritic(2, spaces.Discrete(3), hidden=(4,))
    _fixed_logits(q, probs.log())
    a = q(obs).action
    assert set(a.unique().tolist()) == {0, 1, 2}
    freq = torch.bincount(a, minlength=3).float() / 20000
    torch.testing.assert_close(freq, probs, rtol=0, atol=0.02)


def test_box_actor_is_a_diagonal_gaussian():
    torch.manual_seed(1)
    p = MLPActorCritic(3, spaces.Box(-1.0, 1.0, (2,)), hidden=(4,)).double()
    with torch.no_grad():
        p.log_std.copy_(torch.tensor([0.3, -0.2]))
    obs = torch.randn(5, 4, 3, dtype=F64)  # 5 rows of 4 agents sharing the parameters
    act = torch.randn(5, 4, 2, dtype=F64)
    out = p(obs, action=act)
    mu, std = p.actor(obs), p.log_std.exp()
    assert out.log_prob.shape == out.entropy.shape == out.value.shape == (5, 4)
    torch.testing.assert_close(out.log_prob, Normal(mu, std).log_prob(act).sum(-1))
    torch.testing.assert_close(out.entropy, Normal(mu, std).entropy().sum(-1))
    assert torch.equal(out.action, act)
    torch.manual_seed(2)
    sample = p(obs[:1, :1].expand(20000, 1, 3)).action  # one observation, many draws
    torch.testing.assert_close(sample.mean((0, 1)), mu[0, 0].detach(), rtol=0, atol=0.03)
    torch.testing.assert_close(sample.std((0, 1)), std.detach(), rtol=0, atol=0.03)


# --------------------------------------------------------------------------------------------
# Observation trees
# --------------------------------------------------------------------------------------------


def test_observation_tree_helpers():
    a, b = torch.arange(6.0).reshape(3, 2), torch.ones(3, 1)
    assert torch.equal(_tmap(torch.add, a, a), 2 * a)
    d = _tmap(torch.add, {"a": a, "b": b}, {"a": a, "b": 2 * b})
    assert set(d) == {"a", "b"} and torch.equal(d["a"], 2 * a) and torch.equal(d["b"], 3 * b)
    d1 = _tmap(lambda x: x[:1], {"a": a, "b": b})
    assert torch.equal(d1["a"], a[:1]) and torch.equal(d1["b"], b[:1])
    with pytest.raises(
        ValueError, match=exactly("observations must be a Tensor or a dict of Tensors, got list")
    ):
        _tmap(torch.neg, [a])
    buf = {"a": torch.zeros(2, 3, 2), "b": torch.zeros(2, 3, 1)}
    _twrite(buf, 1, {"a": a, "b": b})
    assert torch.equal(buf["a"][1], a) and torch.equal(buf["b"][1], b)
    assert not buf["a"][0].any()
    t = torch.zeros(2, 3, 2)
    _twrite(t, 0, a)
    assert torch.equal(t[0], a) and not t[1].any()
    assert _tleading(a) == 3 and _tleading({"b": torch.zeros(4, 2), "a": a}) == 4


# --------------------------------------------------------------------------------------------
# The running mean and variance (reward scaling)
# --------------------------------------------------------------------------------------------


def pooled(batches, prior=(1e-4, 0.0, 1.0)):
    """Count, mean and (biased) variance of the prior pseudo-sample pooled with ``batches``."""
    groups = [prior] + [(x.numel(), float(x.double().mean()), float(x.double().var(unbiased=False)))
                        for x in batches]  # fmt: skip
    n = sum(c for c, _, _ in groups)
    m = sum(c * mu for c, mu, _ in groups) / n
    v = sum(c * (var + (mu - m) ** 2) for c, mu, var in groups) / n
    return n, m, v


def test_running_mean_std_pools_batches():
    rms = _RunningMeanStd()
    assert rms.state_dict() == {"mean": 0.0, "var": 1.0, "count": 1e-4}
    g = torch.Generator().manual_seed(0)
    batches = [3.0 + 2.0 * torch.randn(5, 2, generator=g), torch.randn(7, generator=g) - 1.0]
    for k in range(len(batches)):
        rms.update(batches[k])
        n, m, v = pooled(batches[: k + 1])
        assert rms.count == pytest.approx(n, rel=1e-12)
        assert rms.mean == pytest.approx(m, rel=1e-12)
        assert rms.var == pytest.approx(v, rel=1e-12)
    other = _RunningMeanStd()
    other.load_state_dict({"count": np.float64(2), "var": torch.tensor(3.0), "mean": 1})
    assert other.state_dict() == {"mean": 1.0, "var": 3.0, "count": 2.0}
    assert all(type(x) is float for x in other.state_dict().values())


# --------------------------------------------------------------------------------------------
# A scripted torch vector env for the trainer
# --------------------------------------------------------------------------------------------


class ScriptedEnv:
    """E envs (of N agents when ``n_agents``); obs [E, (N,) 3] float64 = (env index, step / 10,
    episode step / 10); rewards standard normal from its own generator (recorded); ``script``
    maps a step k = 1, 2, ... to (terminated, truncated), each [E] or the reward shape; an env row
    whose entries all ended restarts its episode step (SAME_STEP, ``final_observations`` unless
    ``final`` is false)."""

    def __init__(self, n_envs=2, n_agents=None, script=None, final=True, bare=False):
        self.n_envs = n_envs
        self.shape = (n_envs,) if n_agents is None else (n_envs, n_agents)
        self.script, self.final, self.bare = script or {}, final, bare
        self.gen = torch.Generator().manual_seed(0)
        self.k, self.resets, self.rewards, self.actions = 0, [], [], []
        self.ep = torch.zeros(n_envs, dtype=F64)

    def _obs(self):
        lead = (-1, *([1] * (len(self.shape) - 1)))
        e = torch.arange(self.n_envs, dtype=F64).view(lead).expand(self.shape)
        ep = self.ep.view(lead).expand(self.shape) / 10
        return torch.stack([e, torch.full(self.shape, self.k / 10, dtype=F64), ep], -1)

    def reset(self, seed=None, options=None):
        self.resets.append((seed, options))
        self.ep = torch.zeros(self.n_envs, dtype=F64)
        return self._obs() if self.bare else (self._obs(), {})

    def step(self, actions):
        self.actions.append(actions)
        self.k += 1
        self.ep += 1
        rew = torch.randn(self.shape, generator=self.gen, dtype=F64)
        self.rewards.append(rew)
        none = torch.zeros(self.n_envs, dtype=torch.bool)
        term, trunc = (torch.as_tensor(x) for x in self.script.get(self.k, (none, none)))
        ended = (term | trunc).reshape(self.n_envs, -1)
        info = {"final_observations": None}
        if bool(ended.any()) and self.final:
            info["final_observations"] = self._obs()
        self.ep = torch.where(ended.all(1), 0.0, self.ep)
        return self._obs(), rew, term, trunc, info


def policy_for(seed=0, hidden=(8,)):
    torch.manual_seed(seed)
    return MLPActorCritic(3, spaces.Discrete(2), hidden=hidden).double()


def cfg(**kw):
    return PPOConfig(**{"anneal_lr": False, "n_minibatches": 1, **kw})


def flags(E, *ended):
    x = torch.zeros(E, dtype=torch.bool)
    x[list(ended)] = True
    return x


# --------------------------------------------------------------------------------------------
# The trainer: construction
# --------------------------------------------------------------------------------------------


class _NoReset:
    n_envs = 2

    def step(self, a): ...


class _NoStep:
    n_envs = 2

    def reset(self, seed=None, options=None): ...


class _NoEnvs:
    def reset(self, seed=None, options=None): ...

    def step(self, a): ...


class _ValueOnly:
    def get_value(self, obs): ...


def test_trainer_construction_checks():
    env, p = ScriptedEnv(), policy_for()
    for args, kwargs, message in [
        ((env, p, {"n_steps": 4}), {}, "config must be a PPOConfig, got dict"),
        ((env, nn.Linear(3, 2), cfg()), {}, "policy must be a torch.nn.Module with forward(obs, "
                                            "action) and get_value"),
        ((env, _ValueOnly(), cfg()), {}, "policy must be a torch.nn.Module with forward(obs, "
                                         "action) and get_value"),
        ((_NoReset(), p, cfg()), {}, "env must be a TorchVecEnv (it has no 'reset')"),
        ((_NoStep(), p, cfg()), {}, "env must be a TorchVecEnv (it has no 'step')"),
        ((_NoEnvs(), p, cfg()), {}, "env must be a TorchVecEnv (it has no 'n_envs')"),
        ((ScriptedEnv(n_envs=3), p, cfg(n_steps=5, n_minibatches=2)), {},
         "n_minibatches = 2 does not divide the batch B = n_steps * n_envs = 5 * 3 = 15"),
        ((env, p, cfg()), {"total_iterations": 0}, "total_iterations must be an integer >= 1, "
                                                   "got 0"),
        ((env, p, PPOConfig()), {}, "anneal_lr needs total_iterations (or "
                                    "PPOConfig(anneal_lr=False))"),
    ]:  # fmt: skip
        with pytest.raises(ValueError, match=exactly(message)):
            PPO(*args, **kwargs)
    bad_envs = ScriptedEnv()
    bad_envs.n_envs = 0
    with pytest.raises(ValueError, match=exactly("env.n_envs must be an integer >= 1, got 0")):
        PPO(bad_envs, p, cfg())
    frozen = policy_for()
    for q in frozen.parameters():
        q.requires_grad_(False)
    with pytest.raises(ValueError, match=exactly("policy has no trainable parameters")):
        PPO(env, frozen, cfg())


def test_trainer_construction():
    env = ScriptedEnv(n_envs=np.int64(3))
    p = policy_for()
    p.critic.requires_grad_(False)  # frozen parameters are not optimised
    ppo = PPO(env, p, cfg(n_steps=4, n_minibatches=2, learning_rate=0.02, adam_eps=1e-3),
              total_iterations=np.int64(5))  # fmt: skip
    assert type(ppo.n_envs) is int and ppo.n_envs == 3
    assert ppo.batch_size == 12 and ppo.minibatch_size == 6
    assert ppo.total_iterations == 5 and type(ppo.total_iterations) is int
    assert ppo.device == torch.device("cpu")
    assert ppo.iteration == ppo.global_step == ppo.agent_steps == 0
    assert ppo.episode_returns == [] and ppo.episode_lengths == []
    (group,) = ppo.optimizer.param_groups
    assert isinstance(ppo.optimizer, torch.optim.Adam)
    assert group["lr"] == 0.02 and group["eps"] == 1e-3
    ids = {id(q) for q in group["params"]}
    assert ids == {id(q) for q in p.actor.parameters()}
    assert PPO(env, p, cfg(n_steps=4)).total_iterations is None
    assert PPO(env, p, total_iterations=2).config == PPOConfig()


# --------------------------------------------------------------------------------------------
# The trainer: reset and collect
# --------------------------------------------------------------------------------------------


def test_reset_forwards_seed_and_options_and_takes_bare_observations():
    env = ScriptedEnv()
    ppo = PPO(env, policy_for(), cfg(n_steps=2))
    ppo.collect()  # the first collect resets, unseeded
    assert env.resets == [(None, None)]
    ppo.collect()  # later ones go on from the current observation
    assert env.resets == [(None, None)]
    ppo.reset(seed=3, options={"a": 1})
    assert env.resets[-1] == (3, {"a": 1})

    class SeedOnly(ScriptedEnv):
        def reset(self, seed=None):  # no options: PPO.reset(seed) must not pass any
            return super().reset(seed)

    env2 = SeedOnly()
    ppo2 = PPO(env2, policy_for(), cfg(n_steps=2))
    ppo2.reset(seed=4)
    assert env2.resets == [(4, None)]
    env3 = ScriptedEnv(bare=True)  # reset returning the observation alone
    ppo3 = PPO(env3, policy_for(), cfg(n_steps=2))
    ppo3.reset(seed=5)
    ro = ppo3.collect()
    assert ro.obs.shape == (2, 2, 3) and torch.equal(ro.obs[0], ScriptedEnv()._obs())


def test_episodes_span_rollouts():
    # env 1 terminates at step 2, env 0 is truncated at step 5: rollouts of 3 steps
    script = {2: (flags(2, 1), flags(2)), 5: (flags(2), flags(2, 0))}
    env = ScriptedEnv(script=script)
    ppo = PPO(env, policy_for(), cfg(n_steps=3))
    ppo.reset(seed=0)
    ppo.collect()
    r = torch.stack(env.rewards)
    assert ppo.episode_returns == pytest.approx([float(r[:2, 1].sum())], abs=1e-12)
    assert ppo.episode_lengths == [2]
    ro = ppo.collect()
    r = torch.stack(env.rewards)
    assert ppo.episode_returns == pytest.approx(
        [float(r[:2, 1].sum()), float(r[:5, 0].sum())], abs=1e-12
    )
    assert ppo.episode_lengths == [2, 5] and all(type(n) is int for n in ppo.episode_lengths)
    assert ppo._new_returns == pytest.approx([float(r[:5, 0].sum())]) and ppo._new_lengths == [5]
    assert ro.truncated[1].tolist() == [True, False] and not ro.terminated.any()
    ppo.collect()  # no episode ends in steps 7 to 9
    assert ppo._new_returns == [] and ppo._new_lengths == [] and len(ppo.episode_returns) == 2
    assert ppo.global_step == 3 * 3 * 2 and ppo.agent_steps == 3 * 3 * 2
    assert 0 < ppo._collect_time < 60


def test_multi_agent_episode_ends_when_all_agents_ended():
    # env 0: agent 0 terminates at step 2 alone (no episode), both agents end at step 4
    both = torch.ones(2, dtype=torch.bool)
    script = {
        2: (torch.tensor([[True, False], [False, False]]), torch.zeros(2, 2, dtype=torch.bool)),
        4: (torch.tensor([[True, True], [False, False]]), torch.zeros(2, 2, dtype=torch.bool)),
        5: (flags(2), flags(2, 1)),  # env 1 truncated, [E] flags broadcast to the agents
    }
    env = ScriptedEnv(n_agents=2, script=script)
    ppo = PPO(env, policy_for(), cfg(n_steps=5))
    ppo.reset(seed=0)
    ro = ppo.collect()
    r = torch.stack(env.rewards)  # [T, E, N]
    ret0 = (float(r[2:4, 0, 0].sum()) + float(r[:4, 0, 1].sum())) / 2
    ret1 = float(r[:5, 1].sum(0).mean())
    assert ppo.episode_returns == pytest.approx([ret0, ret1], abs=1e-12)
    assert ppo.episode_lengths == [4, 5]
    assert torch.equal(ro.truncated[4, 1], both) and ro.terminated[1].tolist() == [[1, 0], [0, 0]]
    assert ppo.agent_steps == 5 * 2 * 2 and ppo.global_step == 5 * 2


def test_terminated_step_needs_no_final_observation():
    env = ScriptedEnv(script={2: (flags(2, 1), flags(2))}, final=False)
    p = policy_for()
    ppo = PPO(env, p, cfg(n_steps=3, gamma=0.9, gae_lambda=0.8))
    ppo.reset(seed=0)
    ro = ppo.collect()
    assert math.isnan(float(ro.next_values[1, 1]))  # never used: no bootstrap
    assert bool(torch.isfinite(ro.advantages).all())
    assert float(ro.advantages[1, 1]) == pytest.approx(float(ro.rewards[1, 1] - ro.values[1, 1]))
    torch.testing.assert_close(
        ro.next_values[:, 0], torch.cat([ro.values[1:, 0], p.get_value(env._obs())[:1].detach()])
    )


def test_truncation_without_final_observation_is_refused():
    env = ScriptedEnv(script={3: (flags(2), flags(2, 1))}, final=False)
    ppo = PPO(env, policy_for(), cfg(n_steps=4))
    message = (
        "env 1 was truncated at step 2 but V(final observation) is not finite: the env must give "
        'info["final_observations"] (SAME_STEP autoreset)'
    )
    with pytest.raises(ValueError, match=exactly(message)):
        ppo.collect()


class Tamper(nn.Module):
    """Wraps an actor-critic; at forward call ``at`` sets the entry ``index`` of ``field``."""

    def __init__(self, inner, field=None, at=None, index=(), value=math.nan, out=None):
        super().__init__()
        self.inner, self.field, self.at, self.index, self.value = inner, field, at, index, value
        self.calls, self.out = 0, out

    def get_value(self, obs):
        return self.inner.get_value(obs)

    def forward(self, obs, action=None):
        out = self.inner(obs, action)
        self.calls += 1
        if self.out is not None:
            return self.out(out)
        if self.calls == self.at:
            x = getattr(out, self.field).clone()
            x[self.index] = self.value
            out = out._replace(**{self.field: x})
        return out


def test_non_finite_rollout_messages():
    for field, at, index, who in [
        ("value", 2, (1,), "policy returned NaN or infinite values (step 1, env 1)"),
        ("log_prob", 1, (1,), "policy returned NaN or infinite log_probs (step 0, env 1)"),
    ]:
        ppo = PPO(ScriptedEnv(), Tamper(policy_for(), field, at, index), cfg(n_steps=3))
        with pytest.raises(ValueError, match=exactly(who)):
            ppo.collect()
    # multi-agent [T, E, N]: the step and env of the first bad entry
    p = Tamper(policy_for(), "value", 3, (1, 0), math.inf)
    ppo = PPO(ScriptedEnv(n_agents=2), p, cfg(n_steps=3))
    with pytest.raises(
        ValueError, match=exactly("policy returned NaN or infinite values (step 2, env 1)")
    ):
        ppo.collect()

    class BadReward(ScriptedEnv):
        def step(self, actions):
            out = list(super().step(actions))
            if self.k == 2:
                out[1] = out[1].clone()
                out[1][1] = math.inf
            return tuple(out)

    ppo = PPO(BadReward(), policy_for(), cfg(n_steps=3))
    with pytest.raises(
        ValueError, match=exactly("env returned NaN or infinite rewards (step 1, env 1)")
    ):
        ppo.collect()


class Reshape(ScriptedEnv):
    """A ScriptedEnv whose step output ``index`` is replaced by ``fn(output)``."""

    def __init__(self, index, fn, **kw):
        super().__init__(**kw)
        self.index, self.fn = index, fn

    def step(self, actions):
        out = list(super().step(actions))
        out[self.index] = self.fn(out[self.index])
        return tuple(out)


LookAlike = collections.namedtuple("LookAlike", PolicyOutput._fields)


def test_first_step_checks():
    def run(env=None, policy=None):
        ppo = PPO(env or ScriptedEnv(), policy or policy_for(), cfg(n_steps=2))
        ppo.collect()

    cases = [
        (dict(policy=Tamper(policy_for(), out=lambda o: LookAlike(*o))),
         "policy.forward must return a PolicyOutput, got LookAlike"),
        (dict(env=Reshape(1, lambda r: torch.zeros(3, dtype=F64))),
         "env rewards have shape (3,), expected [2] or [2, N]"),
        (dict(env=Reshape(1, lambda r: r.sum())), "env rewards have shape (), expected [2] or [2, N]"),
        (dict(env=Reshape(1, lambda r: torch.zeros(2, device="meta"))),
         "env rewards are on meta, the trainer on cpu"),
        (dict(policy=Tamper(policy_for(), out=lambda o: o._replace(entropy=o.entropy[:1]))),
         "policy entropy has shape (1,); it must match the env's reward shape (2,)"),
        (dict(policy=Tamper(policy_for(), out=lambda o: o._replace(value=o.value[:, None]))),
         "policy value has shape (2, 1); it must match the env's reward shape (2,)"),
        (dict(policy=Tamper(policy_for(), out=lambda o: o._replace(log_prob=o.log_prob[:1]))),
         "policy log_prob has shape (1,); it must match the env's reward shape (2,)"),
        (dict(env=Reshape(2, lambda x: torch.zeros(3, dtype=torch.bool))),
         "terminated has shape (3,); it must be the reward shape (2,) or a leading part of it"),
        (dict(env=Reshape(3, lambda x: torch.zeros(2, 2, dtype=torch.bool))),
         "truncated has shape (2, 2); it must be the reward shape (2,) or a leading part of it"),
        (dict(policy=Tamper(policy_for(), out=lambda o: o._replace(action=torch.zeros(3)))),
         "policy actions have leading dimension 3, not 2"),
    ]  # fmt: skip
    for kwargs, message in cases:
        with pytest.raises(ValueError, match=exactly(message)):
            run(**kwargs)


class DictObs(ScriptedEnv):
    """ScriptedEnv with dict observations {"x": obs, "t": obs[..., 1:]}."""

    def _obs(self):
        o = super()._obs()
        return {"x": o, "t": o[..., 1:] * 1.0}


class DictPolicy(nn.Module):
    def __init__(self, inner):
        super().__init__()
        self.inner = inner

    def get_value(self, obs):
        return self.inner.get_value(obs["x"])

    def forward(self, obs, action=None):
        return self.inner(obs["x"], action)


def test_dict_observations_train_like_tensor_ones():
    script = {2: (flags(2, 1), flags(2)), 3: (flags(2), flags(2, 0))}
    c = cfg(n_steps=4, n_minibatches=2, update_epochs=2)
    a = PPO(ScriptedEnv(script=script), policy_for(), c)
    b = PPO(DictObs(script=script), DictPolicy(policy_for()), c)
    torch.manual_seed(3)
    ra = a.collect()
    sa = a.update(ra)
    torch.manual_seed(3)
    rb = b.collect()
    sb = b.update(rb)
    assert set(rb.obs) == {"x", "t"} and rb.obs["x"].shape == (4, 2, 3)
    assert torch.equal(rb.obs["x"], ra.obs) and torch.equal(rb.obs["t"], ra.obs[..., 1:])
    assert torch.equal(rb.advantages, ra.advantages)
    assert sa == pytest.approx(sb, nan_ok=True)
    for p, q in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        assert torch.equal(p, q)


# --------------------------------------------------------------------------------------------
# Reward scaling against a loop with pooled moments
# --------------------------------------------------------------------------------------------


def test_reward_scaling_matches_a_loop():
    # env 0 ends at the last step of the first rollout (step 3) and at steps 4 and 5
    script = {2: (flags(2, 1), flags(2)), 3: (flags(2), flags(2, 0)), 4: (flags(2), flags(2, 0)),
              5: (flags(2, 0), flags(2))}  # fmt: skip
    env = ScriptedEnv(script=script)
    gamma = 0.9
    ppo = PPO(env, policy_for(), cfg(n_steps=3, gamma=gamma, normalize_rewards=True))
    ppo.reset(seed=0)
    G, prev, seen = [0.0, 0.0], [False, False], []
    for _ in range(2):  # the discounted return carries over from one rollout to the next
        ro = ppo.collect()
        raw = torch.stack(env.rewards[-3:])
        Gs = torch.zeros(3, 2, dtype=F64)
        for t in range(3):
            for e in range(2):
                G[e] = float(raw[t, e]) + gamma * G[e] * (0.0 if prev[e] else 1.0)
                Gs[t, e] = G[e]
                prev[e] = bool(ro.ended[t, e])
        seen.append(Gs)
        n, m, v = pooled(seen)
        assert ppo.reward_rms.count == pytest.approx(n, rel=1e-12)
        assert ppo.reward_rms.mean == pytest.approx(m, rel=1e-12)
        assert ppo.reward_rms.var == pytest.approx(v, rel=1e-12)
        torch.testing.assert_close(ro.rewards, raw / math.sqrt(v + 1e-8), rtol=1e-12, atol=0)
        adv, ret = compute_gae(ro.rewards, ro.values, ro.next_values, ro.terminated, ro.ended,
                               gamma, ppo.config.gae_lambda)  # fmt: skip
        assert torch.equal(ro.advantages, adv) and torch.equal(ro.returns, ret)

    # tiny rewards: the 1e-8 under the square root matters
    class Tiny(ScriptedEnv):
        def step(self, actions):
            out = list(super().step(actions))
            out[1] = torch.tensor([1e-5, -1e-5], dtype=F64)
            return tuple(out)

    env3 = Tiny()
    ppo2 = PPO(env3, policy_for(), cfg(n_steps=1, normalize_rewards=True))
    ppo2.reset(seed=0)
    ppo2.reward_rms.load_state_dict({"mean": 0.0, "var": 0.0, "count": 1e12})
    ro = ppo2.collect()
    v = ppo2.reward_rms.var
    assert v < 1e-9
    torch.testing.assert_close(ro.rewards[0], torch.tensor([1e-5, -1e-5], dtype=F64)
                               / math.sqrt(v + 1e-8), rtol=1e-12, atol=0)  # fmt: skip


# --------------------------------------------------------------------------------------------
# The trainer: update
# --------------------------------------------------------------------------------------------


def test_current_lr():
    ppo = PPO(ScriptedEnv(), policy_for(), PPOConfig(n_steps=2, learning_rate=0.01),
              total_iterations=4)  # fmt: skip
    for k, lr in [(0, 0.01), (1, 0.0075), (3, 0.0025), (4, 0.0), (6, 0.0)]:
        ppo.iteration = k
        assert ppo.current_lr() == pytest.approx(lr, abs=1e-15)
    fixed = PPO(ScriptedEnv(), policy_for(), cfg(n_steps=2, learning_rate=0.01),
                total_iterations=4)  # fmt: skip
    fixed.iteration = 3
    assert fixed.current_lr() == 0.01


def _recording(monkeypatch):
    """Record every minibatch's stats and gradient norm seen by PPO.update."""
    calls = {"stats": [], "norms": []}
    loss_fn, clip_fn = rl.ppo.ppo_loss, torch.nn.utils.clip_grad_norm_

    def loss(*args, **kwargs):
        out = loss_fn(*args, **kwargs)
        calls["stats"].append({k: v.clone() for k, v in out[1].items()})
        return out

    def clip(*args, **kwargs):
        norm = clip_fn(*args, **kwargs)
        calls["norms"].append(norm.clone())
        return norm

    monkeypatch.setattr(rl.ppo, "ppo_loss", loss)
    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", clip)
    return calls


def _trainer(**kw):
    script = {2: (flags(2, 1), flags(2)), 5: (flags(2), flags(2, 0))}
    c = PPOConfig(**{"n_steps": 6, "n_minibatches": 3, "update_epochs": 3, "learning_rate": 0.01,
                     "ent_coef": 0.01, **kw})  # fmt: skip
    return PPO(ScriptedEnv(script=script), policy_for(), c, total_iterations=4)


def test_update_statistics_are_means_over_minibatches(monkeypatch):
    ppo = _trainer()
    ppo.reset(seed=0)
    torch.manual_seed(0)
    ro = ppo.collect()
    ppo.iteration = 1  # annealed: lr (1 - 1/4)
    calls = _recording(monkeypatch)
    stats = ppo.update(ro)
    assert set(stats) == {"policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac",
                          "grad_norm", "explained_variance", "lr", "epochs", "iteration"}  # fmt: skip
    assert len(calls["stats"]) == len(calls["norms"]) == 9  # 3 epochs x 3 minibatches
    for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac"):
        expected = sum(float(s[k]) for s in calls["stats"]) / 9
        assert stats[k] == pytest.approx(expected, rel=1e-12, abs=1e-15), k
    assert stats["grad_norm"] == pytest.approx(sum(float(n) for n in calls["norms"]) / 9)
    assert all(type(v) is float for v in stats.values())
    assert stats["lr"] == pytest.approx(0.0075, abs=1e-15)
    assert ppo.optimizer.param_groups[0]["lr"] == stats["lr"]
    assert stats["epochs"] == 3.0 and stats["iteration"] == 2.0 and ppo.iteration == 2
    ev = explained_variance(ro.values.reshape(-1), ro.returns.reshape(-1))
    assert stats["explained_variance"] == pytest.approx(ev, rel=1e-12)
    with pytest.raises(ValueError, match=exactly("rollout has 3 x 2 rows, the trainer expects 12")):
        ppo.update(dataclasses.replace(ro, rewards=ro.rewards[:3]))


def test_target_kl_stops_after_the_first_epoch_whose_mean_kl_exceeds_it(monkeypatch):
    def run(target_kl):
        ppo = _trainer(update_epochs=4, target_kl=target_kl)
        ppo.reset(seed=0)
        torch.manual_seed(0)
        ro = ppo.collect()
        calls = _recording(monkeypatch)
        stats = ppo.update(ro)
        kl = [float(torch.stack([s["approx_kl"] for s in calls["stats"][i : i + 3]]).mean())
              for i in range(0, len(calls["stats"]), 3)]  # fmt: skip
        return stats, kl, params(ppo.policy)

    stats, kl, free = run(None)
    assert stats["epochs"] == 4.0 and len(kl) == 4 and kl[0] > 0
    assert stats["approx_kl"] == pytest.approx(np.mean(kl), rel=1e-12)
    assert run(100.0)[0]["epochs"] == 4.0
    for target in (kl[0], kl[1], kl[0] / 2, kl[2]):
        # the epochs stop after epoch j: the first whose mean KL is above the target (strictly)
        j = next((i + 1 for i, x in enumerate(kl) if x > target), 4)
        st, kl2, _ = run(target)
        assert st["epochs"] == float(j) and kl2 == kl[:j]
    assert torch.equal(run(100.0)[2], free)


def params(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()])


class SqrtValue(nn.Module):
    """Uniform policy over 2 actions; V = sqrt(w) with w = 0: finite, with an infinite gradient."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.zeros((), dtype=F64))

    def get_value(self, obs):
        return self.w.sqrt() + 0 * obs[..., 0]

    def forward(self, obs, action=None):
        shape = obs.shape[:-1]
        if action is None:
            action = torch.zeros(shape, dtype=torch.long)
        lp = torch.full(shape, math.log(0.5), dtype=F64)
        return PolicyOutput(action, lp, torch.full_like(lp, math.log(2)), self.get_value(obs), {})


def test_non_finite_gradient_norm_raises_before_stepping():
    ppo = PPO(ScriptedEnv(), SqrtValue(), cfg(n_steps=3))
    ppo.reset(seed=0)
    ro = ppo.collect()
    assert bool((ro.returns != 0).all())
    with pytest.raises(
        NonFiniteLossError,
        match=r"^gradient norm is (inf|nan) at iteration 0; the optimizer was not stepped$",
    ):
        ppo.update(ro)
    assert (
        float(ppo.policy.w.detach()) == 0.0 and len(ppo.optimizer.state) == 0 and ppo.iteration == 0
    )


def test_non_finite_loss_message():
    ppo = PPO(ScriptedEnv(), policy_for(), cfg(n_steps=4))
    ppo.reset(seed=0)
    ro = ppo.collect()
    ppo.iteration = 2
    with torch.no_grad():
        ppo.policy.critic[-1].bias.fill_(math.inf)
    with pytest.raises(
        NonFiniteLossError,
        match=r"^PPO loss is inf at iteration 2 \(policy loss -?\d\S*, value loss inf, "
        r"entropy \d\S*\); the optimizer was not stepped$",
    ):
        ppo.update(ro)
    assert ppo.iteration == 2


# --------------------------------------------------------------------------------------------
# train_iteration and checkpoints
# --------------------------------------------------------------------------------------------


def test_train_iteration_stats():
    ppo = _trainer(n_steps=3, n_minibatches=2, update_epochs=1)
    ppo.reset(seed=0)
    t0 = time.perf_counter()
    s1 = ppo.train_iteration()  # env 1 terminates at step 2
    elapsed = time.perf_counter() - t0
    assert s1["iteration"] == 1 and s1["global_step"] == 6 and s1["agent_steps"] == 6
    # the counters are ints (update's own "iteration" is a float), sps floats
    assert [type(s1[k]) for k in ("iteration", "global_step", "agent_steps", "n_episodes")] == [
        int, int, int, int,
    ]  # fmt: skip
    assert s1["n_episodes"] == 1 and s1["episode_length"] == 2.0
    assert s1["episode_return"] == pytest.approx(ppo.episode_returns[0], abs=1e-12)
    assert 6 / elapsed <= s1["sps"] <= s1["collect_sps"] < 1e9
    s2 = ppo.train_iteration()  # env 0 truncated at step 5
    assert s2["n_episodes"] == 1 and s2["episode_length"] == 5.0 and s2["iteration"] == 2
    s3 = ppo.train_iteration()
    assert s3["n_episodes"] == 0 and "episode_return" not in s3 and "episode_length" not in s3
    assert s3["global_step"] == 18


def test_state_dict_contents_and_rng_option():
    ppo = _trainer(n_steps=3, normalize_rewards=True)
    ppo.train_iteration()
    state = ppo.state_dict()
    assert set(state) == {"policy", "optimizer", "iteration", "global_step", "agent_steps",
                          "reward_rms", "config", "total_iterations", "torch_rng_state"}  # fmt: skip
    assert state["config"] == dataclasses.asdict(ppo.config) and state["total_iterations"] == 4
    assert (state["iteration"], state["global_step"], state["agent_steps"]) == (1, 6, 6)
    assert state["reward_rms"] == ppo.reward_rms.state_dict()
    assert torch.equal(state["torch_rng_state"], torch.get_rng_state())
    other = _trainer(n_steps=3, normalize_rewards=True)
    other.reset(seed=0)
    resets = len(other.env.resets)
    torch.manual_seed(9)
    expected = torch.rand(3)
    torch.manual_seed(9)
    state["iteration"], state["global_step"] = np.int64(1), 6.0
    other.load_state_dict(state, restore_rng=False)  # torch's RNG is left alone
    assert torch.equal(torch.rand(3), expected)
    assert type(other.iteration) is int and type(other.global_step) is int
    assert other.agent_steps == 6 and other.reward_rms.state_dict() == ppo.reward_rms.state_dict()
    assert torch.equal(params(other.policy), params(ppo.policy))
    other.collect()  # the env is not in the checkpoint: the next collect resets it
    assert len(other.env.resets) == resets + 1


def test_gym_vector_env_puts_everything_on_its_device():
    script = {1: (np.array([True, False]), np.array([False, False]))}
    for dict_obs in (False, True):
        genv = RecordingVecEnv(spaces.Discrete(2), dict_obs=dict_obs, script=script)
        env = GymVectorEnv(genv, device="meta")
        assert env.device == torch.device("meta")
        obs, _ = env.reset()
        out = env.step(torch.tensor([0, 1]))
        tensors = [obs, *out[:4], out[4]["final_observations"]]
        tensors = [v for x in tensors for v in (x.values() if isinstance(x, dict) else [x])]
        assert len(tensors) == (9 if dict_obs else 6)
        assert all(t.device.type == "meta" for t in tensors)


def test_nan_gaussian_actor_gives_nan_log_probs_not_a_validation_error():
    torch.manual_seed(0)
    p = MLPActorCritic(3, spaces.Box(-1.0, 1.0, (2,)), hidden=(4,)).double()
    ppo = PPO(ScriptedEnv(), p, cfg(n_steps=2))
    ppo.reset(seed=0)
    ro = ppo.collect()
    with torch.no_grad():
        p.actor[-1].bias.fill_(math.nan)
    out = p(ro.obs[0], action=ro.actions[0])  # no distribution argument checks: NaN flows
    assert bool(out.log_prob.isnan().all()) and bool(out.entropy.isfinite().all())
    with pytest.raises(NonFiniteLossError, match=r"^PPO loss is nan at iteration 0 "):
        ppo.update(ro)
    with pytest.raises(
        ValueError, match=exactly("policy returned NaN or infinite log_probs (step 0, env 0)")
    ):
        ppo.collect()


def test_cuda_rng_state_is_saved_and_restored_on_a_cuda_trainer_only(monkeypatch):
    # torch.cuda's RNG functions replaced by recorders: the checkpoint logic runs without a GPU
    fake, calls = torch.arange(4, dtype=torch.uint8), []
    monkeypatch.setattr(torch.cuda, "get_rng_state", lambda device: (fake, device))
    monkeypatch.setattr(torch.cuda, "set_rng_state", lambda s, device: calls.append((s, device)))

    def trainer(device):
        return PPO(ScriptedEnv(), policy_for(), cfg(n_steps=2), device=device)

    gpu, cpu = trainer("cuda"), trainer("cpu")
    state = gpu.state_dict()
    assert state["cuda_rng_state"] == (fake, torch.device("cuda"))
    assert "cuda_rng_state" not in cpu.state_dict()
    state["cuda_rng_state"] = fake
    gpu.load_state_dict(state)
    assert len(calls) == 1 and calls[0][0] is fake and calls[0][1] == torch.device("cuda")
    gpu.load_state_dict(state, restore_rng=False)
    cpu.load_state_dict(state)  # a CUDA checkpoint on a CPU trainer: CUDA is left alone
    del state["cuda_rng_state"]
    gpu.load_state_dict(state)  # a CPU checkpoint on a CUDA trainer: nothing to restore
    assert len(calls) == 1


def test_update_passes_the_configured_loss_options(monkeypatch):
    # no advantage normalisation, no value clipping, vf_coef 0.7, ent_coef 0.01, clip_coef 1e-4
    ppo = _trainer(norm_adv=False, clip_vloss=False, vf_coef=0.7, clip_coef=1e-4,
                   update_epochs=2, n_minibatches=2)  # fmt: skip
    ppo.reset(seed=0)
    torch.manual_seed(0)
    ro = ppo.collect()
    calls, loss_fn = [], rl.ppo.ppo_loss

    def loss(*args, **kwargs):
        out = loss_fn(*args, **kwargs)
        calls.append((tuple(a.detach().clone() for a in args), out[0].detach(), out[1]))
        return out

    monkeypatch.setattr(rl.ppo, "ppo_loss", loss)
    ppo.update(ro)
    assert len(calls) == 4
    clipped_differs = False
    raw = set(ro.advantages.flatten().tolist())
    for (_, _, adv, new_v, old_v, ret, _), total, st in calls:
        assert set(adv.tolist()) <= raw  # the advantages as collected, not normalised
        assert float(st["value_loss"]) == pytest.approx(float(value_loss(new_v, old_v, ret, None)))
        clipped_differs |= float(value_loss(new_v, old_v, ret, 1e-4)) > float(st["value_loss"])
        expected = st["policy_loss"] + 0.7 * st["value_loss"] - 0.01 * st["entropy"]
        assert float(total) == pytest.approx(float(expected), rel=1e-12)
    assert clipped_differs  # clipping would have changed a value loss
    assert float(ro.advantages.mean().abs()) > 1e-3  # normalising would have changed them


class SometimesUsed(nn.Module):
    """An actor-critic with an extra parameter w that only env 1's rows use (V += w)."""

    def __init__(self):
        super().__init__()
        self.inner, self.w = policy_for(), nn.Parameter(torch.zeros((), dtype=F64))
        self.used = []

    def get_value(self, obs):
        return self.inner.get_value(obs)

    def forward(self, obs, action=None):
        out = self.inner(obs, action)
        rows = obs[..., 0] > 0.5
        if action is not None:
            self.used.append(bool(rows.any()))
        if bool(rows.any()):
            out = out._replace(value=torch.where(rows, out.value + self.w, out.value))
        return out


def test_a_parameter_unused_by_a_minibatch_is_not_stepped():
    p = SometimesUsed()
    ppo = PPO(ScriptedEnv(), p, cfg(n_steps=2, n_minibatches=4, update_epochs=3))
    ppo.reset(seed=0)
    torch.manual_seed(1)
    ro = ppo.collect()
    w_after = []
    ppo.optimizer.register_step_post_hook(lambda *_: w_after.append(float(p.w.detach())))
    ppo.update(ro)
    assert len(w_after) == len(p.used) == 12
    moved_then_unused = False
    for k in range(1, 12):
        if not p.used[k]:  # its gradient is None (zero_grad sets it so): Adam leaves w alone
            assert w_after[k] == w_after[k - 1]
            moved_then_unused |= any(p.used[:k])
        else:
            assert w_after[k] != w_after[k - 1]
    assert moved_then_unused


def test_ppo_loss_statistics_use_the_log_ratio():
    # old log-probabilities far from 0: rho = exp(new - old) = (1.5, 0.9)
    old_lp = torch.tensor([-0.7, -2.0], dtype=F64)
    new_lp = old_lp + torch.tensor([math.log(1.5), math.log(0.9)], dtype=F64)
    z = torch.zeros(2, dtype=F64)
    adv = torch.tensor([1.0, -1.0], dtype=F64)
    loss, st = ppo_loss(new_lp, old_lp, adv, z, z, z, z, clip_coef=0.2)
    kl = ((0.5 - math.log(1.5)) + (-0.1 - math.log(0.9))) / 2
    assert float(st["approx_kl"]) == pytest.approx(kl, abs=1e-12)
    assert float(st["clipfrac"]) == 0.5
    assert float(loss) == pytest.approx((-1.2 + 0.9) / 2, abs=1e-12)


def test_discrete_actor_on_agent_rows_normalises_over_actions():
    torch.manual_seed(3)
    p = MLPActorCritic(3, spaces.Discrete(4), hidden=(5,)).double()
    obs = torch.randn(6, 2, 3, dtype=F64)  # 6 rows of 2 agents
    act = torch.randint(0, 4, (6, 2))
    out = p(obs, action=act)
    dist = Categorical(logits=p.actor(obs))
    torch.testing.assert_close(out.log_prob, dist.log_prob(act))
    torch.testing.assert_close(out.entropy, dist.entropy())


def test_multi_agent_truncation_without_final_observation_is_refused():
    trunc = torch.tensor([[False, False], [True, True]])
    env = ScriptedEnv(n_agents=2, script={2: (torch.zeros(2, 2, dtype=torch.bool), trunc)},
                      final=False)  # fmt: skip
    ppo = PPO(env, policy_for(), cfg(n_steps=3))
    message = (
        "env 1 was truncated at step 1 but V(final observation) is not finite: the env must give "
        'info["final_observations"] (SAME_STEP autoreset)'
    )
    with pytest.raises(ValueError, match=exactly(message)):
        ppo.collect()


# --------------------------------------------------------------------------------------------
# What the complete campaign (learning test deselected) left alive
# --------------------------------------------------------------------------------------------


def test_the_policys_env_kwargs_reach_env_step():
    """PolicyOutput.env_kwargs (e.g. the Gibbs policy's action_distributions) go to env.step."""

    class KwargsEnv(ScriptedEnv):
        def __init__(self):
            super().__init__()
            self.kwargs = []

        def step(self, actions, **kwargs):
            self.kwargs.append(kwargs)
            return super().step(actions)

    class WithKwargs(nn.Module):
        def __init__(self):
            super().__init__()
            self.inner = policy_for()

        def forward(self, obs, action=None):
            out = self.inner(obs, action)
            return out._replace(env_kwargs={"action_distributions": out.log_prob.exp()})

        def get_value(self, obs):
            return self.inner.get_value(obs)

    env = KwargsEnv()
    ppo = PPO(env, WithKwargs(), cfg(n_steps=3))
    ro = ppo.collect()
    assert len(env.kwargs) == 3
    for t, kw in enumerate(env.kwargs):
        assert set(kw) == {"action_distributions"}
        assert torch.allclose(kw["action_distributions"], ro.log_probs[t].exp())


@pytest.mark.parametrize("flag", ["terminated", "truncated"])
def test_a_flag_of_the_wrong_shape_is_named_in_the_error(flag):
    bad = torch.zeros(2, 1, dtype=torch.bool)  # not the reward shape (2,) nor a leading part
    ok = torch.zeros(2, dtype=torch.bool)
    # at step 2: the first step's own check (_check_first_step) catches it at step 1
    script = {2: (bad, ok) if flag == "terminated" else (ok, bad)}
    ppo = PPO(ScriptedEnv(script=script), policy_for(), cfg(n_steps=2))
    with pytest.raises(
        ValueError, match=rf"^{flag} has shape \(2, 1\); it must be the reward shape \(2,\)"
    ):
        ppo.collect()


def test_config_takes_numpy_scalars_and_stores_python_numbers():
    """rl/_checks.py says numpy scalars are accepted; np.float32 learning rates were refused."""
    import dataclasses
    import json

    cfg = PPOConfig(
        learning_rate=np.float32(3e-4), gamma=np.float64(0.9), n_steps=np.int64(8),
        target_kl=np.float32(0.02), ent_coef=np.float32(0.0),
    )  # fmt: skip
    assert cfg.learning_rate == float(np.float32(3e-4)) and type(cfg.learning_rate) is float
    assert type(cfg.gamma) is float and type(cfg.n_steps) is int
    json.dumps(dataclasses.asdict(cfg))  # what a checkpoint's run.json holds
    for bad in (np.bool_(True), np.float32("nan"), np.float32(-1.0)):
        message = f"learning_rate must be a positive finite number, got {bad!r}"
        with pytest.raises(ValueError, match=exactly(message)):
            PPOConfig(learning_rate=bad)
