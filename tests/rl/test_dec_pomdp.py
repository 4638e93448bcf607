"""Dec-POMDPs (Definition 4.3): exact evaluation against trajectory enumeration, MAA* against
brute force, and Dec-Tiger's published optimal values."""

import itertools

import numpy as np
import pytest

import rl
from rl.dec_pomdp import (
    DecPOMDP,
    SearchStats,
    brute_force_optimum,
    centralised_pomdp_value,
    dec_tiger,
    evaluate_joint_policy,
    joint_policy_from_function,
    maa_star,
    policy_tree_lines,
    random_dec_pomdp,
)


def oracle_value(dec, policy, horizon):
    """Sum over every state and joint-observation trajectory, one path at a time."""
    n, S = dec.n_agents, dec.n_states
    T, Z, r = dec.mdp.transitions, dec.observation_model, dec.rewards
    obs_tuples = list(itertools.product(*[range(c) for c in dec.observation_counts]))

    def rec(t, s, p, hists):
        acts = []
        for i in range(n):
            k = 0
            for o in hists[i]:
                k = k * dec.observation_counts[i] + o
            acts.append(int(policy[i][t][k]))
        ja = int(np.ravel_multi_index(acts, dec.action_counts))
        total = p * dec.gamma**t * r[s, ja]
        if t + 1 == horizon:
            return total
        for s2 in range(S):
            for jo, obs in enumerate(obs_tuples):
                q = p * T[s, ja, s2] * Z[ja, s2, jo]
                if q > 0:
                    total += rec(t + 1, s2, q, [h + (o,) for h, o in zip(hists, obs, strict=True)])
        return total

    return sum(rec(0, s, dec.mdp.initial[s], [()] * n) for s in range(S))


def random_policy(dec, horizon, rng):
    return tuple(
        [
            rng.integers(0, dec.action_counts[i], dec.observation_counts[i] ** t)
            for t in range(horizon)
        ]
        for i in range(dec.n_agents)
    )


@pytest.mark.parametrize(
    "counts",
    [((2, 3), (2, 2)), ((2, 2, 2), (2, 1, 3)), ((3,), (2,))],
)
def test_evaluation_equals_trajectory_enumeration(counts):
    rng = np.random.default_rng(0)
    for seed in range(3):
        dec = random_dec_pomdp(3, *counts, seed=seed, gamma=0.9)
        for h in (1, 2, 3):
            pol = random_policy(dec, h, rng)
            assert np.isclose(evaluate_joint_policy(dec, pol, h), oracle_value(dec, pol, h))


@pytest.mark.parametrize("seed", range(5))
def test_maa_star_equals_brute_force_on_random_problems(seed):
    dec = random_dec_pomdp(2, (2, 2), (2, 2), seed=seed, gamma=0.95)
    for h in (1, 2, 3):
        v_bf, p_bf = brute_force_optimum(dec, h)
        v_astar, p_astar = maa_star(dec, h)
        assert np.isclose(v_bf, v_astar, atol=1e-10)
        assert np.isclose(evaluate_joint_policy(dec, p_bf, h), v_bf)
        assert np.isclose(evaluate_joint_policy(dec, p_astar, h), v_astar)


@pytest.mark.parametrize("seed", range(3))
def test_maa_star_without_clustering_agrees(seed):
    dec = random_dec_pomdp(2, (2, 2), (2, 2), seed=seed)
    tiger = dec_tiger()
    for h in (2, 3):
        assert np.isclose(maa_star(dec, h, cluster=False)[0], maa_star(dec, h)[0])
    assert np.isclose(maa_star(tiger, 4, cluster=False)[0], maa_star(tiger, 4)[0])


def test_lossless_clustering_merges_equivalent_histories():
    from rl.dec_pomdp import _cluster_types

    alpha = np.zeros((2, 3, 2))
    alpha[:, 0, :] = [[0.1, 0.2], [0.05, 0.05]]
    alpha[:, 1, :] = 2 * alpha[:, 0, :]  # same P(s, y | x): one type with x = 0
    alpha[:, 2, :] = [[0.0, 0.1], [0.0, 0.0]]
    alpha /= alpha.sum()
    merged, lab1, lab2 = _cluster_types(alpha)
    assert lab1[0] == lab1[1] != lab1[2]
    assert np.isclose(merged.sum(), 1.0) and merged.shape[1] == 2
    assert len(set(lab2.tolist())) == merged.shape[2]


def test_maa_star_equals_brute_force_with_unequal_agents():
    dec = random_dec_pomdp(3, (3, 2), (2, 3), seed=11)
    for h in (1, 2):
        assert np.isclose(brute_force_optimum(dec, h)[0], maa_star(dec, h)[0])


