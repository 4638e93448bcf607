# %% [markdown]
# # Exercise 4.3 — What a box-pushing robot sees
#
# In Example 4.1's box pushing (`rl.envs.BoxPushingEnv`) each robot observes only the four cells
# next to it: o_i = (o_up, o_down, o_left, o_right), each one of B (the small box), BB (either
# half of the big box), nothing, robot (the other robot) or wall (off the grid).
#
# The global state is s = (x_1, y_1, x_2, y_2, x_B, y_B, x_BB, y_BB) on a size x size grid:
# x is the column, y the row, (1, 1) the top-left cell; up is (x, y - 1). The big box covers
# (x_BB, y_BB) and the cell below it, (x_BB, y_BB + 1); a delivered box reads (0, 0). When a
# cell holds several things, the first of wall, B, BB, robot counts.
#
# Write the sensor model: both robots' observations from the state, coded as
# `CELL_VALUES.index(...)` (0 B, 1 BB, 2 nothing, 3 robot, 4 wall). The check plays random
# episodes of the environment and compares your observations with the ones it hands out.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 4.3` (or `make exercise N=4.3`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import numpy as np

from rl.envs.box_pushing import CELL_VALUES, DIRECTIONS

STEPS = {"up": (0, -1), "down": (0, 1), "left": (-1, 0), "right": (1, 0)}  # (dx, dy)


# %%
def observe(state: np.ndarray, size: int) -> np.ndarray:
    """Both robots' observations [2, 4] (rows robot_1, robot_2; columns up, down, left, right)."""
    robots = [np.array(state[0:2]), np.array(state[2:4])]
    small, big = np.array(state[4:6]), np.array(state[6:8])
    out = np.zeros((2, 4), dtype=np.int64)
    # TODO(student): for each robot i and direction d, look at the cell robots[i] + STEPS[d] and
    # store CELL_VALUES.index("wall" / "B" / "BB" / "robot" / "nothing") in out[i, d].
    raise NotImplementedError("TODO(student): the sensor model")
    return out


# %%
if __name__ == "__main__":
    from rl.envs import BoxPushingEnv

    env = BoxPushingEnv(render_mode="ansi")
    env.reset(seed=3)
    print(env.render())
    print([[CELL_VALUES[v] for v in row] for row in observe(env.state(), env.size)])
