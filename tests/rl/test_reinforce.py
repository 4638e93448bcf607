"""REINFORCE (Algorithm 1), with baseline (Algorithm 2), synchronous (Algorithm 3).

The exact gradient of Theorem 3.1 (rl.exact_policy_gradient) and policy iteration are the oracles.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import rl
from rl.envs import TreasureHuntEnv
from rl.policies import GaussianPolicy, SoftmaxPolicy, ValueFunction, one_hot
from rl.reinforce_algorithms import (
    batch_returns,
    collect_episode,
    collect_synchronous,
    discounted_returns,
    reinforce,
    reinforce_batched,
    reinforce_with_baseline,
)

torch.set_num_threads(1)


# ---------------------------------------------------------------------------------------------
# Returns-to-go
# ---------------------------------------------------------------------------------------------


def slow_returns(rewards, gamma, last_value=0.0):
    """g_t = sum_{k=t+1}^{T} gamma^{k-t-1} r_k + gamma^{T-t} V(s_T), rewards[k-1] = r_k."""
    T = len(rewards)
    out = []
    for t in range(T):
        g = sum(gamma ** (k - t - 1) * rewards[k - 1] for k in range(t + 1, T + 1))
        out.append(g + gamma ** (T - t) * last_value)
    return np.array(out)


@pytest.mark.parametrize("gamma", [1.0, 0.9, 0.5, 0.0])
def test_discounted_returns_match_slow_loop(gamma):
    rng = np.random.default_rng(0)
    for T in (1, 2, 7, 30):
        r = rng.normal(size=T)
        assert np.allclose(discounted_returns(r, gamma), slow_returns(r, gamma))
        assert np.allclose(discounted_returns(r, gamma, 2.5), slow_returns(r, gamma, 2.5))
    R = rng.normal(size=(12, 5))
    last = rng.normal(size=5)
    want = np.stack([slow_returns(R[:, k], gamma, last[k]) for k in range(5)], axis=1)
    assert np.allclose(discounted_returns(R, gamma, last), want)


def test_discounting_with_gamma_below_one():
    # g_0 = 1 + 0.9 * 2 + 0.81 * 3, not the undiscounted 6
    assert np.allclose(discounted_returns([1.0, 2.0, 3.0], 0.9), [5.23, 4.7, 3.0])
    with pytest.raises(ValueError, match="gamma"):
        discounted_returns([1.0], 1.5)
    with pytest.raises(ValueError, match="NaN"):
        discounted_returns([np.nan], 0.9)


# ---------------------------------------------------------------------------------------------
# Unbiasedness and variance at a fixed theta (Theorem 3.1)
# ---------------------------------------------------------------------------------------------


def simulate(mdp: rl.TabularMDP, pi: np.ndarray, n: int, seed: int, t_max: int = 300):
    """n episodes of the tabular MDP, vectorised over episodes: (states, actions, rewards) [T, n]
    padded with -1 / 0 after each episode's end."""
    rng = np.random.default_rng(seed)
    s = rng.choice(mdp.n_states, size=n, p=mdp.initial)
    alive = ~mdp.terminal[s]
    S, A, R = [], [], []
    cp = np.cumsum(pi, axis=1)
    cT = np.cumsum(mdp.transitions, axis=2)
    for _ in range(t_max):
        if not alive.any():
            break
        a = np.minimum((rng.random(n)[:, None] > cp[s]).sum(1), mdp.n_actions - 1)
        s2 = np.minimum((rng.random(n)[:, None] > cT[s, a]).sum(1), mdp.n_states - 1)
        S.append(np.where(alive, s, -1))
        A.append(np.where(alive, a, -1))
        R.append(np.where(alive, mdp.rewards[s, a, s2], 0.0))
        alive = alive & ~mdp.terminal[s2]
        s = s2
    assert not alive.any(), "an episode did not end"
    return np.array(S), np.array(A), np.array(R)


def score_table(policy: SoftmaxPolicy, S: int, A: int) -> np.ndarray:
    """grad_theta log pi(a|s) for every (s, a) by autograd through the library's policy: [S, A, S*A]."""
    J = np.zeros((S, A, S * A))
    for s in range(S):
        for a in range(A):
            policy.zero_grad()
            policy.log_prob(one_hot(s, S), a).backward()
            J[s, a] = policy.h[0].weight.grad.T.double().numpy().ravel()
    return J


