# %% [markdown]
# # Exercise 4.1 — The Bayes filter by hand
#
# In a POMDP the agent does not see its state; it keeps a belief b_t(s), updated after each
# action a_{t-1} and observation o_t by the Bayes filter (Definition 4.2):
#
#     b_t(s) = eta Z(o_t | s) sum_{s'} T(s | a_{t-1}, s') b_{t-1}(s'),
#
# in two steps: **predict** (push the belief through the dynamics) and **correct** (weigh it by
# the likelihood of what was seen, then normalise; eta is one over the sum).
#
# Arrays, as `rl` stores them: `T[s', a, s] = T(s | a, s')` (from s' by a to s; terminal states
# are made absorbing), `Z[s, o] = Z(o | s)`, beliefs are vectors over S.
#
# The check runs your two steps along sampled episodes of the noisy treasure hunter
# (`rl.pomdp.noisy_treasure_hunt`) and of random POMDPs, against `rl.pomdp.predict_belief` and
# `rl.pomdp.condition_belief`.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 4.1` (or `make exercise N=4.1`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import numpy as np

import rl


# %%
def predict(T: np.ndarray, belief: np.ndarray, action: int) -> np.ndarray:
    """The prediction sum_{s'} T(s | a, s') b(s') [S], with T[s', a, s] = T(s | a, s')."""
    # TODO(student): sum over the previous state s' (the first axis of T).
    raise NotImplementedError("TODO(student): the prediction step")


def correct(Z: np.ndarray, predicted: np.ndarray, observation: int) -> np.ndarray:
    """The correction eta Z(o | s) b(s) [S], with Z[s, o] = Z(o | s) and eta normalising."""
    # TODO(student): weigh by the likelihood of the observation, then normalise.
    raise NotImplementedError("TODO(student): the correction step")


def bayes_filter(T: np.ndarray, Z: np.ndarray, belief: np.ndarray, action: int, observation: int):
    """One step of the Bayes filter: correct(predict(...))."""
    return correct(Z, predict(T, belief, action), observation)


# %%
if __name__ == "__main__":
    pomdp = rl.pomdp.noisy_treasure_hunt(accuracy=0.7)
    T, Z = np.array(pomdp.mdp.transitions), pomdp.sensor()
    b0 = pomdp.mdp.initial
    down, saw_21 = pomdp.mdp.action_index("down"), pomdp.observation_index((2, 1))
    print("after 'down' and seeing (2,1):", bayes_filter(T, Z, b0, down, saw_21).round(4))
