"""Values, defaults and messages of rl.reinforce_algorithms that surviving mutants changed (issue 15).

The oracle is a plain numpy loop over Algorithms 1-3 for the tabular softmax policy and the tabular
value function (grad log pi(a|s) = e_a - pi(.|s) on row s of theta, masked actions excluded from
pi; grad V(s) = e_s), fed with the episode the library collects (replayed with the same seeds) and
with returns-to-go summed term by term.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from rl.envs import TreasureHuntEnv
from rl.policies import GaussianPolicy, SoftmaxPolicy, ValueFunction
from rl.reinforce_algorithms import (
    History,
    Settings,
    batch_returns,
    collect_episode,
    collect_synchronous,
    discounted_returns,
    reinforce,
    reinforce_batched,
    reinforce_with_baseline,
)

torch.set_num_threads(1)


def exactly(message):
    return "^" + re.escape(message) + "$"


# ---------------------------------------------------------------------------------------------
# The oracle
# ---------------------------------------------------------------------------------------------


def slow_returns(rewards, gamma, last_value=0.0):
    """g_t = sum_{k=t+1}^{T} gamma^{k-t-1} r_k + gamma^{T-t} V(s_T), rewards[k-1] = r_k."""
    T = len(rewards)
    return np.array(
        [
            sum(gamma ** (k - t - 1) * rewards[k - 1] for k in range(t + 1, T + 1))
            + gamma ** (T - t) * last_value
            for t in range(T)
        ]
    )


def masked_softmax(logits, mask):
    x = np.array(logits, dtype=np.float64)
    if mask is not None:
        x[~np.asarray(mask, bool)] = -np.inf
    e = np.exp(x - x.max())
    return e / e.sum()


def oracle(data, theta0, w0, *, gamma, lr_p, lr_v, update, discount_weight, bootstrap):
    """theta, w, mean policy loss, mean value loss after one iteration of Algorithms 1-3.

    ``data``: states, actions, valid [T, K]; rewards [T, K]; masks [T, K, A] or None; lengths,
    truncated, final states [K]. ``w0`` None: Algorithm 1 (no value function)."""
    S, A, valid, R = data["states"], data["actions"], data["valid"], data["rewards"]
    masks = data["masks"]
    T, K = S.shape
    g = np.zeros((T, K))
    for k in range(K):
        L = data["lengths"][k]
        boot = w0 is not None and bootstrap and data["truncated"][k]
        last = w0[data["final"][k]] if boot else 0.0
        g[:L, k] = slow_returns(R[:L, k], gamma, last)
    n_terms = valid.sum()
    theta = np.array(theta0, dtype=np.float64)
    w = None if w0 is None else np.array(w0, dtype=np.float64)
    p_total = v_total = 0.0
    steps = [list(range(T))] if update == "episode" else [[t] for t in range(T)]
    for ts in steps:
        d_theta, d_w = np.zeros_like(theta), None if w is None else np.zeros_like(w)
        for t in ts:
            weight = gamma**t if discount_weight else 1.0
            for k in range(K):
                if not valid[t, k]:
                    continue
                s, a = S[t, k], A[t, k]
                adv = g[t, k]
                if w is not None:
                    adv = g[t, k] - w[s]
                    v_total += 0.5 * adv**2
                    d_w[s] += adv / K
                pi = masked_softmax(theta[s], None if masks is None else masks[t, k])
                p_total -= weight * adv * math.log(pi[a])
                d_theta[s] += weight * adv * (np.eye(len(pi))[a] - pi) / K
        theta += lr_p * d_theta
        if w is not None:
            w += lr_v * d_w
    return theta, w, p_total / n_terms, (None if w is None else v_total / n_terms)


def episode_data(ep):
    return {
        "states": ep.obs.argmax(-1).numpy()[:, None],
        "actions": ep.actions.numpy()[:, None],
        "valid": np.ones((len(ep), 1), bool),
        "rewards": ep.rewards[:, None],
        "masks": None if ep.masks is None else ep.masks[:, None],
        "lengths": [len(ep)],
        "truncated": [ep.truncated],
        "final": [int(ep.final_obs.argmax())],
    }


def batch_data(b):
    return {
        "states": b.obs.argmax(-1).numpy(),
        "actions": b.actions.numpy(),
        "valid": b.valid,
        "rewards": b.rewards,
        "masks": b.masks,
        "lengths": b.lengths,
        "truncated": b.truncated,
        "final": b.final_obs.argmax(-1).numpy(),
    }


THETA0 = np.random.default_rng(3).normal(size=(4, 4)) * 0.7
W0 = np.array([1.0, -2.0, 0.5, 3.0])


def value_table(V):
    return V.v[0].weight.detach().double().numpy().ravel()


# Episodes these seeds give (checked below): "fixed", seed 2: ten steps, truncated, rewards
# 0 0 0 0 -5 -5 -5 -1 0 0 with masks all ones; "adjacent", seed 6: six steps, terminated, with
# the on-grid masks; "adjacent" with 3 envs, seed 2, at most 3 steps: lengths 2, 3, 3 with the
# last two truncated.
CASES = {"fixed": ({"actions": "fixed"}, 2), "adjacent": ({"actions": "adjacent"}, 6)}


@pytest.mark.parametrize("case", ["fixed", "adjacent"])
@pytest.mark.parametrize("update", ["per_step", "episode"])
@pytest.mark.parametrize("discount_weight", [False, True])
def test_reinforce_matches_the_slow_loop(case, update, discount_weight):
    kw, seed = CASES[case]
    policy = SoftmaxPolicy.tabular(4, 4, THETA0)
    ep = collect_episode(
        TreasureHuntEnv(**kw), copy.deepcopy(policy), torch.Generator().manual_seed(seed), seed
    )
    assert np.abs(ep.rewards).sum() > 0
    h = reinforce(
        TreasureHuntEnv(**kw),
        policy,
        n_episodes=1,
        lr=0.1,
        gamma=0.9,
        seed=seed,
        update=update,
        discount_weight=discount_weight,
    )
    theta, _, p_loss, _ = oracle(
        episode_data(ep),
        THETA0,
        None,
        gamma=0.9,
        lr_p=0.1,
        lr_v=None,
        update=update,
        discount_weight=discount_weight,
        bootstrap=False,
    )
    np.testing.assert_allclose(policy.table(), theta, atol=2e-6)
    np.testing.assert_allclose(h.policy_losses, [p_loss], rtol=1e-5)
    assert h.value_losses == []  # no value function, no value loss
    assert h.algorithm == "reinforce"


@pytest.mark.parametrize("case", ["fixed", "adjacent"])
@pytest.mark.parametrize("update", ["per_step", "episode"])
@pytest.mark.parametrize("bootstrap", [True, False])
def test_reinforce_with_baseline_matches_the_slow_loop(case, update, bootstrap):
    kw, seed = CASES[case]
    policy, V = SoftmaxPolicy.tabular(4, 4, THETA0), ValueFunction.tabular(4, W0)
    ep = collect_episode(
        TreasureHuntEnv(**kw), copy.deepcopy(policy), torch.Generator().manual_seed(seed), seed
    )
    h = reinforce_with_baseline(
        TreasureHuntEnv(**kw),
        policy,
        V,
        n_episodes=1,
        lr_policy=0.1,
        lr_value=0.2,
        gamma=0.9,
        seed=seed,
        update=update,
        discount_weight=True,
        bootstrap_truncated=bootstrap,
    )
    theta, w, p_loss, v_loss = oracle(
        episode_data(ep),
        THETA0,
        W0,
        gamma=0.9,
        lr_p=0.1,
        lr_v=0.2,
        update=update,
        discount_weight=True,
        bootstrap=bootstrap,
    )
    np.testing.assert_allclose(policy.table(), theta, atol=2e-6)
    np.testing.assert_allclose(value_table(V), w, atol=2e-6)
    np.testing.assert_allclose(h.policy_losses, [p_loss], rtol=1e-5)
    np.testing.assert_allclose(h.value_losses, [v_loss], rtol=1e-5)
    assert h.algorithm == "reinforce_with_baseline"
    assert h.episode_truncated == [case == "fixed"]


def _adjacent_envs(k=3):
    return SyncVectorEnv([lambda: TreasureHuntEnv(actions="adjacent")] * k)


@pytest.mark.parametrize("update", ["per_step", "episode"])
@pytest.mark.parametrize("discount_weight", [False, True])
def test_reinforce_batched_matches_the_slow_loop(update, discount_weight):
    policy, V = SoftmaxPolicy.tabular(4, 4, THETA0), ValueFunction.tabular(4, W0)
    b = collect_synchronous(
        _adjacent_envs(), copy.deepcopy(policy), torch.Generator().manual_seed(2), 2, 3
    )
    assert b.lengths.tolist() == [2, 3, 3] and b.truncated.tolist() == [False, True, True]
    h = reinforce_batched(
        _adjacent_envs(),
        policy,
        V,
        n_iterations=1,
        lr_policy=0.1,
        lr_value=0.2,
        gamma=0.9,
        seed=2,
        update=update,
        discount_weight=discount_weight,
        max_episode_steps=3,
    )
    theta, w, p_loss, v_loss = oracle(
        batch_data(b),
        THETA0,
        W0,
        gamma=0.9,
        lr_p=0.1,
        lr_v=0.2,
        update=update,
        discount_weight=discount_weight,
        bootstrap=True,
    )
    np.testing.assert_allclose(policy.table(), theta, atol=2e-6)
    np.testing.assert_allclose(value_table(V), w, atol=2e-6)
    np.testing.assert_allclose(h.policy_losses, [p_loss], rtol=1e-5)
    np.testing.assert_allclose(h.value_losses, [v_loss], rtol=1e-5)
    assert h.algorithm == "reinforce_batched"
    assert h.episode_lengths == [2, 3, 3] and h.episode_truncated == [False, True, True]
    assert h.env_steps == b.env_steps == 9
    assert h.episode_returns == b.rewards.sum(0).tolist() and h.episode_steps == [9, 9, 9]


def test_defaults_of_the_three_algorithms():
    """lr 0.01, gamma 0.99, per-step updates without the gamma^t weight, seed 0, bootstrapping
    (Algorithms 2-3), no progress lines."""
    kw = {"actions": "adjacent"}

    def replay():
        return collect_episode(
            TreasureHuntEnv(**kw),
            SoftmaxPolicy.tabular(4, 4, THETA0),
            torch.Generator().manual_seed(0),
            0,
        )

    ep = replay()
    assert np.abs(ep.rewards).sum() > 0 and len(ep) > 1
    common = {"gamma": 0.99, "update": "per_step", "discount_weight": False}
    policy = SoftmaxPolicy.tabular(4, 4, THETA0)
    reinforce(TreasureHuntEnv(**kw), policy, n_episodes=1)
    theta, *_ = oracle(
        episode_data(ep), THETA0, None, lr_p=0.01, lr_v=None, bootstrap=False, **common
    )
    np.testing.assert_allclose(policy.table(), theta, atol=2e-7)

    # a truncated episode (at most 1 step) shows the bootstrap
    ep = collect_episode(
        TreasureHuntEnv(**kw),
        SoftmaxPolicy.tabular(4, 4, THETA0),
        torch.Generator().manual_seed(0),
        0,
        max_steps=1,
    )
    assert ep.truncated
    policy, V = SoftmaxPolicy.tabular(4, 4, THETA0), ValueFunction.tabular(4, W0)
    reinforce_with_baseline(TreasureHuntEnv(**kw), policy, V, n_episodes=1, max_episode_steps=1)
    theta, w, *_ = oracle(
        episode_data(ep), THETA0, W0, lr_p=0.01, lr_v=0.01, bootstrap=True, **common
    )
    np.testing.assert_allclose(policy.table(), theta, atol=2e-7)
    np.testing.assert_allclose(value_table(V), w, atol=2e-7)

    b = collect_synchronous(
        _adjacent_envs(),
        SoftmaxPolicy.tabular(4, 4, THETA0),
        torch.Generator().manual_seed(0),
        0,
        3,
    )
    assert b.truncated.any()
    policy, V = SoftmaxPolicy.tabular(4, 4, THETA0), ValueFunction.tabular(4, W0)
    reinforce_batched(_adjacent_envs(), policy, V, n_iterations=1, max_episode_steps=3)
    theta, w, *_ = oracle(batch_data(b), THETA0, W0, lr_p=0.01, lr_v=0.01, bootstrap=True, **common)
    np.testing.assert_allclose(policy.table(), theta, atol=2e-7)
    np.testing.assert_allclose(value_table(V), w, atol=2e-7)


# ---------------------------------------------------------------------------------------------
# Iteration counts by default, and max_episode_steps reaching the collectors
# ---------------------------------------------------------------------------------------------


class Countdown(gym.Env):
    """Terminates after ``length`` steps; obs = [steps taken]; reward = step number (1, 2, ...);
    no action mask."""

    def __init__(self, length: int):
        self.length = length
        self.observation_space = spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        return np.array([self.t], np.float32), float(self.t), self.t >= self.length, False, {}


def test_default_numbers_of_iterations():
    # one-step episodes keep 1000 of them cheap
    h = reinforce(Countdown(1), SoftmaxPolicy(1, 2, hidden=()))
    assert len(h.episode_returns) == len(h.policy_losses) == 1000
    h = reinforce_with_baseline(Countdown(1), SoftmaxPolicy(1, 2, hidden=()), ValueFunction(1, ()))
    assert len(h.episode_returns) == len(h.value_losses) == 1000
    envs = SyncVectorEnv([lambda: Countdown(1)] * 2)
    h = reinforce_batched(envs, SoftmaxPolicy(1, 2, hidden=()), ValueFunction(1, ()))
    assert len(h.policy_losses) == 100 and len(h.episode_returns) == 200


def test_max_episode_steps_truncates_every_algorithm():
    pi = SoftmaxPolicy.tabular(4, 4)
    h = reinforce(TreasureHuntEnv(), pi, n_episodes=3, gamma=1.0, max_episode_steps=1)
    assert h.episode_lengths == [1, 1, 1] and h.episode_truncated == [True] * 3
    V = ValueFunction.tabular(4)
    h = reinforce_with_baseline(TreasureHuntEnv(), pi, V, n_episodes=2, max_episode_steps=1)
    assert h.episode_lengths == [1, 1] and h.episode_truncated == [True, True]
    envs = SyncVectorEnv([TreasureHuntEnv] * 2)
    h = reinforce_batched(envs, pi, V, n_iterations=1, max_episode_steps=1)
    assert h.episode_lengths == [1, 1] and h.episode_truncated == [True, True]


def test_error_messages_of_the_algorithms():
    env, pi = TreasureHuntEnv(), SoftmaxPolicy.tabular(4, 4)
    message = "value_fn must be a torch.nn.Module such as rl.policies.ValueFunction"
    with pytest.raises(ValueError, match=exactly(message)):
        reinforce_with_baseline(env, pi, None)
    with pytest.raises(ValueError, match=exactly(message)):
        reinforce_batched(SyncVectorEnv([TreasureHuntEnv]), pi, "V")
    message = "envs must be a gymnasium.vector.VectorEnv (e.g. SyncVectorEnv)"
    with pytest.raises(ValueError, match=exactly(message)):
        reinforce_batched(env, pi, ValueFunction.tabular(4))


# ---------------------------------------------------------------------------------------------
# Collection: masks, max_steps, termination and truncation at once
# ---------------------------------------------------------------------------------------------


def test_collect_episode_records_masks_and_the_step_limit():
    env = TreasureHuntEnv(actions="adjacent")
    pi = SoftmaxPolicy.tabular(4, 4, THETA0)
    ep = collect_episode(env, pi, torch.Generator().manual_seed(6), seed=6)
    want = np.stack([env.unwrapped.mdp.available[s] for s in ep.obs.argmax(1).tolist()])
    assert ep.masks is not None and ep.masks.dtype == bool
    np.testing.assert_array_equal(ep.masks, want)
    assert ep.terminated is True and ep.truncated is False
    # actions are drawn inside the mask (THETA0 favours some masked ones)
    for seed in range(10):
        ep = collect_episode(env, pi, torch.Generator().manual_seed(seed), seed=seed)
        assert ep.masks[np.arange(len(ep)), ep.actions.numpy()].all()
    # a limit of one step: one masked step, counted as truncated
    ep = collect_episode(env, pi, torch.Generator().manual_seed(6), seed=6, max_steps=1)
    assert len(ep) == 1 and ep.masks.shape == (1, 4)
    assert ep.truncated is True and ep.terminated is False
    ep = collect_episode(env, pi, torch.Generator().manual_seed(6), seed=6, max_steps=3)
    assert len(ep) == 3 and ep.truncated is True
    # no masks, a one-step episode
    ep = collect_episode(Countdown(1), SoftmaxPolicy(1, 2), torch.Generator().manual_seed(0))
    assert len(ep) == 1 and ep.masks is None and ep.terminated is True
    # ending at the limit by termination is not a truncation
    ep = collect_episode(
        Countdown(3), SoftmaxPolicy(1, 2), torch.Generator().manual_seed(0), max_steps=3
    )
    assert len(ep) == 3 and ep.terminated is True and ep.truncated is False
    # terminated and truncated at the same step (a time limit on the last step): terminated
    env = gym.wrappers.TimeLimit(Countdown(3), max_episode_steps=3)
    ep = collect_episode(env, SoftmaxPolicy(1, 2), torch.Generator().manual_seed(0))
    assert len(ep) == 3 and ep.terminated is True and ep.truncated is False


class IntFlags(gym.vector.VectorWrapper):
    """terminated / truncated as 0/1 integers rather than bools."""

    def step(self, actions):
        o, r, te, tr, info = self.env.step(actions)
        return o, r, te.astype(np.int64), tr.astype(np.int64), info


def _countdowns(mode=AutoresetMode.NEXT_STEP):
    fns = [
        lambda: Countdown(3),
        lambda: gym.wrappers.TimeLimit(Countdown(3), max_episode_steps=3),
        lambda: Countdown(5),
        lambda: gym.wrappers.TimeLimit(Countdown(100), max_episode_steps=4),
    ]
    return SyncVectorEnv(fns, autoreset_mode=mode)


def _check_countdowns(b, max_steps=None):
    if max_steps is None:
        assert b.lengths.tolist() == [3, 3, 5, 4]
        assert b.terminated.tolist() == [True, True, True, False]
        assert b.truncated.tolist() == [False, False, False, True]
        assert b.final_obs[:, 0].tolist() == [3.0, 3.0, 5.0, 4.0]
    else:  # max_steps = 4: the third one is cut at 4
        assert b.lengths.tolist() == [3, 3, 4, 4]
        assert b.terminated.tolist() == [True, True, False, False]
        assert b.truncated.tolist() == [False, False, True, True]
        assert b.final_obs[:, 0].tolist() == [3.0, 3.0, 4.0, 4.0]
    assert b.terminated.dtype == bool and b.truncated.dtype == bool
    assert b.masks is None


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_collect_synchronous_modes_flags_and_limits(mode):
    pi, gen = SoftmaxPolicy(1, 2), torch.Generator().manual_seed(0)
    _check_countdowns(collect_synchronous(_countdowns(mode), pi, gen))
    _check_countdowns(collect_synchronous(_countdowns(mode), pi, gen, max_steps=4), 4)
    _check_countdowns(collect_synchronous(IntFlags(_countdowns(mode)), pi, gen))
    # the mode read from metadata as a string, or NEXT_STEP where the metadata has none
    envs = _countdowns(mode)
    envs.metadata = {**envs.metadata, "autoreset_mode": mode.value}
    _check_countdowns(collect_synchronous(envs, pi, gen))
    if mode == AutoresetMode.NEXT_STEP:
        envs = _countdowns(mode)
        envs.metadata = {k: v for k, v in envs.metadata.items() if k != "autoreset_mode"}
        _check_countdowns(collect_synchronous(envs, pi, gen))
    # cut by max_steps alone: s_T is the step's observation (in SAME_STEP mode there is no
    # final_obs for an environment that did not end itself)
    envs = SyncVectorEnv([lambda: Countdown(5)] * 2, autoreset_mode=mode)
    b = collect_synchronous(envs, pi, gen, max_steps=2)
    assert b.lengths.tolist() == [2, 2] and b.truncated.all() and not b.terminated.any()
    assert b.final_obs[:, 0].tolist() == [2.0, 2.0]
    # one-step episodes without masks
    b = collect_synchronous(SyncVectorEnv([lambda: Countdown(1)] * 2), pi, gen)
    assert b.lengths.tolist() == [1, 1] and b.masks is None


def test_collect_synchronous_records_masks():
    envs = _adjacent_envs()
    b = collect_synchronous(
        envs, SoftmaxPolicy.tabular(4, 4, THETA0), torch.Generator().manual_seed(2), 2
    )
    available = TreasureHuntEnv(actions="adjacent").mdp.available
    assert b.masks is not None and b.masks.dtype == bool and b.masks.shape == (len(b.rewards), 3, 4)
    for t in range(len(b.rewards)):
        for k in range(3):
            if b.valid[t, k]:
                np.testing.assert_array_equal(b.masks[t, k], available[int(b.obs[t, k].argmax())])


# ---------------------------------------------------------------------------------------------
# History and the stopping rules
# ---------------------------------------------------------------------------------------------


def test_history_running_and_best_means():
    h = History("x", episode_returns=[9.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    # running means of 3: 9, 4.5, 3, 0, 0, 1; the best over three full episodes is 3
    np.testing.assert_allclose(h.running_mean(3), [9.0, 4.5, 3.0, 0.0, 0.0, 1.0])
    assert h.best_mean(3) == 3.0
    assert h.best_mean(6) == 2.0  # exactly window episodes
    assert h.best_mean(7) == -math.inf  # fewer than window episodes
    # the default window is 20
    h = History("x", episode_returns=[float(i) for i in range(25)])
    np.testing.assert_allclose(h.running_mean(), h.running_mean(20))
    assert h.running_mean()[-1] == np.mean(np.arange(5, 25))
    h = History("x", episode_returns=[float(i) for i in range(20)])
    assert h.best_mean() == np.mean(np.arange(20))


class FakeRecording:
    def __init__(self):
        self.sent = []

    def send_columns(self, path, indexes, columns):
        times = {c.timeline_name(): c.times.to_pylist() for c in indexes}
        (values,) = [c.as_arrow_array().to_pylist() for c in columns]
        self.sent.append((path, times, [v[0] for v in values]))


def test_log_to_rerun_sends_both_curves_on_both_timelines():
    returns = [float(i) for i in range(22)]
    h = History("x", episode_returns=returns, episode_steps=[10 * i for i in range(1, 23)])
    rec = FakeRecording()
    h.log_to_rerun(rec, "p")  # window 20 by default
    times = {"episode": list(range(22)), "env_steps": h.episode_steps}
    assert rec.sent == [
        ("p/return", times, returns),
        ("p/mean_return", times, h.running_mean(20).tolist()),
    ]
    rec = FakeRecording()
    History("x", episode_returns=[2.0], episode_steps=[3]).log_to_rerun(rec, "q", window=5)
    assert [p for p, _, _ in rec.sent] == ["q/return", "q/mean_return"]
    rec = FakeRecording()
    History("x").log_to_rerun(rec, "q")
    assert rec.sent == []


class FlushCounter:
    def __init__(self):
        self.text, self.flushes = "", 0

    def write(self, s):
        self.text += s

    def flush(self):
        self.flushes += 1


def test_progress_lines_and_timing(monkeypatch):
    out = FlushCounter()
    monkeypatch.setattr(sys, "stdout", out)
    start = time.perf_counter()
    h = reinforce(
        TreasureHuntEnv(),
        SoftmaxPolicy.tabular(4, 4, THETA0),
        n_episodes=6,
        seed=2,
        window=3,
        progress_every=3,
    )
    elapsed = time.perf_counter() - start
    monkeypatch.undo()
    lines = out.text.splitlines()
    assert len(lines) == 2 and out.flushes >= 2  # each line flushed as it is printed
    r = h.episode_returns
    assert len(set(r)) > 2
    for line, n in zip(lines, (3, 6), strict=True):
        head = (
            f"[reinforce] episode {n:6d}  env steps {h.episode_steps[n - 1]:8d}  "
            f"mean return (last 3) {np.mean(r[n - 3 : n]):10.2f}  "
        )
        assert line.startswith(head) and re.fullmatch(r" *\d+\.\ds", line[len(head) :]), line
    assert 0.0 < h.wall_time <= elapsed
    # the default window of 20 in the line, of every algorithm
    for run in (
        lambda: reinforce(Countdown(1), SoftmaxPolicy(1, 2), n_episodes=1, progress_every=1),
        lambda: reinforce_with_baseline(
            Countdown(1), SoftmaxPolicy(1, 2), ValueFunction(1), n_episodes=1, progress_every=1
        ),
        lambda: reinforce_batched(
            SyncVectorEnv([lambda: Countdown(1)]),
            SoftmaxPolicy(1, 2),
            ValueFunction(1),
            n_iterations=1,
            progress_every=1,
        ),
    ):
        out = FlushCounter()
        monkeypatch.setattr(sys, "stdout", out)
        run()
        monkeypatch.undo()
        assert "mean return (last 20)" in out.text
    # no lines by default
    out = FlushCounter()
    monkeypatch.setattr(sys, "stdout", out)
    reinforce(Countdown(1), SoftmaxPolicy(1, 2), n_episodes=2)
    reinforce_with_baseline(Countdown(1), SoftmaxPolicy(1, 2), ValueFunction(1), n_episodes=2)
    reinforce_batched(
        SyncVectorEnv([lambda: Countdown(1)]), SoftmaxPolicy(1, 2), ValueFunction(1), n_iterations=2
    )
    monkeypatch.undo()
    assert out.text == ""


def test_stopping_at_the_target_and_at_the_step_budget():
    # Countdown(2): every episode returns 1 + 2 = 3 in 2 steps
    pi = SoftmaxPolicy(1, 2)
    h = reinforce(Countdown(2), pi, n_episodes=10, target_return=3.0, window=3)
    assert len(h.episode_returns) == 3  # the mean of exactly `window` episodes reaches it
    assert h.solved_at_step == 6 and h.solved_at_time == h.wall_time > 0
    h = reinforce(Countdown(2), pi, n_episodes=10, target_return=3.5, window=3)
    assert len(h.episode_returns) == 10 and h.solved_at_step is None and h.solved_at_time is None
    h = reinforce(Countdown(2), pi, n_episodes=10, max_env_steps=4)
    assert len(h.episode_returns) == 2 and h.env_steps == 4 and h.solved_at_step is None
    h = reinforce(Countdown(2), pi, n_episodes=10, max_env_steps=5)
    assert len(h.episode_returns) == 3 and h.env_steps == 6


# ---------------------------------------------------------------------------------------------
# Adam, seeds, recordings
# ---------------------------------------------------------------------------------------------


def test_adam_takes_its_first_step_of_lr_times_the_gradients_sign():
    """Adam's first step is lr * m / (sqrt(v) + eps) = lr * g / (|g| + eps): lr * sign(g)."""
    kw, seed = CASES["fixed"]
    policy, V = SoftmaxPolicy.tabular(4, 4, THETA0), ValueFunction.tabular(4, W0)
    ep = collect_episode(
        TreasureHuntEnv(**kw), copy.deepcopy(policy), torch.Generator().manual_seed(seed), seed
    )
    reinforce_with_baseline(
        TreasureHuntEnv(**kw),
        policy,
        V,
        n_episodes=1,
        lr_policy=0.1,
        lr_value=0.2,
        gamma=0.9,
        seed=seed,
        update="episode",
        optimizer="adam",
    )
    theta, w, *_ = oracle(
        episode_data(ep),
        THETA0,
        W0,
        gamma=0.9,
        lr_p=1.0,
        lr_v=1.0,
        update="episode",
        discount_weight=False,
        bootstrap=True,
    )
    d_theta, d_w = theta - THETA0, w - W0
    assert (np.abs(d_theta) > 1e-3).sum() >= 2 and (np.abs(d_w) > 1e-3).sum() >= 2
    np.testing.assert_allclose(policy.table(), THETA0 + 0.1 * np.sign(d_theta), atol=1e-5)
    np.testing.assert_allclose(value_table(V), W0 + 0.2 * np.sign(d_w), atol=1e-5)