def per_episode_estimates(policy, states, actions, rewards, gamma, baseline=None, weight=False):
    """X[n] = sum_t w_t (g_t - b(s_t)) grad log pi(a_t|s_t), [n, S*A] (returns by the library)."""
    S, A = policy.obs_dim, policy.n_actions
    J = score_table(policy, S, A)
    g = discounted_returns(rewards, gamma)  # [T, n]; zero rewards after the end
    valid = states >= 0
    if baseline is not None:
        g = g - np.where(valid, baseline[np.maximum(states, 0)], 0.0)
    if weight:
        g = g * gamma ** np.arange(len(g))[:, None]
    coef = np.where(valid, g, 0.0)  # [T, n]
    T, n = states.shape
    idx = np.maximum(states, 0) * A + np.maximum(actions, 0)
    C = np.zeros((n, S * A))
    np.add.at(C, (np.broadcast_to(np.arange(n), (T, n)), idx), coef)
    return C @ J.reshape(S * A, S * A)


def _fixed_theta():
    return np.random.default_rng(3).normal(size=(4, 4)) * 0.7


def _within(mean, se, exact, z=5.0):
    return np.all(np.abs(mean - exact) <= z * se + 1e-9)


@pytest.fixture(scope="module")
def undiscounted_estimates():
    mdp = rl.treasure_hunt(horizon=None)
    theta = _fixed_theta()
    pi_np = rl.softmax_policy(mdp, theta)
    policy = SoftmaxPolicy.tabular(4, 4, theta)
    S, A, R = simulate(mdp, pi_np, 20_000, seed=0)
    v = rl.policy_evaluation(mdp, pi_np)
    X0 = per_episode_estimates(policy, S, A, R, 1.0)
    X1 = per_episode_estimates(policy, S, A, R, 1.0, baseline=v)
    exact = rl.exact_policy_gradient(mdp, policy.table()).ravel()
    return X0, X1, exact


def test_reinforce_gradient_is_unbiased(undiscounted_estimates):
    X0, _, exact = undiscounted_estimates
    n = len(X0)
    mean, se = X0.mean(0), X0.std(0, ddof=1) / np.sqrt(n)
    assert np.abs(exact).max() > 0.5  # a non-trivial gradient
    assert _within(mean, se, exact)


def test_baseline_gradient_is_unbiased_and_has_lower_variance(undiscounted_estimates):
    X0, X1, exact = undiscounted_estimates
    n = len(X1)
    mean, se = X1.mean(0), X1.std(0, ddof=1) / np.sqrt(n)
    assert _within(mean, se, exact)
    var0, var1 = X0.var(0, ddof=1).sum(), X1.var(0, ddof=1).sum()  # trace of the covariance
    # Measured with these seeds: var1 ~ 0.6 var0 (3711 vs 2220); a clear reduction is asked for.
    assert var1 < 0.8 * var0, (var0, var1)


def test_discounted_gradient_needs_the_gamma_t_weight():
    """With gamma < 1, E[sum_t gamma^t g_t grad log pi] = grad J; the report's unweighted sum
    estimates something else, and the test tells them apart."""
    mdp = rl.treasure_hunt(horizon=None, gamma=0.8)
    theta = _fixed_theta()
    policy = SoftmaxPolicy.tabular(4, 4, theta)
    S, A, R = simulate(mdp, rl.softmax_policy(mdp, theta), 20_000, seed=1)
    exact = rl.exact_policy_gradient(mdp, policy.table()).ravel()
    n = S.shape[1]
    Xw = per_episode_estimates(policy, S, A, R, 0.8, weight=True)
    assert _within(Xw.mean(0), Xw.std(0, ddof=1) / np.sqrt(n), exact)
    Xu = per_episode_estimates(policy, S, A, R, 0.8, weight=False)
    assert not _within(Xu.mean(0), Xu.std(0, ddof=1) / np.sqrt(n), exact)


# ---------------------------------------------------------------------------------------------
# The updates against slow loops
# ---------------------------------------------------------------------------------------------


def _softmax(x):
    e = np.exp(x - x.max())
    return e / e.sum()


def _replay(env_kwargs, policy, seed):
    env = TreasureHuntEnv(**env_kwargs)
    return collect_episode(env, copy.deepcopy(policy), torch.Generator().manual_seed(seed), seed)


