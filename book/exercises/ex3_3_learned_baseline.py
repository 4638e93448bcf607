# %% [markdown]
# # Exercise 3.3 — REINFORCE's learned baseline against the true v_pi
#
# Algorithm 2 (REINFORCE with baseline) learns a value function V(s, w) beside the policy:
# after each step t of an episode,
#
#     A <- g_t - V(s_t, w);      w <- w + alpha_w A grad_w V(s_t, w).
#
# Take the tabular baseline V(s, w) = w[s], whose gradient is the one-hot vector e_{s_t}, and
# write this w-update over one episode. Then hold the policy fixed (alpha_theta = 0): the
# baseline alone is Monte Carlo policy evaluation, and should learn v_pi — the solution of
# Bellman's equation (3.1). The check runs your update over 6000 episodes of the treasure hunt
# under the uniform policy and compares w with `rl.policy_evaluation` (Example 3.2's values).
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 3.3` (or `make exercise N=3.3`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import numpy as np

import rl


# %%
def baseline_update(
    w: np.ndarray, states: np.ndarray, returns: np.ndarray, alpha: float
) -> np.ndarray:
    """Algorithm 2's w-updates over one episode, for V(s, w) = w[s]; returns the new w.

    ``states[t]`` is s_t and ``returns[t]`` is g_t; the steps are applied in order t = 0, 1, ...
    """
    w = np.array(w, dtype=float)
    # TODO(student): for each step t in order, A = g_t - w[s_t], then w[s_t] += alpha * A.
    raise NotImplementedError("TODO(student): Algorithm 2's w-update")
    return w


# %%
if __name__ == "__main__":
    mdp = rl.treasure_hunt(horizon=None)
    print("v_pi of the uniform policy:", rl.policy_evaluation(mdp, rl.uniform_policy(mdp)))
    w = baseline_update(np.zeros(4), [0, 2, 0, 1], [-3.0, -2.0, -4.0, -5.0], alpha=0.5)
    print("w after one short episode:", w)