class SeedLog(gym.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.seeds = []

    def reset(self, *, seed=None, options=None):
        self.seeds.append(seed)
        return self.env.reset(seed=seed, options=options)


def test_seed_seeds_the_first_reset_and_the_sampler():
    env = SeedLog(TreasureHuntEnv())
    h = reinforce(env, SoftmaxPolicy.tabular(4, 4), n_episodes=3, seed=4)
    assert env.seeds == [4, None, None]
    env = SeedLog(TreasureHuntEnv())
    reinforce(env, SoftmaxPolicy.tabular(4, 4), n_episodes=2)
    assert env.seeds == [0, None]  # seed 0 by default
    env = SeedLog(TreasureHuntEnv())
    reinforce_with_baseline(
        env, SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4), n_episodes=2
    )
    assert env.seeds == [0, None]
    envs = SyncVectorEnv([lambda: SeedLog(TreasureHuntEnv())] * 2)
    reinforce_batched(envs, SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4), n_iterations=2)
    # seed + k for env k at the first reset; autoresets and later rounds unseeded
    assert [sub.seeds[0] for sub in envs.envs] == [0, 1]
    assert all(seed is None for sub in envs.envs for seed in sub.seeds[1:])
    again = reinforce(TreasureHuntEnv(), SoftmaxPolicy.tabular(4, 4), n_episodes=3, seed=4)
    assert again.episode_returns == h.episode_returns
    assert again.policy_losses == h.policy_losses
    # the sampler: with the environment's own randomness fixed, another seed other actions
    pols = [SoftmaxPolicy.tabular(4, 4) for _ in range(3)]
    for pol, seed in zip(pols, (0, 0, 1), strict=True):
        env = TreasureHuntEnv(slip=0.0)
        reinforce(env, pol, n_episodes=5, seed=seed)
    np.testing.assert_array_equal(pols[0].table(), pols[1].table())
    assert not np.array_equal(pols[0].table(), pols[2].table())