@pytest.mark.parametrize("update", ["per_step", "episode"])
@pytest.mark.parametrize("discount_weight", [False, True])
def test_reinforce_update_matches_slow_loop(update, discount_weight):
    kw = {"slip": 0.2}
    theta0 = _fixed_theta()
    policy = SoftmaxPolicy.tabular(4, 4, theta0)
    ep = _replay(kw, policy, seed=5)
    alpha, gamma = 0.05, 0.9
    reinforce(
        TreasureHuntEnv(**kw),
        policy,
        n_episodes=1,
        lr=alpha,
        gamma=gamma,
        seed=5,
        update=update,
        discount_weight=discount_weight,
    )
    s = ep.obs.argmax(1).numpy()
    a = ep.actions.numpy()
    g = slow_returns(ep.rewards, gamma)
    theta = theta0.copy()
    step = np.zeros_like(theta)
    for t in range(len(ep)):
        w = gamma**t if discount_weight else 1.0
        at = theta if update == "per_step" else theta0
        grad = np.eye(4)[a[t]] - _softmax(at[s[t]])
        if update == "per_step":
            theta[s[t]] += alpha * w * g[t] * grad
        else:
            step[s[t]] += alpha * w * g[t] * grad
    theta = theta + step
    assert np.allclose(policy.table(), theta, atol=1e-5)


