"""Checks of the Chapter 3 exercises (3.1 second pit, 3.2 the gamma^t factor, 3.3 the baseline).

The oracles: ``rl.envs.GridWorld`` (which builds any grid's MDP vectorised, independently of the
student's arrays), ``rl.policy_evaluation`` (Bellman's equation 3.1), ``rl.exact_policy_gradient``
(Theorem 3.1) and slow, obvious loops written here.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

import rl
from book.exercises._checking import Wrong, as_array, call, expect_array, fmt
from rl.envs import GridWorld


def _state_labels(mdp: rl.TabularMDP) -> list[str]:
    return [str(s) for s in mdp.states]


def sample_episodes(
    mdp: rl.TabularMDP, policy: np.ndarray, n: int, seed: int, max_steps: int = 400
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``n`` episodes (states, actions, rewards) of ``policy`` until a terminal state.

    All ``n`` are stepped together in numpy (inverse-CDF sampling of actions and next states);
    ``rewards[t]`` is r_{t+1}. Episodes still running after ``max_steps`` are a RuntimeError.
    """
    rng = np.random.default_rng(seed)
    T, R = mdp.transitions, mdp.rewards
    s = rng.choice(mdp.n_states, size=n, p=mdp.initial)
    alive = ~mdp.terminal[s]
    states, actions, rewards, running = [], [], [], []
    for _ in range(max_steps):
        if not alive.any():
            break
        a = (rng.random(n)[:, None] > np.cumsum(policy[s], axis=1)).sum(1)
        a = np.minimum(a, mdp.n_actions - 1)
        s2 = (rng.random(n)[:, None] > np.cumsum(T[s, a], axis=1)).sum(1)
        s2 = np.minimum(s2, mdp.n_states - 1)
        states.append(s)
        actions.append(a)
        rewards.append(R[s, a, s2])
        running.append(alive)
        s = np.where(alive, s2, s)
        alive = alive & ~mdp.terminal[s2]
    else:
        raise RuntimeError(f"episodes did not end within {max_steps} steps")
    S, A, Rw, M = map(np.array, (states, actions, rewards, running))  # [T, n]
    return [(S[M[:, k], k], A[M[:, k], k], Rw[M[:, k], k]) for k in range(n)]


# ------------------------------------------------------------------------------ 3.1 second pit


def second_pit_reference() -> rl.TabularMDP:
    """Example 3.1 with pits at (1,2) and (2,1), built by GridWorld (0-based cells there)."""
    return GridWorld(2, 2, pits=[(0, 1), (1, 0)], goals=[(1, 1)], slip=0.2, horizon=10).mdp