def test_recordings_go_under_the_log_path_or_the_algorithms_name():
    runs = {
        "reinforce": lambda **kw: reinforce(Countdown(2), SoftmaxPolicy(1, 2), **kw),
        "reinforce_with_baseline": lambda **kw: reinforce_with_baseline(
            Countdown(2), SoftmaxPolicy(1, 2), ValueFunction(1), **kw
        ),
        "reinforce_batched": lambda **kw: reinforce_batched(
            SyncVectorEnv([lambda: Countdown(2)]), SoftmaxPolicy(1, 2), ValueFunction(1), **kw
        ),
    }
    for name, run in runs.items():
        rec = FakeRecording()
        h = (
            run(n_iterations=4, recording=rec)
            if name == "reinforce_batched"
            else run(n_episodes=4, recording=rec)
        )
        assert [p for p, _, _ in rec.sent] == [f"{name}/return", f"{name}/mean_return"]
        assert rec.sent[0][1]["env_steps"] == [2, 4, 6, 8] == h.episode_steps
    rec = FakeRecording()
    h = reinforce(
        TreasureHuntEnv(),
        SoftmaxPolicy.tabular(4, 4),
        n_episodes=5,
        seed=2,
        recording=rec,
        log_path="a/b",
        window=3,
    )
    assert [p for p, _, _ in rec.sent] == ["a/b/return", "a/b/mean_return"]
    assert rec.sent[1][2] == h.running_mean(3).tolist()