def test_reinforce_with_baseline_update_matches_slow_loop():
    kw = {"slip": 0.2}
    theta0, w0 = _fixed_theta(), np.array([1.0, -2.0, 0.5, 0.0])
    policy, V = SoftmaxPolicy.tabular(4, 4, theta0), ValueFunction.tabular(4, w0)
    ep = _replay(kw, policy, seed=7)
    a_th, a_w, gamma = 0.05, 0.2, 1.0
    reinforce_with_baseline(
        TreasureHuntEnv(**kw),
        policy,
        V,
        n_episodes=1,
        lr_policy=a_th,
        lr_value=a_w,
        gamma=gamma,
        seed=7,
    )
    s, a = ep.obs.argmax(1).numpy(), ep.actions.numpy()
    g = slow_returns(ep.rewards, gamma)
    if ep.truncated:
        g = slow_returns(ep.rewards, gamma, w0[int(ep.final_obs.argmax())])
    theta, w = theta0.copy(), w0.copy()
    for t in range(len(ep)):
        A = g[t] - w[s[t]]
        theta[s[t]] += a_th * A * (np.eye(4)[a[t]] - _softmax(theta[s[t]]))
        w[s[t]] += a_w * A  # grad_w V(s_t, w) = e_{s_t}
    assert np.allclose(policy.table(), theta, atol=1e-5)
    assert np.allclose(V.v[0].weight.detach().numpy().ravel(), w, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# Truncation by the 10-step limit, and autoreset in vector envs
# ---------------------------------------------------------------------------------------------


def _stay_put_policy():
    """Always "up": from (1,1) a move off the grid, so the hunter never reaches the diamond."""
    logits = np.full((4, 4), -30.0)
    logits[:, 0] = 30.0
    return SoftmaxPolicy.tabular(4, 4, logits)


def test_episode_truncated_by_ten_step_limit():
    env = TreasureHuntEnv()
    ep = collect_episode(env, _stay_put_policy(), torch.Generator().manual_seed(0), seed=0)
    assert len(ep) == 10 and ep.truncated and not ep.terminated
    assert int(ep.final_obs.argmax()) == 0
    # Algorithm 1: no value function, the return stops at T = 10
    h = reinforce(TreasureHuntEnv(), _stay_put_policy(), n_episodes=2, gamma=0.9, seed=0)
    assert h.episode_lengths == [10, 10] and h.episode_truncated == [True, True]
    # Algorithm 3: the truncated return is bootstrapped, g_t = gamma^{10-t} V(s_10)
    envs = SyncVectorEnv([TreasureHuntEnv] * 2)
    b = collect_synchronous(envs, _stay_put_policy(), torch.Generator().manual_seed(0), seed=0)
    assert b.lengths.tolist() == [10, 10] and b.truncated.all() and not b.terminated.any()
    V = ValueFunction.tabular(4, [3.0, 0.0, 0.0, 0.0])
    g = batch_returns(b, 0.9, V)
    assert np.allclose(g[:, 0], 3.0 * 0.9 ** (10 - np.arange(10)))
    assert np.allclose(batch_returns(b, 0.9, V, bootstrap_truncated=False), 0.0)


class Countdown(gym.Env):
    """Terminates after ``length`` steps; obs = [steps taken]; reward = step number (1, 2, ...)."""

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


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_synchronous_collection_handles_autoreset(mode):
    fns = [
        lambda: Countdown(3),
        lambda: Countdown(5),
        lambda: gym.wrappers.TimeLimit(Countdown(100), max_episode_steps=4),
    ]
    envs = SyncVectorEnv(fns, autoreset_mode=mode)
    policy = SoftmaxPolicy(1, 2, hidden=())
    gen = torch.Generator().manual_seed(0)
    for _ in range(2):  # the second round starts after autoresets
        b = collect_synchronous(envs, policy, gen)
        assert b.lengths.tolist() == [3, 5, 4]
        assert b.terminated.tolist() == [True, True, False]
        assert b.truncated.tolist() == [False, False, True]
        assert b.final_obs[:, 0].tolist() == [3.0, 5.0, 4.0]
        assert b.rewards.sum(0).tolist() == [6.0, 15.0, 10.0]
        assert b.valid.sum(0).tolist() == [3, 5, 4] and b.env_steps == 15
        V = ValueFunction.tabular(1, [2.0])  # V(s) = 2 s
        g = batch_returns(b, 0.5, V)
        assert np.allclose(g[:3, 0], slow_returns([1, 2, 3], 0.5))
        assert np.allclose(g[:, 1], slow_returns([1, 2, 3, 4, 5], 0.5))
        assert np.allclose(g[:4, 2], slow_returns([1, 2, 3, 4], 0.5, last_value=8.0))
        assert np.all(g[3:, 0] == 0) and np.all(g[4:, 2] == 0)


# ---------------------------------------------------------------------------------------------
# Learning the treasure hunt's optimal policy from a uniform start
# ---------------------------------------------------------------------------------------------
# With actions="adjacent" (A(s) = the on-grid moves). With all four actions ("fixed") a move off
# the grid keeps the hunter in place for reward 0, and a policy that stays at (1,1) until the
# 10-step limit is a local optimum that REINFORCE falls into on some seeds.


def _learned(policy):
    mdp = rl.treasure_hunt(actions="adjacent")
    _, best = rl.policy_iteration(mdp)
    pi = rl.softmax_policy(mdp, policy.table())
    live = ~mdp.terminal
    return pi[live].argmax(1), best[live].argmax(1), pi[live].max(1)


@pytest.mark.parametrize("update", ["per_step", "episode"])
def test_reinforce_learns_optimal_policy(update):
    env = TreasureHuntEnv(actions="adjacent")
    policy = SoftmaxPolicy.tabular(4, 4)
    h = reinforce(env, policy, n_episodes=300, lr=0.05, gamma=1.0, seed=1, update=update)
    got, want, p = _learned(policy)
    assert got.tolist() == want.tolist() and p.min() > 0.7
    assert np.mean(h.episode_returns[-50:]) > np.mean(h.episode_returns[:50])


def test_reinforce_with_baseline_learns_optimal_policy():
    env = TreasureHuntEnv(actions="adjacent")
    policy, V = SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4)
    reinforce_with_baseline(
        env, policy, V, n_episodes=300, lr_policy=0.05, lr_value=0.1, gamma=1.0, seed=1
    )
    got, want, p = _learned(policy)
    assert got.tolist() == want.tolist() and p.min() > 0.7


def test_reinforce_batched_learns_optimal_policy():
    envs = gym.make_vec(
        "gibbs_marl/TreasureHunt-v0", num_envs=8, vectorization_mode="sync", actions="adjacent"
    )
    policy, V = SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4)
    h = reinforce_batched(
        envs, policy, V, n_iterations=40, lr_policy=0.2, lr_value=0.4, gamma=1.0, seed=1
    )
    got, want, p = _learned(policy)
    assert got.tolist() == want.tolist() and p.min() > 0.7
    assert len(h.episode_returns) == 8 * 40


# ---------------------------------------------------------------------------------------------
# History, stopping, recording, errors
# ---------------------------------------------------------------------------------------------


