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
# The check compares your arrays with `rl.envs.GridWorld`'s and your values with
# `rl.policy_evaluation`.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 3.1` (or `make exercise N=3.1`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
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
    # TODO(student): fill T[i, j, k] = T(s_k | s_i, a_j) and R[i, j, k] = R(s_k, a_j, s_i) for
    # s_i, s_k in TREASURE_STATES and a_j in ACTIONS (MOVES[a] is the step of action a).
    # T: 0.8 to the cell a leads to, 0.2 to the other adjacent cell; off the grid: stay put.
    # R: -5 on arriving in either pit, else l1_distance(s, DIAMOND) - l1_distance(s', DIAMOND).
    raise NotImplementedError("TODO(student): fill T and R")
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
    live = ~mdp.terminal
    v = np.zeros(mdp.n_states)
    # TODO(student): form P_pi and r_pi (np.einsum helps), then solve for v[live] with
    # np.linalg.solve. Only the non-terminal states are unknowns.
    raise NotImplementedError("TODO(student): solve Bellman's equation")
    return v


# %%
if __name__ == "__main__":
    mdp = second_pit_mdp()
    print("v_pi under the uniform policy:", bellman_values(mdp, rl.uniform_policy(mdp)))