# ---------------------------------------------------------------------------------------------
# Returns-to-go of a batch, and their checks
# ---------------------------------------------------------------------------------------------


def test_batch_returns_zero_after_each_end_and_bootstrap_only_truncated_episodes():
    b = collect_synchronous(_countdowns(), SoftmaxPolicy(1, 2), torch.Generator().manual_seed(0))
    V = ValueFunction.tabular(1, [2.0])  # V(s) = 2 s: V(s_T) = 8 for the truncated one
    want = np.zeros((5, 4))
    want[:3, 0] = want[:3, 1] = slow_returns([1, 2, 3], 0.5)
    want[:5, 2] = slow_returns([1, 2, 3, 4, 5], 0.5)
    want[:4, 3] = slow_returns([1, 2, 3, 4], 0.5, 8.0)
    g = batch_returns(b, 0.5, V)
    assert g.dtype == np.float64
    np.testing.assert_allclose(g, want, rtol=1e-12)
    assert np.all(g[~b.valid] == 0.0)
    want[:4, 3] = slow_returns([1, 2, 3, 4], 0.5)
    np.testing.assert_allclose(batch_returns(b, 0.5, V, bootstrap_truncated=False), want)
    np.testing.assert_allclose(batch_returns(b, 0.5, None), want)
    # whatever a batch holds after an episode's end is ignored
    junk = dataclasses.replace(b, rewards=np.where(b.valid, b.rewards, 7.0))
    np.testing.assert_allclose(batch_returns(junk, 0.5, None), want)


