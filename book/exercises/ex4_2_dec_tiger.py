# %% [markdown]
# # Exercise 4.2 — A Dec-Tiger policy of your own
#
# Dec-Tiger (Nair et al. 2003; `rl.dec_tiger()`) is the classic small Dec-POMDP (Definition 4.3):
# a tiger is behind the left or the right door; two agents each choose listen, open-left or
# open-right. Both listening costs 2 and each agent then hears the tiger's side correctly with
# probability 0.85, independently. Opening the tiger's door together costs 50, the other door
# together pays 20; different doors cost 100, one opening the tiger's door while the other
# listens costs 101, the other door while the other listens pays 9. Any opened door resets the
# tiger uniformly.
#
# Each agent sees only **its own** observations: write the rule an agent follows, from the tuple
# of what it has heard so far ("hear-left" / "hear-right"), over a horizon of 3 steps. Reach the
# optimum, which the check finds with multi-agent A* (`rl.maa_star`) and compares with the exact
# value of your joint policy (`rl.evaluate_joint_policy`).
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 4.2` (or `make exercise N=4.2`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
from rl.dec_pomdp import TIGER_ACTIONS, TIGER_OBSERVATIONS

HORIZON = 3


# %%
def tiger_rule(agent: int, heard: tuple[str, ...]) -> str:
    """Agent ``agent``'s action ("listen", "open-left" or "open-right") after hearing ``heard``.

    ``heard`` is () at the first step, then one entry per step so far.
    """
    # TODO(student): decide from the length of ``heard`` (how many steps are left) and from
    # what was heard. Always listening is safe but earns -2 a step.
    raise NotImplementedError("TODO(student): an agent's rule")


# %%
if __name__ == "__main__":
    import itertools

    print("actions:", TIGER_ACTIONS)
    for t in range(HORIZON):
        for heard in itertools.product(TIGER_OBSERVATIONS, repeat=t):
            print(heard, "->", tiger_rule(0, heard))
