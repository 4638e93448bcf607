"""Gymnasium environments: check_env, the FrozenLake-style P table, episode ends, Monte Carlo."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rl
from rl.envs import GridWorld, TreasureHuntEnv


def P_to_dense(P, S, A):
    T = np.zeros((S, A, S))
    R = np.zeros((S, A, S))
    for s in range(S):
        for a in range(A):
            for prob, s2, r, _ in P[s][a]:
                T[s, a, s2] += prob
                R[s, a, s2] = r
    return T, R


def rollouts(env, policy, n, gamma=1.0, seed=0):
    """Discounted returns and per-state visit counts of n episodes (actions from policy[s])."""
    rng = np.random.default_rng(seed)
    returns = np.zeros(n)
    visits = np.zeros(env.observation_space.n)
    lengths = np.zeros(n, dtype=int)
    for i in range(n):
        s, _ = env.reset(seed=seed + i)
        done, t, g = False, 0, 0.0
        while not done:
            visits[s] += 1
            a = rng.choice(policy.shape[1], p=policy[s])
            s, r, term, trunc, _ = env.step(a)
            g += gamma**t * r
            t += 1
            done = term or trunc
        returns[i], lengths[i] = g, t
    return returns, visits / n, lengths


@pytest.mark.parametrize("actions", ["fixed", "adjacent"])
def test_check_env_passes(actions):
    check_env(TreasureHuntEnv(actions=actions))
    check_env(gym.make("gibbs_marl/TreasureHunt-v0", actions=actions, render_mode="ansi").unwrapped)
    check_env(GridWorld(4, 5, pits=[(1, 1)], walls=[(2, 2)], actions=actions, horizon=30))


def test_registered_and_gym_make():
    env = gym.make("gibbs_marl/TreasureHunt-v0", actions="adjacent")
    obs, info = env.reset(seed=3)
    assert obs == 0 and info["action_mask"].tolist() == [0, 1, 0, 1]
    assert isinstance(env.unwrapped, TreasureHuntEnv)
    check_env(env.unwrapped)


@pytest.mark.parametrize("actions", ["fixed", "adjacent"])
def test_P_table_is_the_mdp(actions):
    env = TreasureHuntEnv(actions=actions)
    mdp = rl.treasure_hunt(actions=actions)
    assert env.mdp.states == mdp.states
    T, R = P_to_dense(env.P, 4, 4)
    used = mdp.available & ~mdp.terminal[:, None]
    np.testing.assert_allclose(T[used], mdp.transitions[used])
    np.testing.assert_allclose(R[T > 0], mdp.rewards[T > 0])
    for s in range(4):
        for a in range(4):
            assert all(
                term == mdp.terminal[s2] or mdp.terminal[s] for _, s2, _, term in env.P[s][a]
            )
            if not mdp.available[s, a]:  # outside A(s): the environment stays put
                assert [e[:2] for e in env.P[s][a]] == [(1.0, s)]


def test_step_samples_the_P_table():
    env = TreasureHuntEnv()
    env.reset(seed=0)
    counts = np.zeros(4)
    n = 4000
    for _ in range(n):
        env.s, env.t = 0, 0
        s2, r, *_ = env.step(1)  # down from (1,1)
        counts[s2] += 1
        assert r == {1: -5.0, 2: 1.0}[s2]
    # 0.8 / 0.2 within 5 standard errors
    assert abs(counts[2] / n - 0.8) < 5 * np.sqrt(0.16 / n)
    assert counts[0] == counts[3] == 0


def test_truncated_after_ten_steps_and_terminated_at_the_diamond():
    env = TreasureHuntEnv()
    env.reset(seed=0)
    for t in range(1, 11):
        s, r, term, trunc, _ = env.step(0)  # "up" from (1,1): stays put forever
        assert (s, r, term) == (0, 0.0, False)
        assert trunc == (t == 10)
    env = TreasureHuntEnv(slip=0.0, horizon=None)
    env.reset(seed=0)
    assert env.step(1)[:4] == (2, 1.0, False, False)  # down to (2,1)
    assert env.step(3)[:4] == (3, 1.0, True, False)  # right to the diamond
    with pytest.raises(ValueError, match="action must be"):
        env.step(7)


def test_render_ansi():
    env = TreasureHuntEnv(render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == "HP\n.D\n"
    assert TreasureHuntEnv().render() is None


@pytest.mark.parametrize("actions", ["fixed", "adjacent"])
def test_monte_carlo_matches_finite_and_infinite_horizon_values(actions):
    mdp = rl.treasure_hunt(actions=actions)
    pi = rl.uniform_policy(mdp)
    n = 3000
    for horizon, exact in (
        (10, rl.finite_horizon_values(mdp, pi)[0]),
        (None, rl.policy_evaluation(mdp, pi)[0]),  # Example 3.2 (v(1,1) = -9 for "fixed")
    ):
        returns, _, _ = rollouts(TreasureHuntEnv(actions=actions, horizon=horizon), pi, n)
        half_width = 4 * returns.std(ddof=1) / np.sqrt(n)
        assert abs(returns.mean() - exact) < half_width, (horizon, returns.mean(), exact)


def test_monte_carlo_visits_match_eta():
    mdp = rl.treasure_hunt()
    pi = rl.uniform_policy(mdp)
    eta, _ = rl.on_policy_distribution(mdp, pi)
    n = 3000
    _, visits, lengths = rollouts(TreasureHuntEnv(horizon=None), pi, n, seed=11)
    assert abs(lengths.mean() - eta.sum()) < 4 * lengths.std(ddof=1) / np.sqrt(n)
    np.testing.assert_allclose(visits, eta, atol=0.5)  # eta = (4, 2, 2, 0)
    assert visits[3] == 0


def test_proposition_3_1_bound_on_sampled_returns():
    gamma = 0.9
    mdp = rl.treasure_hunt()
    env = TreasureHuntEnv(horizon=None)
    pi = rl.uniform_policy(mdp)
    B = np.abs(mdp.rewards).max()  # rewards lie in [-5, 1]
    returns, _, _ = rollouts(env, pi, 500, gamma=gamma, seed=5)
    assert np.all(np.abs(returns) <= B / (1 - gamma))
    # and the Monte Carlo mean is the discounted value
    v = rl.policy_evaluation(mdp.with_gamma(gamma), pi)[0]
    assert abs(returns.mean() - v) < 4 * returns.std(ddof=1) / np.sqrt(500)


def test_gridworld_walls_pits_and_slip():
    env = GridWorld(
        3,
        4,
        start=(0, 0),
        goals=[(2, 3)],
        pits=[(1, 2)],
        walls=[(1, 1)],
        slip=0.3,
        step_reward=-0.1,
        goal_reward=10.0,
        pits_terminal=True,
    )
    mdp = env.mdp
    T = mdp.transitions
    wall, pit, goal = 1 * 4 + 1, 1 * 4 + 2, 2 * 4 + 3
    assert np.all(T[~mdp.terminal][:, :, wall] == 0)  # walls are never entered
    assert mdp.terminal[[wall, pit, goal]].all() and mdp.terminal.sum() == 3
    # (0,1) "down" hits the wall: stays put with probability 1
    assert T[1, 1, 1] == 1.0
    # (0,0) "right": 0.7 right, the slip 0.3 to the only other adjacent cell (1,0)
    assert T[0, 3, 1] == pytest.approx(0.7) and T[0, 3, 4] == pytest.approx(0.3)
    # rewards: shaping by the l1 distance to the goal, a step cost, a goal bonus, the pit
    R = mdp.rewards
    assert R[0, 3, 1] == pytest.approx(1 - 0.1)
    assert R[7, 1, goal] == pytest.approx(1 - 0.1 + 10.0)  # (1,3) down to the goal
    assert R[2, 1, pit] == -5.0  # (0,2) down into the pit (1,2)
    assert np.allclose(T.sum(axis=2)[~mdp.terminal], 1.0)
    check_env(env)


def test_gridworld_perpendicular_slip_like_frozenlake():
    mdp = GridWorld(3, 3, start=(1, 1), goals=[(0, 0)], slip=0.2, slip_to="perpendicular").mdp
    centre = 4
    T = mdp.transitions[centre, 0]  # "up" from the centre
    assert T[1] == pytest.approx(0.8) and T[3] == pytest.approx(0.1) and T[5] == pytest.approx(0.1)
    assert T[7] == 0.0  # never backwards


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(rows=0, cols=3), "rows must be a positive integer"),
        (dict(rows=2, cols=2, slip=1.5), "slip must be"),
        (dict(rows=2, cols=2, goals=[(5, 5)]), "outside"),
        (dict(rows=2, cols=2, goals=[(1, 1)], walls=[(1, 1)]), "overlap"),
        (dict(rows=2, cols=2, actions="diagonal"), "actions must be"),
        (dict(rows=2, cols=2, render_mode="video"), "render_mode"),
        (dict(rows=2, cols=2, goals=[]), "at least one goal"),
    ],
)
def test_gridworld_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridWorld(**kwargs)