def test_target_return_stops_training_and_history_is_consistent():
    env = TreasureHuntEnv(actions="adjacent")
    h = reinforce(
        env,
        SoftmaxPolicy.tabular(4, 4),
        n_episodes=2000,
        lr=0.1,
        gamma=1.0,
        seed=0,
        target_return=0.0,
        window=20,
    )
    assert h.solved_at_step is not None and len(h.episode_returns) < 2000
    assert np.mean(h.episode_returns[-20:]) >= 0.0
    assert h.episode_steps[-1] == h.env_steps == sum(h.episode_lengths)
    rm = h.running_mean(20)
    assert np.isclose(rm[-1], np.mean(h.episode_returns[-20:]))
    assert np.isclose(rm[0], h.episode_returns[0])


def test_progress_lines(capsys):
    reinforce(
        TreasureHuntEnv(), SoftmaxPolicy.tabular(4, 4), n_episodes=6, gamma=1.0, progress_every=3
    )
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("[reinforce] episode      3")


def test_learning_curve_in_rerun_recording(tmp_path):
    import rerun as rr

    from book.common import recording_rows

    path = tmp_path / "curve.rrd"
    rec = rr.RecordingStream("test_reinforce", recording_id="test_reinforce")
    rec.save(str(path))
    h = reinforce(
        TreasureHuntEnv(),
        SoftmaxPolicy.tabular(4, 4),
        n_episodes=7,
        gamma=1.0,
        recording=rec,
        log_path="curves/r1",
    )
    rec.flush()
    rec.disconnect()
    rows = recording_rows(path)
    assert rows.get("/curves/r1/return") == 7 and rows.get("/curves/r1/mean_return") == 7
    assert len(h.episode_returns) == 7


def test_gaussian_policy_runs_on_pendulum():
    env = gym.make("Pendulum-v1", max_episode_steps=20)
    h = reinforce_with_baseline(
        env,
        GaussianPolicy(3, 1, hidden=(8,)),
        ValueFunction(3, (8,)),
        n_episodes=2,
        update="episode",
        seed=0,
    )
    assert h.episode_lengths == [20, 20] and all(h.episode_truncated)


def test_invalid_arguments():
    env = TreasureHuntEnv()
    pi = SoftmaxPolicy.tabular(4, 4)
    with pytest.raises(ValueError, match="lr"):
        reinforce(env, pi, lr=-1.0)
    with pytest.raises(ValueError, match="gamma"):
        reinforce(env, pi, gamma=2.0)
    with pytest.raises(ValueError, match="update"):
        reinforce(env, pi, update="sometimes")
    with pytest.raises(ValueError, match="n_episodes"):
        reinforce(env, pi, n_episodes=0)
    with pytest.raises(ValueError, match="optimizer"):
        reinforce(env, pi, optimizer="rmsprop")
    with pytest.raises(ValueError, match="obs_dim"):
        reinforce(env, SoftmaxPolicy(3, 4))
    with pytest.raises(ValueError, match="SoftmaxPolicy"):
        reinforce(env, GaussianPolicy(4, 1))
    with pytest.raises(ValueError, match="value_fn"):
        reinforce_with_baseline(env, pi, ValueFunction(5))
    with pytest.raises(ValueError, match="VectorEnv"):
        reinforce_batched(env, pi, ValueFunction.tabular(4))


def test_chapter3_training_section_writes_learning_curves(tmp_path):
    from rerun.chunk import RrdReader

    import book.chapter3 as chapter3
    from book.common import Checks, recording_rows

    book = Checks("test")
    curves = chapter3.training_section(book, cartpole_steps=2_000)
    assert book.agree == 2 and not book.errata  # both learn policy iteration's policy
    assert (
        curves["treasure_hunt/reinforce"].episode_returns
        != curves["treasure_hunt/baseline"].episode_returns
    )
    path = tmp_path / "c3.rrd"
    mdp = rl.treasure_hunt()
    v = rl.policy_evaluation(mdp, rl.uniform_policy(mdp))
    chapter3.write_recording(path, {"u": ("u", mdp, v, None)}, v[None], mdp.states, curves)
    rows = recording_rows(path)
    strips = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if "/series/" in str(chunk.entity_path):
            (row,) = chunk.to_record_batch().column("LineStrips2D:strips").to_pylist()
            strips[str(chunk.entity_path)] = row[0]
    for name, h in curves.items():  # a static plot of the running mean, a point per episode
        task, algorithm = name.split("/")
        assert rows[f"/training/{task}/series/{algorithm}"] == 1
        assert len(strips[f"/training/{task}/series/{algorithm}"]) == len(h.episode_returns) > 0
