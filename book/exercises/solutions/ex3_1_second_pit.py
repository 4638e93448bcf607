# %% [markdown]
# # Exercise 3.1 — A second pit in the treasure hunt
#
# Example 3.1's drunk treasure hunter lives in a 2 x 2 grid: he starts at (1,1), the pit is at
# (1,2) and the diamond at (2,2). Put a **second pit at (2,1)**: arriving in either pit now costs
# -5. Everything else stays as in Example 3.1 with the fixed action set {up, down, left, right}:
# slip 0.2, a move off the grid leaves him where he is, gamma = 1, the diamond ends the episode.
#
# 1. Build the new MDP's arrays `T[s, a, s'] = T(s'|s, a)` and `R[s, a, s'] = R(s', a, s)`
#    (note the argument order: `rl.TabularMDP` stores them in the order things happen).
# 2. Solve Bellman's equation (3.1) for v_pi as the linear system it is (Section 3.1.2):
#    `(I - gamma P_pi) v = r_pi` over the non-terminal states, v = 0 on the terminal one.
#
# Check with `python -m book.exercises check 3.1` (or `make exercise N=3.1`): it compares your
# arrays with `rl.envs.GridWorld`'s and your values with `rl.policy_evaluation`.

# %%
import numpy as np

import rl
from rl.treasure_hunt import ACTIONS, MOVES, TREASURE_STATES, l1_distance

PITS = [(1, 2), (2, 1)]
DIAMOND = (2, 2)


# %%
def second_pit_mdp() -> rl.TabularMDP:
    """Example 3.1 (fixed actions, slip 0.2, gamma 1, horizon 10) with pits at (1,2) and (2,1)."""
    S, A = len(TREASURE_STATES), len(ACTIONS)
    T = np.zeros((S, A, S))
    R = np.zeros((S, A, S))
    for i, s in enumerate(TREASURE_STATES):
        adjacent = [c for c in TREASURE_STATES if l1_distance(s, c) == 1]
        for j, a in enumerate(ACTIONS):
            target = (s[0] + MOVES[a][0], s[1] + MOVES[a][1])
            if target not in TREASURE_STATES:
                T[i, j, i] = 1.0  # off the grid: he stays where he is
                continue
            (other,) = [c for c in adjacent if c != target]
            T[i, j, TREASURE_STATES.index(target)] = 0.8
            T[i, j, TREASURE_STATES.index(other)] = 0.2
        for k, s2 in enumerate(TREASURE_STATES):
            R[i, :, k] = -5.0 if s2 in PITS else l1_distance(s, DIAMOND) - l1_distance(s2, DIAMOND)
    initial = np.array([float(s == (1, 1)) for s in TREASURE_STATES])
    terminal = np.array([s == DIAMOND for s in TREASURE_STATES])
    return rl.TabularMDP(
        T, R, initial, gamma=1.0, terminal=terminal, states=list(TREASURE_STATES),
        actions=list(ACTIONS), horizon=10,
    )  # fmt: skip


# %%
def bellman_values(mdp: rl.TabularMDP, policy: np.ndarray) -> np.ndarray:
    """v_pi [S] from Bellman's equation (3.1), solved as a linear system.

    v = r_pi + gamma P_pi v on the non-terminal states, with P_pi[s, s'] = sum_a pi(a|s) T(s'|s,a)
    and r_pi[s] = sum_a pi(a|s) sum_s' T(s'|s,a) R(s', a, s); v = 0 on terminal states.
    """
    T, R = mdp.transitions, mdp.rewards
    P = np.einsum("sa,sat->st", policy, T)
    r = np.einsum("sa,sat,sat->s", policy, T, R)
    live = ~mdp.terminal
    v = np.zeros(mdp.n_states)
    A = np.eye(live.sum()) - mdp.gamma * P[np.ix_(live, live)]
    v[live] = np.linalg.solve(A, r[live])
    return v


# %%
if __name__ == "__main__":
    mdp = second_pit_mdp()
    print("v_pi under the uniform policy:", bellman_values(mdp, rl.uniform_policy(mdp)))