def test_dec_tiger_published_optimal_values():
    tiger = dec_tiger()
    for h, want in ((1, -2.0), (2, -4.0), (3, 5.1908)):
        v, pol = brute_force_optimum(tiger, h)
        assert round(v, 4) == want
        assert np.isclose(maa_star(tiger, h)[0], v)
    stats = SearchStats()
    v4, pol4 = maa_star(tiger, 4, stats=stats)
    assert round(v4, 2) == 4.80 and round(v4, 4) == 4.8028
    assert np.isclose(evaluate_joint_policy(tiger, pol4, 4), v4)
    assert stats.last_stage_solves >= 1
    # the optimal h = 4 policy listens three times and opens only after three agreeing reports
    lines = policy_tree_lines(tiger, pol4[0], 0)
    assert lines[:3] == [
        "t=0: listen",
        "t=1: hear-left -> listen; hear-right -> listen",
        "t=2: "
        + "; ".join(
            f"{a},{b} -> listen"
            for a in ("hear-left", "hear-right")
            for b in ("hear-left", "hear-right")
        ),
    ]
    with pytest.raises(ValueError, match="out of reach"):
        maa_star(tiger, 5, cluster=False)  # 3^8 x 3^8 rules at stage 3 without clustering
    with pytest.raises(ValueError, match="pairs of policy trees"):
        brute_force_optimum(tiger, 4)


def test_dec_tiger_model_matches_the_madp_file():
    tiger = dec_tiger()
    L = lambda a, b: tiger.joint_action((a, b))  # noqa: E731
    r = tiger.rewards  # [s, a], s = 0 tiger-left
    assert r[:, L("listen", "listen")].tolist() == [-2, -2]
    assert r[:, L("open-left", "open-left")].tolist() == [-50, 20]
    assert r[:, L("open-right", "open-right")].tolist() == [20, -50]
    assert r[:, L("open-left", "open-right")].tolist() == [-100, -100]
    assert r[:, L("open-left", "listen")].tolist() == [-101, 9]
    assert r[:, L("listen", "open-right")].tolist() == [9, -101]
    Z = tiger.observation_model
    assert np.allclose(Z[L("listen", "listen"), 0], [0.7225, 0.1275, 0.1275, 0.0225])
    assert np.allclose(Z[L("listen", "open-left")], 0.25)
    assert np.allclose(tiger.mdp.transitions[:, L("open-left", "listen")], 0.5)
    assert np.allclose(tiger.mdp.transitions[:, L("listen", "listen")], np.eye(2))


def test_always_listen_and_centralised_bound():
    tiger = dec_tiger()
    listen = joint_policy_from_function(tiger, lambda i, h: 0, 3)
    assert evaluate_joint_policy(tiger, listen, 3) == -6.0
    # Q_POMDP (shared observations) bounds the decentralised optimum from above
    for h in (1, 2, 3, 4):
        bound = centralised_pomdp_value(tiger, tiger.mdp.initial, h)[0]
        assert bound >= maa_star(tiger, h)[0] - 1e-9


def test_validation():
    tiger = dec_tiger()
    with pytest.raises(ValueError, match="one table per agent"):
        evaluate_joint_policy(tiger, ([np.array([0])],), 1)
    with pytest.raises(ValueError, match="integer actions"):
        evaluate_joint_policy(tiger, ([np.array([0]), np.array([0])],) * 2, 2)
    with pytest.raises(ValueError, match="outside"):
        evaluate_joint_policy(tiger, ([np.array([5])],) * 2, 1)
    with pytest.raises(ValueError, match="stages"):
        evaluate_joint_policy(tiger, ([np.array([0])],) * 2, 2)
    mdp = rl.random_mdp(2, 4, seed=0)
    with pytest.raises(ValueError, match="joint actions number"):
        DecPOMDP(mdp, np.full((2, 4), 0.25), (3, 3), (2, 2))
    with pytest.raises(ValueError, match="shape"):
        DecPOMDP(mdp, np.full((2, 3), 1 / 3), (2, 2), (2, 2))
    with pytest.raises(ValueError, match="sums to"):
        DecPOMDP(mdp, np.full((2, 4), 0.3), (2, 2), (2, 2))
    with pytest.raises(ValueError, match="two agents"):
        maa_star(random_dec_pomdp(2, (2, 2, 2), (2, 2, 2), seed=0), 1)
    with pytest.raises(ValueError, match="no action"):
        tiger.joint_action(("listen", "dance"))


# ------------------------------------------------------------ guards before the work (issue 24)
def test_brute_force_counts_trees_in_logarithms():
    """3^(2^h - 1) trees per agent is never formed: the message gives its power of ten."""
    tiger = dec_tiger()
    # h = 7: 3^127 trees per agent, 3^254 ~ 10^121 pairs (the old message printed all 122 digits)
    with pytest.raises(ValueError, match=r"horizon 7 has about 10\^121 pairs .*max_pairs = 5,000"):
        brute_force_optimum(tiger, 7)
    with pytest.raises(ValueError, match=r"horizon 30 has about 10\^1024610092 pairs"):
        brute_force_optimum(tiger, 30)
    with pytest.raises(ValueError, match=r"horizon 1000000 has more than 10\^300 pairs"):
        brute_force_optimum(tiger, 10**6)
    # at the limit the exact integers decide: h = 2 has 27 x 27 = 729 pairs
    assert round(brute_force_optimum(tiger, 2, max_pairs=729)[0], 4) == -4.0
    with pytest.raises(ValueError, match=r"729 pairs of policy trees \(max_pairs = 728\)"):
        brute_force_optimum(tiger, 2, max_pairs=728)
    with pytest.raises(ValueError, match="max_pairs must be a positive integer"):
        brute_force_optimum(tiger, 2, max_pairs=0)


