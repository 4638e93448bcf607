# %% [markdown]
# # Exercise 3.2 — The gamma^t factor the printed REINFORCE omits
#
# Algorithm 1 updates theta with g_t grad log pi(a_t|s_t) at every step t. Theorem 3.1 with
# gamma < 1 weights the states by eta(s) = E[sum_t gamma^t P(S_0 -> s, t)] (Definition 3.10),
# so an unbiased sample of grad J needs a factor gamma^t on step t's term (Sutton and Barto 2018,
# Section 13.3):
#
#     grad J  ≈  sum_t gamma^t g_t grad log pi(a_t | s_t),   g_t = sum_{k>=t} gamma^(k-t) r_{k+1}.
#
# For the tabular softmax policy pi(a|s) = softmax(logits[s])_a,
# d log pi(a|s) / d logits[s', b] = 1[s' = s] (1[a = b] - pi(b|s)).
#
# Write one episode's estimate, with (`discount_weight=True`) and without the factor. The check
# averages your estimate over 3000 episodes of the treasure hunt with gamma = 0.8 and compares it
# with `rl.exact_policy_gradient` (Theorem 3.1, computed exactly from Bellman's equation).
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 3.2` (or `make exercise N=3.2`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import numpy as np

import rl


# %%
def reinforce_gradient(
    logits: np.ndarray,
    states: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    gamma: float,
    discount_weight: bool,
) -> np.ndarray:
    """One episode's REINFORCE estimate of grad J [S, A] for the tabular softmax policy.

    ``states[t]``, ``actions[t]`` are s_t, a_t (ints) and ``rewards[t]`` is r_{t+1}, t < T.
    Returns sum_t w_t g_t grad log pi(a_t|s_t) with w_t = gamma^t if ``discount_weight`` else 1.
    """
    states, actions = np.asarray(states), np.asarray(actions)
    grad = np.zeros_like(logits, dtype=float)
    # TODO(student): the returns-to-go g_t (rl.reinforce_algorithms.discounted_returns does it),
    # the weights w_t, pi = softmax of each row of logits, and add w_t g_t (1[a_t = b] - pi(b|s_t))
    # to grad[s_t, b] for every t and b (np.add.at adds repeated rows correctly).
    raise NotImplementedError("TODO(student): one episode's REINFORCE gradient")
    return grad


# %%
if __name__ == "__main__":
    mdp = rl.treasure_hunt(gamma=0.8, horizon=None)
    logits = np.zeros((4, 4))
    print("Theorem 3.1's exact gradient at the uniform policy:")
    print(rl.exact_policy_gradient(mdp, logits).round(3))
    episode = ([0, 2], [1, 3], [1.0, 1.0])  # (1,1) -down-> (2,1) -right-> (2,2)
    print(reinforce_gradient(logits, *episode, gamma=0.8, discount_weight=True).round(3))
