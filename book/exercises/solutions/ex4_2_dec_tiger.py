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

# %%
from rl.dec_pomdp import TIGER_ACTIONS, TIGER_OBSERVATIONS

HORIZON = 3


# %%
def tiger_rule(agent: int, heard: tuple[str, ...]) -> str:
    """Agent ``agent``'s action ("listen", "open-left" or "open-right") after hearing ``heard``.

    ``heard`` is () at the first step, then one entry per step so far.
    """
    if len(heard) < HORIZON - 1:
        return "listen"
    if all(h == "hear-left" for h in heard):
        return "open-right"
    if all(h == "hear-right" for h in heard):
        return "open-left"
    return "listen"


# %%
if __name__ == "__main__":
    import itertools

    print("actions:", TIGER_ACTIONS)
    for t in range(HORIZON):
        for heard in itertools.product(TIGER_OBSERVATIONS, repeat=t):
            print(heard, "->", tiger_rule(0, heard))