def test_joint_policy_from_function_refuses_a_huge_horizon_before_calling():
    tiger = dec_tiger()

    def never(i, h):
        raise AssertionError("called before the size check")

    with pytest.raises(ValueError, match=r"horizon 40: agent 0's policy table has 1,099,511,"):
        joint_policy_from_function(tiger, never, 40)
    with pytest.raises(ValueError, match=r"7 observation histories \(max_entries = 6\)"):
        joint_policy_from_function(tiger, never, 3, max_entries=6)  # 1 + 2 + 4 histories
    assert len(joint_policy_from_function(tiger, lambda i, h: 0, 3, max_entries=7)[0]) == 3
    for bad in (-1, 2.5, None):
        with pytest.raises(ValueError, match="horizon must be a positive integer"):
            joint_policy_from_function(tiger, never, bad)


@pytest.mark.parametrize("action", [9, -1, True, 1.0, "listen", None])
def test_joint_policy_from_function_names_a_bad_action(action):
    with pytest.raises(
        ValueError, match=r"agent_policy\(0, \(\)\) returned .* need an action index"
    ):
        joint_policy_from_function(dec_tiger(), lambda i, h: action, 2)


def test_evaluate_joint_policy_refuses_before_allocating():
    """h = 22 over Dec-Tiger's joint histories: S^2 4^21 = 1.8e13 entries, refused by name."""
    tiger = dec_tiger()
    policy = tuple([np.zeros(2**t, dtype=np.int64) for t in range(22)] for _ in range(2))
    with pytest.raises(ValueError, match=r"horizon 22 needs 17,592,186,044,416 entries"):
        evaluate_joint_policy(tiger, policy, 22)
    listen = joint_policy_from_function(tiger, lambda i, h: 0, 3)
    # h = 3: S^2 4^2 = 64 entries; the limit is inclusive
    assert evaluate_joint_policy(tiger, listen, 3, max_entries=64) == -6.0
    with pytest.raises(ValueError, match=r"max_entries = 63"):
        evaluate_joint_policy(tiger, listen, 3, max_entries=63)


def test_maa_star_refuses_a_horizon_whose_tables_cannot_exist():
    """maa_star(dec_tiger(), 10**6) died with RecursionError in its Q_POMDP bound."""
    tiger = dec_tiger()
    with pytest.raises(ValueError, match=r"horizon 1000000: .* about 10\^301030 observation"):
        maa_star(tiger, 10**6)
    with pytest.raises(ValueError, match=r"horizon 25: .*max_entries = 20,000,000"):
        maa_star(tiger, 25)  # 2^25 - 1 histories per agent


def one_state_dec_pomdp(gamma):
    """S = 1: the belief never changes, so Q_POMDP has one belief per stage."""
    T = np.ones((1, 4, 1))
    R = np.array([0.5, -1.0, 2.0, 0.0]).reshape(1, 4, 1)
    mdp = rl.TabularMDP(T, R, [1.0], gamma)
    return DecPOMDP(mdp, np.full((4, 1, 4), 0.25), (2, 2), (2, 2))


def test_centralised_pomdp_value_runs_any_number_of_steps_without_recursion():
    dec = one_state_dec_pomdp(0.99)
    steps = 5000  # beyond Python's recursion limit (1000): the old recursion raised RecursionError
    v = centralised_pomdp_value(dec, np.array([[2.0]]), steps)[0]
    # every stage takes the best reward 2: V = mass 2 x 2 (1 - gamma^steps) / (1 - gamma)
    assert np.isclose(v, 2 * 2 * (1 - 0.99**steps) / (1 - 0.99), rtol=1e-9)


@pytest.mark.parametrize("steps", [-1, 2.5, None, float("nan")])
def test_centralised_pomdp_value_names_bad_steps(steps):
    tiger = dec_tiger()
    with pytest.raises(ValueError, match=r"steps must be a non-negative integer"):
        centralised_pomdp_value(tiger, tiger.mdp.initial, steps)


def test_centralised_pomdp_value_names_bad_beliefs():
    tiger = dec_tiger()
    with pytest.raises(ValueError, match=r"beliefs must have shape \[B, 2\]"):
        centralised_pomdp_value(tiger, [0.2, 0.3, 0.5], 2)
    with pytest.raises(ValueError, match="finite and non-negative"):
        centralised_pomdp_value(tiger, [0.5, -0.5], 2)


@pytest.mark.parametrize("action", [True, np.bool_(False), 1.0, None])
def test_joint_action_refuses_what_is_neither_index_nor_label(action):
    """``(True, 0)`` was taken as joint action 3 (True == 1)."""
    with pytest.raises(ValueError, match="agent 0"):
        dec_tiger().joint_action((action, 0))
