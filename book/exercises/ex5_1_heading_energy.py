# %% [markdown]
# # Exercise 5.1 — A new energy term in the Gibbs reward
#
# Section 5.2.4 rewards robot i with its local reward r_i = exp(-E_i), where E_i sums the unary
# energies psi_t, psi_k, psi_c, psi_o, psi_b and the mean pairwise energy over N_i. Any behaviour we
# want more of can be one more energy. Add a **heading energy**
#
#     psi_h(o_i) = c_h (1 - cos theta_i),    cos theta_i = v_i . (p_c - p_i) / (|v_i| |p_c - p_i|),
#
# which is 0 for a robot heading straight for the target and 2 c_h for one heading away. A robot at
# rest (or on the target) has no heading: take cos theta_i = 0 there (as flocking order does).
#
# `flocking.rewards.RewardScheme` splits a reward into named per-robot `terms` (each
# [n_envs, n_agents]) and `combine`s them; `GibbsReward.combine` is exp(-sum of the terms). So a
# subclass that adds `terms["psi_h"]` is all it takes. The check drives a flock with the Reynolds
# controller in `FlockingEnv` with your scheme as the reward, and compares every step's terms and
# rewards with `GibbsReward`'s plus a robot-by-robot loop for psi_h.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 5.1` (or `make exercise N=5.1`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import torch

from flocking import FlockingConfig
from flocking.rewards import GibbsReward, RewardInputs


# %%
class HeadingReward(GibbsReward):
    """GibbsReward plus the heading energy psi_h = c_h (1 - cos(v_i, p_c - p_i))."""

    name = "gibbs+heading"
    c_h = 0.05

    def terms(self, inputs: RewardInputs) -> dict[str, torch.Tensor]:
        terms = super().terms(inputs)
        # TODO(student): terms["psi_h"] = c_h (1 - cos), [n_envs, n_agents], vectorised (no loops
        # over robots): inputs.positions and inputs.velocities are [E, N, 2], inputs.target_position
        # [E, 2]; cos = 0 where the speed or the distance to the target is (nearly) 0.
        raise NotImplementedError("TODO(student): the heading energy")
        return terms


# %%
if __name__ == "__main__":
    from flocking import FlockingEnv

    cfg = FlockingConfig(n_agents=5, n_obstacles=4)
    env = FlockingEnv(cfg, 2, HeadingReward(cfg), seed=0, actions="continuous")
    obs, info = env.reset(seed=0)
    obs, rewards, _, _, info = env.step(torch.zeros(2, 5, 2))
    print({name: term.mean().item() for name, term in info["reward_terms"].items()})