def second_pit(module: ModuleType) -> str:
    mdp = call(module, "second_pit_mdp")
    if not isinstance(mdp, rl.TabularMDP):
        raise Wrong(
            f"second_pit_mdp() should return an rl.TabularMDP; got {type(mdp).__name__}",
            hint="finish with rl.TabularMDP(T, R, initial, gamma, terminal=..., ...)",
        )
    ref = second_pit_reference()
    names = _state_labels(rl.treasure_hunt())
    acts = list(rl.treasure_hunt().actions)
    if mdp.n_states != 4 or mdp.n_actions != 4:
        raise Wrong("the number of (states, actions)", (4, 4), (mdp.n_states, mdp.n_actions))
    expect_array("terminal", ref.terminal, mdp.terminal, labels=names,
                 hint="only the diamond (2,2) ends the episode; pits do not")  # fmt: skip
    live = ~ref.terminal

    def sas(i: tuple[int, ...]) -> str:
        s, a, s2 = i
        return f"s={names[s]}, a={acts[a]}, s'={names[s2]}"

    expect_array(
        "transitions", np.where(live[:, None, None], ref.transitions, 0.0),
        np.where(live[:, None, None], mdp.transitions, 0.0), labels=sas,
        hint="a pit changes the rewards, not the dynamics: T is Example 3.1's",
    )  # fmt: skip
    possible = live[:, None, None] & (ref.transitions > 0)
    expect_array(
        "rewards", np.where(possible, ref.rewards, 0.0), np.where(possible, mdp.rewards, 0.0),
        labels=sas,
        hint="R(s', a, s) = -5 when s' is either pit, else |s - (2,2)|_1 - |s' - (2,2)|_1; "
        "rewards[s, a, s'] is R(s', a, s)",
    )  # fmt: skip

    rng = np.random.default_rng(0)
    for what, policy in (
        ("the uniform policy", rl.uniform_policy(ref)),
        ("a random softmax policy", rl.softmax_policy(ref, rng.normal(size=(4, 4)))),
    ):
        got = call(module, "bellman_values", ref, policy)
        expect_array(
            f"bellman_values(mdp, {what})", rl.policy_evaluation(ref, policy), got, labels=names,
            hint="solve (I - gamma P_pi) v = r_pi over the non-terminal states, with "
            "P_pi[s, s'] = sum_a pi(a|s) T(s'|s,a) and r_pi[s] = sum_a pi(a|s) sum_s' T R; "
            "terminal states have v = 0",
        )  # fmt: skip

    one = rl.treasure_hunt()
    v1 = rl.policy_evaluation(one, rl.uniform_policy(one))
    v2 = rl.policy_evaluation(ref, rl.uniform_policy(ref))
    _, star1 = rl.value_iteration(one)
    _, star2 = rl.value_iteration(ref)
    first = []
    for m, star in ((one, star1), (ref, star2)):
        a = int(np.argmax(star[0]))
        stays = m.transitions[0, a, 0] == 1.0
        first.append(
            f"{acts[a]!r}" + (" (off the grid: he stays put, at no cost)" if stays else "")
        )
    return (
        f"under the uniform policy v_pi((1,1)) falls from {fmt(v1[0])} (one pit) to "
        f"{fmt(v2[0])} (two pits), v_pi((2,1)) from {fmt(v1[2])} to {fmt(v2[2])}; the optimal "
        f"first move from (1,1) (rl.value_iteration) is {first[0]} with one pit and {first[1]} "
        "with two: with gamma = 1 and no cost for waiting, a hunter boxed in by pits never sets off."
    )


# ------------------------------------------------------------------------------ 3.2 gamma^t


GAMMA_T = 0.8  # discount of exercise 3.2: small enough that the missing gamma^t matters


def reinforce_gradient_loop(
    logits: np.ndarray,
    states: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    gamma: float,
    discount_weight: bool,
) -> np.ndarray:
    """The slow, obvious oracle: sum_t w_t g_t grad log pi(a_t|s_t), term by term."""
    grad = np.zeros_like(logits, dtype=float)
    T = len(rewards)
    for t in range(T):
        g = sum(gamma ** (k - t) * rewards[k] for k in range(t, T))
        s, a = states[t], actions[t]
        pi = np.exp(logits[s] - logits[s].max())
        pi /= pi.sum()
        w = gamma**t if discount_weight else 1.0
        for b in range(logits.shape[1]):
            grad[s, b] += w * g * ((a == b) - pi[b])
    return grad


def gamma_t(module: ModuleType) -> str:
    mdp = rl.treasure_hunt(gamma=GAMMA_T, horizon=None)
    names = _state_labels(mdp)
    acts = list(mdp.actions)
    rng = np.random.default_rng(1)
    logits = 0.5 * rng.normal(size=(4, 4))
    pi = rl.softmax_policy(mdp, logits)

    def sa(i: tuple[int, ...]) -> str:
        return f"s={names[i[0]]}, a={acts[i[1]]}"

    episodes = sample_episodes(mdp, pi, 3000, seed=2)
    longest = max(episodes, key=lambda e: len(e[2]))
    for weight in (False, True):
        got = call(module, "reinforce_gradient", logits, *longest, GAMMA_T, weight)
        expect_array(
            f"reinforce_gradient(..., discount_weight={weight}) on a {len(longest[2])}-step "
            "episode", reinforce_gradient_loop(logits, *longest, GAMMA_T, weight), got, sa,
            hint="g_t = sum_{k>=t} gamma^(k-t) rewards[k]; d log pi(a|s)/d logits[s, b] = "
            "1[a = b] - pi(b|s); the weight is gamma^t with discount_weight, else 1",
        )  # fmt: skip

    exact = rl.exact_policy_gradient(mdp, logits)
    means = {}
    for weight in (False, True):
        grads = np.stack(
            [
                as_array("reinforce_gradient", call(module, "reinforce_gradient", logits, *ep,
                                                    GAMMA_T, weight), (4, 4))
                for ep in episodes
            ]
        )  # fmt: skip
        means[weight] = (grads.mean(0), grads.std(0) / np.sqrt(len(grads)))
    mean, se = means[True]
    z = np.abs(mean - exact) / np.maximum(se, 1e-12)
    if (z > 5).any():
        i = tuple(int(k) for k in np.unravel_index(np.argmax(z), z.shape))
        raise Wrong(
            f"the average of {len(episodes)} episodes' reinforce_gradient(discount_weight=True) "
            f"at {sa(i)}", float(exact[i]), float(mean[i]),
            detail=f"{z[i]:.1f} standard errors away from Theorem 3.1's exact gradient",
            hint="with the gamma^t weight the average should match rl.exact_policy_gradient",
        )  # fmt: skip
    off, se0 = means[False]
    i = tuple(int(k) for k in np.unravel_index(np.argmax(np.abs(off - exact)), exact.shape))
    return (
        f"with gamma = {GAMMA_T} and {len(episodes)} episodes, at {sa(i)} Theorem 3.1's gradient "
        f"is {fmt(exact[i])}; the average with gamma^t is {fmt(means[True][0][i])} "
        f"(± {fmt(means[True][1][i])}), without it (the printed Algorithm 1) "
        f"{fmt(off[i])} (± {fmt(se0[i])}): the printed update weights late steps as much as "
        "early ones, so it follows the undiscounted state visits instead of eta(s) (Def. 3.10)."
    )