def test_discounted_returns_checks_and_dtype():
    g = discounted_returns(np.array([1, 2, 3], np.int64), 1)
    assert g.dtype == np.float64 and g.tolist() == [6.0, 5.0, 3.0]
    assert discounted_returns(np.array([1.0, 2.0], np.float32), 0.5).dtype == np.float64
    assert discounted_returns([1.0, 2.0], 0.0).tolist() == [1.0, 2.0]
    assert discounted_returns([], 0.5).shape == (0,)
    np.testing.assert_allclose(discounted_returns([[1.0, 2.0]], 0.5, [4.0, -2.0]), [[3.0, 1.0]])
    for args, message in [
        (([1.0], 1.5), "gamma must lie in [0, 1], got 1.5"),
        (([1.0], -0.1), "gamma must lie in [0, 1], got -0.1"),
        (([1.0], True), "gamma must lie in [0, 1], got True"),
        (([1.0], "0.5"), "gamma must lie in [0, 1], got '0.5'"),
        ((np.zeros((2, 2, 2)), 0.5), "rewards must have shape [T] or [T, K], got (2, 2, 2)"),
        ((5.0, 0.5), "rewards must have shape [T] or [T, K], got ()"),
        (([1.0, np.inf], 0.5), "rewards contain NaN or infinite entries"),
        (([1.0], 0.5, np.nan), "last_value contains NaN or infinite entries"),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            discounted_returns(*args)


# ---------------------------------------------------------------------------------------------
# Settings: every argument checked, converted, and named as the caller spells it
# ---------------------------------------------------------------------------------------------


def test_settings_convert_numpy_scalars_and_keep_the_rest():
    s = Settings(
        n_iterations=np.int64(3),
        lr_policy=np.float32(0.5),
        gamma=1,
        lr_value=np.int64(2),
        seed=np.int64(4),
        max_env_steps=np.int64(7),
        max_episode_steps=np.int64(2),
        window=np.int64(5),
        progress_every=np.int64(0),
        target_return=np.int64(-3),
    )
    got = {f: getattr(s, f) for f in vars(s)}
    assert got == {
        "n_iterations": 3,
        "lr_policy": 0.5,
        "gamma": 1.0,
        "lr_value": 2.0,
        "update": "per_step",
        "discount_weight": False,
        "bootstrap_truncated": False,
        "optimizer": "sgd",
        "seed": 4,
        "max_env_steps": 7,
        "max_episode_steps": 2,
        "target_return": -3.0,
        "window": 5,
        "progress_every": 0,
        "recording": None,
        "log_path": None,
    }
    types = {"n_iterations": int, "lr_policy": float, "gamma": float, "lr_value": float}
    types |= {"seed": int, "max_env_steps": int, "max_episode_steps": int, "window": int}
    types |= {"progress_every": int, "target_return": float}
    assert {f: type(got[f]) for f in types} == types
    s = Settings(n_iterations=1, lr_policy=1.0, gamma=0.0, seed=0, target_return=None)
    assert (s.lr_value, s.max_env_steps, s.max_episode_steps, s.target_return) == (None,) * 4
    assert (s.seed, s.gamma, s.window, s.progress_every) == (0, 0.0, 20, 0)
    s = Settings.of(
        {
            "n_episodes": 2,
            "lr": 0.1,
            "gamma": 0.5,
            "update": "episode",
            "optimizer": "adam",
            "unrelated": 1,
            "discount_weight": True,
            "bootstrap_truncated": True,
            "log_path": "p",
        },
        iterations="n_episodes",
        lr_policy="lr",
    )
    assert (s.n_iterations, s.lr_policy, s.gamma, s.update, s.optimizer) == (
        2,
        0.1,
        0.5,
        "episode",
        "adam",
    )
    assert s.discount_weight and s.bootstrap_truncated and s.log_path == "p"
    s = Settings.of({"n_iterations": 2, "lr_policy": 0.3, "gamma": 0.5}, iterations="n_iterations")
    assert (s.n_iterations, s.lr_policy) == (2, 0.3)


def test_every_argument_error_names_the_argument():
    env, pi = TreasureHuntEnv(), SoftmaxPolicy.tabular(4, 4)
    V = ValueFunction.tabular(4)
    envs = SyncVectorEnv([TreasureHuntEnv])
    cases = [
        ({"n_episodes": 0}, "n_episodes must be a positive integer, got 0"),
        ({"lr": 0.0}, "lr must be a positive finite number, got 0.0"),
        ({"gamma": 1.5}, "gamma must lie in [0, 1], got 1.5"),
        ({"seed": -1}, "seed must be a non-negative integer, got -1"),
        ({"seed": 1.5}, "seed must be a non-negative integer, got 1.5"),
        ({"max_env_steps": 0}, "max_env_steps must be a positive integer or None, got 0"),
        ({"max_episode_steps": 0}, "max_episode_steps must be a positive integer or None, got 0"),
        ({"window": 0}, "window must be a positive integer, got 0"),
        ({"progress_every": -1}, "progress_every must be a non-negative integer, got -1"),
        ({"update": "x"}, "update must be 'per_step' or 'episode', got 'x'"),
        ({"optimizer": "rmsprop"}, "optimizer must be 'sgd' or 'adam', got 'rmsprop'"),
        ({"target_return": math.inf}, "target_return must be a finite number or None, got inf"),
        ({"target_return": "1"}, "target_return must be a finite number or None, got '1'"),
    ]
    for kw, message in cases:
        with pytest.raises(ValueError, match=exactly(message)):
            reinforce(env, pi, **kw)
    for kw, message in [
        ({"n_episodes": 1.5}, "n_episodes must be a positive integer, got 1.5"),
        ({"lr_policy": -1.0}, "lr_policy must be a positive finite number, got -1.0"),
        ({"lr_value": 0}, "lr_value must be a positive finite number, got 0"),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            reinforce_with_baseline(env, pi, V, **kw)
    for kw, message in [
        ({"n_iterations": 0}, "n_iterations must be a positive integer, got 0"),
        ({"lr_policy": math.nan}, "lr_policy must be a positive finite number, got nan"),
        ({"lr_value": -2.0}, "lr_value must be a positive finite number, got -2.0"),
        ({"gamma": -0.5}, "gamma must lie in [0, 1], got -0.5"),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            reinforce_batched(envs, pi, V, **kw)
    # Settings built directly names its own fields
    for kw, message in [
        ({"n_iterations": 0}, "n_iterations must be a positive integer, got 0"),
        ({"lr_policy": 0}, "lr_policy must be a positive finite number, got 0"),
        ({"lr_value": 0}, "lr_value must be a positive finite number, got 0"),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            Settings(**({"n_iterations": 1, "lr_policy": 0.1, "gamma": 0.5} | kw))
    # the value function must see the policy's observations
    message = "value_fn.obs_dim = 5, observations have 4"
    with pytest.raises(ValueError, match=exactly(message)):
        reinforce_with_baseline(env, pi, ValueFunction(5))
    with pytest.raises(ValueError, match=exactly(message)):
        reinforce_batched(envs, pi, ValueFunction(5))


# ---------------------------------------------------------------------------------------------
# Encoding observations and actions
# ---------------------------------------------------------------------------------------------


class Spaces(gym.Env):
    """Returns ``obs`` for every observation and records the actions it was given; ends after
    ``length`` steps."""

    def __init__(self, observation_space, action_space, obs, length=2, info=None):
        self.observation_space, self.action_space = observation_space, action_space
        self.obs, self.length, self.info, self.actions = obs, length, info, []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.obs, ({} if self.info is None else self.info)

    def step(self, action):
        self.actions.append(action)
        self.t += 1
        info = {} if self.info is None else self.info
        return self.obs, 1.0, self.t >= self.length, False, info


def test_discrete_spaces_with_a_start_are_shifted():
    env = Spaces(spaces.Discrete(3, start=5), spaces.Discrete(2, start=-1), 6, length=4)
    ep = collect_episode(env, SoftmaxPolicy(3, 2), torch.Generator().manual_seed(0))
    assert ep.obs.dtype == torch.float32
    np.testing.assert_array_equal(ep.obs, np.tile([0.0, 1.0, 0.0], (4, 1)))
    assert [type(a) for a in env.actions] == [int] * 4
    assert env.actions == (ep.actions - 1).tolist()
    # an int32 observation, and an info that is not a dict (no masks)
    env = Spaces(spaces.Discrete(3, start=5), spaces.Discrete(2), np.int32(7), length=2, info=[])
    ep = collect_episode(env, SoftmaxPolicy(3, 2), torch.Generator().manual_seed(0))
    np.testing.assert_array_equal(ep.obs, [[0.0, 0.0, 1.0]] * 2)
    assert ep.masks is None
    # vector envs: int64 action arrays
    envs = SyncVectorEnv(
        [lambda: Spaces(spaces.Discrete(3, start=5), spaces.Discrete(2, start=-1), 7)] * 2
    )
    b = collect_synchronous(envs, SoftmaxPolicy(3, 2), torch.Generator().manual_seed(0))
    np.testing.assert_array_equal(b.obs[0], [[0.0, 0.0, 1.0]] * 2)
    for k, sub in enumerate(envs.envs):
        assert all(isinstance(a, np.integer) for a in sub.actions)
        assert sub.actions == (b.actions[:, k] - 1).tolist()


def test_box_spaces_are_flattened_and_actions_clipped():
    obs = np.arange(6, dtype=np.float64).reshape(2, 3)
    box = spaces.Box(-1.0, 1.0, (2,), np.float32)
    env = Spaces(spaces.Box(-10, 10, (2, 3)), box, obs, length=20)
    pi = GaussianPolicy(6, 2, hidden=(), init_std=3.0)
    ep = collect_episode(env, pi, torch.Generator().manual_seed(0))
    assert ep.obs.dtype == torch.float32 and ep.obs.shape == (20, 6)
    np.testing.assert_array_equal(ep.obs[0], np.arange(6))
    sent = np.array(env.actions)
    assert sent.dtype == np.float32 and sent.shape == (20, 2)
    np.testing.assert_array_equal(sent, np.clip(ep.actions.numpy(), -1, 1))
    assert np.abs(ep.actions.numpy()).max() > 1  # some were clipped, log pi used the samples
    # batched: [K, 2]
    envs = SyncVectorEnv([lambda: Spaces(spaces.Box(-10, 10, (2, 3)), box, obs, length=3)] * 2)
    b = collect_synchronous(envs, pi, torch.Generator().manual_seed(0))
    assert b.obs.shape == (3, 2, 6) and b.actions.shape == (3, 2, 2)
    for k, sub in enumerate(envs.envs):
        sent = np.array(sub.actions)
        assert sent.dtype == np.float32 and sent.shape == (3, 2)
        np.testing.assert_array_equal(sent, np.clip(b.actions[:, k].numpy(), -1, 1))
    # a Box action space of shape (1, 2): the policy's flat actions reshaped, one env or K = 3
    box12 = spaces.Box(-1.0, 1.0, (1, 2), np.float32)
    env12 = Spaces(spaces.Box(-10, 10, (2, 3)), box12, obs, length=2)
    ep12 = collect_episode(env12, pi, torch.Generator().manual_seed(0))
    assert [np.shape(a) for a in env12.actions] == [(1, 2)] * 2
    np.testing.assert_array_equal(env12.actions[0], np.clip(ep12.actions[0].numpy()[None], -1, 1))
    envs = SyncVectorEnv([lambda: Spaces(spaces.Box(-10, 10, (2, 3)), box12, obs, length=2)] * 3)
    b = collect_synchronous(envs, pi, torch.Generator().manual_seed(0))
    for k, sub in enumerate(envs.envs):
        assert [np.shape(a) for a in sub.actions] == [(1, 2)] * 2
        np.testing.assert_array_equal(sub.actions[1], np.clip(b.actions[1, k].numpy()[None], -1, 1))
    # the same seed, the same episode
    again = collect_episode(env, pi, torch.Generator().manual_seed(0))
    torch.testing.assert_close(again.actions, ep.actions)


def test_space_and_policy_mismatches_are_refused():
    disc, box = spaces.Discrete(4), spaces.Box(-1.0, 1.0, (1,))
    gen = torch.Generator()
    for env, policy, message in [
        (
            Spaces(spaces.MultiBinary(2), disc, 0),
            SoftmaxPolicy(2, 4),
            "observation space must be Discrete or Box, got MultiBinary(2)",
        ),
        (
            Spaces(disc, disc, 0),
            SoftmaxPolicy(3, 4),
            "policy.obs_dim = 3 but observations have 4 components",
        ),
        (
            Spaces(disc, disc, 0),
            torch.nn.Linear(4, 4),  # no obs_dim
            "policy.obs_dim = None but observations have 4 components",
        ),
        (
            Spaces(disc, disc, 0),
            SoftmaxPolicy(4, 3),
            "a Discrete(4) action space needs a SoftmaxPolicy with n_actions = 4",
        ),
        (
            Spaces(disc, disc, 0),
            GaussianPolicy(4, 4),
            "a Discrete(4) action space needs a SoftmaxPolicy with n_actions = 4",
        ),
        (
            Spaces(disc, spaces.Box(-1.0, 1.0, (2, 2)), 0),
            GaussianPolicy(4, 2),
            "a Box action space of size 4 needs a GaussianPolicy with action_dim = 4",
        ),
        (
            Spaces(disc, box, 0),
            SoftmaxPolicy(4, 1),
            "a Box action space of size 1 needs a GaussianPolicy with action_dim = 1",
        ),
        (
            Spaces(disc, spaces.MultiDiscrete([2, 2]), 0),
            SoftmaxPolicy(4, 2),
            "action space must be Discrete or Box, got MultiDiscrete([2 2])",
        ),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            collect_episode(env, policy, gen)
