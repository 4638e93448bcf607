"""The Bayes filter (Definition 4.2) against the brute-force posterior over state trajectories."""

import itertools

import numpy as np
import pytest

import rl
from rl.pomdp import (
    TabularPOMDP,
    bayes_filter,
    belief_trajectory,
    noisy_treasure_hunt,
    random_pomdp,
    sample_episode,
)


def brute_force_posterior(pomdp, actions, observations, initial_observation=None):
    """P(S_T = s | history) by summing P(s_0..s_T, o_1..o_T | a) over every state trajectory."""
    mdp = pomdp.mdp
    T, S = mdp.transitions, pomdp.n_states
    Z = pomdp._Z  # [A, S, O]
    post = np.zeros(S)
    for traj in itertools.product(range(S), repeat=len(actions) + 1):
        p = mdp.initial[traj[0]]
        if initial_observation is not None:
            p *= Z[0, traj[0], initial_observation]
        for t, (a, o) in enumerate(zip(actions, observations, strict=True)):
            s, s2 = traj[t], traj[t + 1]
            step = (s2 == s) * 1.0 if mdp.terminal[s] else T[s, a, s2]
            p *= step * Z[a, s2, o]
        post[traj[-1]] += p
    return post / post.sum()


@pytest.mark.parametrize("action_dependent", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_filter_equals_brute_force_posterior(seed, action_dependent):
    pomdp = random_pomdp(3, 2, 3, seed=seed, action_dependent=action_dependent)
    for k in range(3):
        # a history that can happen: sampled from the model itself
        _, actions, obs = sample_episode(pomdp, np.full((3, 2), 0.5), steps=4, seed=100 * seed + k)
        traj = belief_trajectory(pomdp, pomdp.mdp.initial, actions, obs)
        assert traj.shape == (len(actions) + 1, 3)
        assert np.allclose(traj.sum(axis=1), 1.0) and np.all(traj >= 0)
        for t in range(1, len(actions) + 1):
            want = brute_force_posterior(pomdp, actions[:t], obs[:t])
            assert np.allclose(traj[t], want, atol=1e-12)


def test_initial_observation_conditions_b0():
    pomdp = random_pomdp(3, 2, 3, seed=7)
    _, actions, obs = sample_episode(pomdp, np.full((3, 2), 0.5), steps=3, seed=1)
    o0 = int(np.argmax(pomdp.sensor() @ np.ones(3)))  # an observation with positive probability
    traj = belief_trajectory(pomdp, pomdp.mdp.initial, actions, obs, initial_observation=o0)
    assert np.allclose(
        traj[0],
        pomdp.sensor()[:, o0] * pomdp.mdp.initial / (pomdp.sensor()[:, o0] @ pomdp.mdp.initial),
    )
    want = brute_force_posterior(pomdp, actions, obs, initial_observation=o0)
    assert np.allclose(traj[-1], want)


def test_treasure_hunter_with_terminal_diamond_is_absorbing():
    pomdp = noisy_treasure_hunt(0.8)
    actions = ["down", "right", "right", "up"]
    obs = [(2, 1), (2, 2), (2, 2), (1, 2)]
    ai = [pomdp.mdp.action_index(a) for a in actions]
    oi = [pomdp.observation_index(o) for o in obs]
    traj = belief_trajectory(pomdp, pomdp.mdp.initial, actions, obs)
    for t in range(1, 5):
        assert np.allclose(traj[t], brute_force_posterior(pomdp, ai[:t], oi[:t]))
    # mass on the diamond (terminal) never leaves it
    assert traj[3, 3] >= traj[2, 3] - 1e-12


def test_perfect_sensor_gives_the_state():
    mdp = rl.treasure_hunt()
    pomdp = TabularPOMDP(mdp, np.eye(4))
    b = bayes_filter(pomdp, mdp.initial, "down", 2)
    assert b.tolist() == [0.0, 0.0, 1.0, 0.0]


def test_impossible_observation_raises_a_clear_error_not_nan():
    mdp = rl.treasure_hunt()
    pomdp = TabularPOMDP(mdp, np.eye(4))
    # from (1,1), "down" reaches (2,1) or (1,2), never (2,2)
    with pytest.raises(ValueError, match="probability 0 under the current belief"):
        bayes_filter(pomdp, mdp.initial, "down", 3)
    with pytest.raises(ValueError, match="probability 0"):
        belief_trajectory(pomdp, mdp.initial, ["down", "down"], [2, 0])


@pytest.mark.parametrize(
    "Z, match",
    [
        (np.ones((4, 2)), "sums to 2"),
        (np.ones((3, 2)) / 2, "shape"),
        (-np.eye(4) + 2 * np.eye(4)[[1, 0, 3, 2]], "negative"),
        (np.full((4, 4, 2), np.nan), "NaN"),
    ],
)
def test_sensor_model_validation(Z, match):
    with pytest.raises(ValueError, match=match):
        TabularPOMDP(rl.treasure_hunt(), Z)


def test_bad_arguments():
    pomdp = noisy_treasure_hunt()
    b0 = pomdp.mdp.initial
    with pytest.raises(ValueError, match="probability distribution"):
        bayes_filter(pomdp, [0.5, 0.5, 0.5, 0.0], 0, 0)
    with pytest.raises(ValueError, match="shape"):
        bayes_filter(pomdp, [1.0, 0.0], 0, 0)
    with pytest.raises(ValueError, match="no action labelled"):
        bayes_filter(pomdp, b0, "jump", 0)
    with pytest.raises(ValueError, match="outside"):
        bayes_filter(pomdp, b0, 0, 9)
    with pytest.raises(ValueError, match="one observation per action"):
        belief_trajectory(pomdp, b0, [0, 1], [0])
    with pytest.raises(ValueError, match="accuracy"):
        noisy_treasure_hunt(1.5)
    dep = random_pomdp(3, 2, 2, seed=0, action_dependent=True)
    with pytest.raises(ValueError, match="depends on the action"):
        dep.sensor()


def test_sensor_array_is_read_only():
    pomdp = noisy_treasure_hunt()
    with pytest.raises(ValueError, match="read-only"):
        pomdp.observation_model[0, 0] = 1.0


# ----------------------------------------------------- silent and cryptic inputs (issue 24)
@pytest.mark.parametrize("steps", [-1, 2.5, None, float("inf")])
def test_sample_episode_names_bad_steps(steps):
    """steps=-1 returned only the start state; 2.5 gave a TypeError from range()."""
    pomdp = noisy_treasure_hunt()
    with pytest.raises(ValueError, match=r"steps must be a non-negative integer"):
        sample_episode(pomdp, lambda t: 0, steps, seed=0)


def test_sample_episode_of_zero_steps_is_the_start_state():
    states, actions, obs = sample_episode(noisy_treasure_hunt(), lambda t: 0, 0, seed=0)
    assert len(states) == 1 and actions == obs == []


@pytest.mark.parametrize("seed", [-1, 1.5, None, "1"])
def test_sample_episode_names_a_bad_seed(seed):
    with pytest.raises(ValueError, match=r"seed must be a non-negative integer"):
        sample_episode(noisy_treasure_hunt(), lambda t: 0, 3, seed=seed)


@pytest.mark.parametrize("returned", [9, -1, True, "fly"])
def test_sample_episode_names_a_policy_returning_no_action(returned):
    with pytest.raises(ValueError, match=r"policy\(0\) returned"):
        sample_episode(noisy_treasure_hunt(), lambda t: returned, 3, seed=0)


def test_sample_episode_takes_action_labels_from_a_policy():
    pomdp = noisy_treasure_hunt()
    _, actions, _ = sample_episode(pomdp, lambda t: "down", 1, seed=0)
    assert actions == [pomdp.mdp.action_index("down")]


@pytest.mark.parametrize(
    "table, match",
    [
        (np.full((4, 2), 0.5), r"shape \(4, 4\)"),
        (np.full((4, 4), 0.3), "probability distribution over the actions"),
        ([["a"] * 4] * 4, "array of probabilities or a callable"),
    ],
)
def test_sample_episode_names_a_bad_policy_table(table, match):
    with pytest.raises(ValueError, match=match):
        sample_episode(noisy_treasure_hunt(), table, 3, seed=0)


@pytest.mark.parametrize("accuracy", ["0.8", True, float("nan"), 1.5, None])
def test_noisy_treasure_hunt_names_a_bad_accuracy(accuracy):
    """ "0.8" gave "'<=' not supported between instances of 'float' and 'str'"."""
    with pytest.raises(ValueError, match=r"accuracy must be a probability in \[0, 1\]"):
        noisy_treasure_hunt(accuracy)


def test_slip_and_dec_tiger_accuracy_are_checked_the_same_way():
    with pytest.raises(ValueError, match=r"slip must be a probability in \[0, 1\], got '0.2'"):
        rl.treasure_hunt(slip="0.2")
    with pytest.raises(ValueError, match=r"accuracy must be a probability in \[0, 1\]"):
        rl.dec_tiger("0.85")
    assert noisy_treasure_hunt(np.float32(0.5)).sensor()[0, 0] == 0.5