# ------------------------------------------------------------------------------ 3.3 baseline


BASELINE_ALPHA = 0.001  # Algorithm 2's alpha_w in exercise 3.3
BASELINE_EPISODES = 6000


def baseline_update_loop(
    w: np.ndarray, states: np.ndarray, returns: np.ndarray, alpha: float
) -> np.ndarray:
    """The oracle: Algorithm 2's w-step, one step t at a time, V(s, w) = w[s]."""
    w = np.array(w, dtype=float)
    for s, g in zip(states, returns, strict=True):
        w[s] += alpha * (g - w[s])
    return w


def learned_baseline(module: ModuleType) -> str:
    mdp = rl.treasure_hunt(horizon=None)  # gamma = 1, no time limit: v_pi of Bellman's equation
    names = _state_labels(mdp)
    pi = rl.uniform_policy(mdp)
    episodes = sample_episodes(mdp, pi, BASELINE_EPISODES, seed=3)
    returns = [rl.reinforce_algorithms.discounted_returns(r, mdp.gamma) for _, _, r in episodes]
    repeat = next(k for k, (s, _, _) in enumerate(episodes) if len(set(s)) < len(s))
    w0 = np.array([1.0, -2.0, 0.5, 0.0])
    got = call(module, "baseline_update", w0.copy(), episodes[repeat][0], returns[repeat], 0.1)
    expect_array(
        f"baseline_update(w, states, returns, alpha=0.1) on an episode that visits "
        f"{names[int(episodes[repeat][0][0])]} more than once",
        baseline_update_loop(w0, episodes[repeat][0], returns[repeat], 0.1), got, names,
        hint="Algorithm 2 updates w after every step t, so a state's second visit sees the "
        "first update: loop over t (w[states] += ... applies only one of repeated updates)",
    )  # fmt: skip

    w = np.zeros(mdp.n_states)
    for (states, _, _), g in zip(episodes, returns, strict=True):
        w = as_array("baseline_update", call(module, "baseline_update", w, states, g,
                                              BASELINE_ALPHA), (mdp.n_states,))  # fmt: skip
    v = rl.policy_evaluation(mdp, pi)
    expect_array(
        f"the baseline w after {BASELINE_EPISODES} episodes of the uniform policy (alpha_w = "
        f"{BASELINE_ALPHA}) against v_pi from Bellman's equation", v, w, names, atol=1.0,
        hint="Algorithm 2 with a fixed policy is Monte Carlo policy evaluation: w[s] should "
        "settle within about 1 of v_pi(s)",
    )  # fmt: skip
    return (
        f"after {BASELINE_EPISODES} episodes the learned baseline is {fmt(w)}; Bellman's "
        f"equation gives v_pi = {fmt(v)}. The baseline is a running average of the returns seen "
        "from each state: it converges to v_pi, and g_t - V(s_t) becomes the advantage."
    )
