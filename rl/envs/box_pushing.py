"""The box-pushing Dec-POMDP of the report's Examples 4.1-4.3 as a PettingZoo ``ParallelEnv``.

Two robots (``robot_1``, ``robot_2``) on a ``size`` x ``size`` grid push a small box B and a big
box BB (two cells) to a goal G; the episode is truncated after ``horizon`` = 15 steps. This is the
report's modification of Seuken and Zilberstein (2007), not the canonical MADP ``boxPushingUAI07``
(which has turn / move-forward actions and sees one cell). Where the report is exact this module
follows it; every other rule is a choice, listed here (the contradictions are errata in
``book/chapter4.py``).

Coordinates and directions
--------------------------
Cells are (x, y) in {1..size}^2, x the column (left to right), y the row (top to bottom):
(1, 1) is the top-left cell and (5, 5) the bottom-right, as Example 4.1 says. Actions are
``Discrete(4)``, 0 up, 1 down, 2 left, 3 right (A_i = {up, down, left, right}), and move one cell:
up is (x, y - 1), down (x, y + 1), left (x - 1, y), right (x + 1, y). *Choice*: Example 4.1's
p(i, d) has up = (x_i, y_i + 1) and down = (x_i, y_i - 1), which with (1, 1) at the top left point
the wrong way; we keep the stated top-left origin and make up go up.

The boxes and the goal
----------------------
* The big box covers (x_BB, y_BB) and the cell below it, (x_BB, y_BB + 1): Example 4.1 calls
  x_BB "the top half". The robots move it only by both pushing from the same side at once, so only
  sideways: both stand in the two cells beside it (one beside each half) and both move towards
  it; it moves one cell if both cells it moves into are on the grid and free of the small box.
  A vertical push would need two robots behind a one-cell-wide end. Consequence: the big box never
  changes row, so it can reach G only when it starts in G's row.
* The small box moves one cell when a robot moves into it, if the cell beyond is on the grid, not
  part of the big box and not the other robot's cell; otherwise the robot stays. Two robots pushing
  it in different directions both stay; two in the same cell pushing the same way move it once.
* G is one cell, by default (size, ceil(size / 2)), the middle of the right-most column. The report
  does not place it (Figure 4.3 is not reproduced); its rule that boxes never start "in the
  left-most column" is what keeps a box pushable towards a goal on the right (nothing can push a
  box in column 1 to the right).
* A box is *delivered* when it reaches G (for the big box: its top half, (x_BB, y_BB) = (x_G, y_G)
  as printed); it is then taken off the grid, so each delivery is paid once. The episode
  terminates when both boxes are delivered, and is truncated after ``horizon`` steps.

Robots
------
A move off the grid leaves the robot in place (as in the report). A robot moving into a big-box
cell without the joint push stays. Robots may move into the same cell, or into each other's cells:
that is a collision, paid -5 by the printed test (x_1, y_1) = (x_2, y_2) on the new state; the
robots then share the cell until one leaves.

Initial states
--------------
Uniform over the configurations with: neither box on G nor in the left-most column, the big box
wholly on the grid, no two entities overlapping (the robots start in different cells).

Rewards (first case that holds, in the printed order)
-----------------------------------------------------
``reward="global"`` (Example 4.1), the same for both robots::

    100 if the big box is delivered this step, 40 if the small box is, -5 if the robots share a
    cell, -1 otherwise

``reward="local"`` (Example 4.2), robot i's own::

    100 if the big box is delivered this step; 0.8 if robot i moved the small box towards the goal
    (||x_{t,B} - x_G||_1 < ||x_{t-1,B} - x_G||_1 and x_{t,i} = x_{t-1,B}); -5 if the robots share a
    cell; -1 otherwise

Observations
------------
``MultiDiscrete([5, 5, 5, 5])``: what is in the cell up, down, left and right of the robot, coded
0 B, 1 BB, 2 nothing, 3 robot, 4 wall (Example 4.3's value set, in its order). Both halves of the
big box read BB; the other robot reads "robot" (Example 4.2 says the robots see each other when
adjacent; Example 4.1's cases list neither). With ``communication=True`` (Example 4.3) the robot
also receives the other robot's four cells and, as the issue asks, where the other robot is
relative to it, (dx + size - 1, dy + size - 1): ``MultiDiscrete([5] * 8 + [2 size - 1] * 2)``.

``infos[agent]`` holds ``collision``, ``small_delivered``, ``big_delivered`` and ``pushed_small``
(this robot moved the small box towards the goal) for the step. ``state()`` is the global state
(x_1, y_1, x_2, y_2, x_B, y_B, x_BB, y_BB), zeros for a delivered box.

>>> env = BoxPushingEnv(seed=0, render_mode="ansi")
>>> obs, infos = env.reset(seed=3)
>>> print(env.render())
. . b . 2
. 1 . . .
. . . . G
. . B . .
. . B . .
>>> env.state().tolist()
[2, 2, 5, 1, 3, 1, 3, 4]
>>> [CELL_VALUES[v] for v in obs["robot_2"]]   # up, down, left, right of (5, 1)
['wall', 'nothing', 'nothing', 'wall']
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from gibbs_marl.raster import HumanStream, cell_image, fill_discs
from rl._checks import check_count, check_seed
from rl.envs.gridworld import AGENT, FLOOR, LINE, cell_pixels

__all__ = ["BoxPushingEnv", "CELL_VALUES", "DIRECTIONS"]

DIRECTIONS = ["up", "down", "left", "right"]
CELL_VALUES = ["B", "BB", "nothing", "robot", "wall"]
_B, _BB, _NOTHING, _ROBOT, _WALL = range(5)
_MOVES = np.array([[0, -1], [0, 1], [-1, 0], [1, 0]], dtype=np.int64)  # (dx, dy)
_AGENTS = ["robot_1", "robot_2"]
# Frame colours (RGB): the goal, the small box, the big box, robot_2 (robot_1 is the grids' AGENT).
GOAL_CELL, SMALL_BOX, BIG_BOX, ROBOT_2 = (
    (140, 230, 120),
    (190, 140, 80),
    (120, 75, 35),
    (230, 120, 30),
)


class BoxPushingEnv(ParallelEnv):
    """Examples 4.1-4.3's box pushing as a PettingZoo ``ParallelEnv`` (rules: module docstring).

    Parameters
    ----------
    reward : "global" or "local"
        Example 4.1's shared reward or Example 4.2's per-robot rewards.
    communication : bool
        Example 4.3: each robot also observes the other's cells and relative position.
    size : int >= 3
    horizon : int
        Steps before truncation (15 in the report).
    goal : (x, y), optional
        Default (size, ceil(size / 2)).
    seed : int, optional
        Seeds the first ``reset()`` that is called without a seed.
    render_mode : None, "ansi", "rgb_array" or "human"
        "ansi": the grid as text (``render``'s docstring). "rgb_array": an ``H x W x 3`` ``uint8``
        frame of ``k = rl.envs.gridworld.cell_pixels(size, size)`` pixels a cell (64 for 5 x 5),
        cell (x, y) at rows ``(y - 1) k ..`` and columns ``(x - 1) k ..``: goal green, small box light
        brown, both big-box cells dark brown, robot_1 a blue and robot_2 an orange disc of radius
        0.35 k in their cells (side by side, smaller, when they share one). "human": the same frame
        streamed to a Rerun viewer at every reset and step.
    """

    metadata = {
        "render_modes": ["ansi", "rgb_array", "human"],
        "name": "box_pushing_v0",
        "is_parallelizable": True,
        "render_fps": 4,
    }

    def __init__(
        self,
        reward: Literal["global", "local"] = "global",
        communication: bool = False,
        size: int = 5,
        horizon: int = 15,
        goal: tuple[int, int] | None = None,
        seed: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if reward not in ("global", "local"):
            raise ValueError(f"reward must be 'global' or 'local', got {reward!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.size = check_count(size, "size", minimum=3)
        self.horizon = check_count(horizon, "horizon")
        self.reward_kind = reward
        self.communication = bool(communication)
        if goal is None:
            gx, gy = self.size, (self.size + 1) // 2
        else:
            ok = not isinstance(goal, str) and hasattr(goal, "__len__") and len(goal) == 2
            if not ok or any(
                isinstance(c, bool | np.bool_) or not isinstance(c, numbers.Integral) for c in goal
            ):  # (2.5, 3) is refused, not truncated to (2, 3)
                raise ValueError(f"goal must be a cell (x, y) of two integers, got {goal!r}")
            gx, gy = int(goal[0]), int(goal[1])
        if not (1 <= gx <= self.size and 1 <= gy <= self.size):
            raise ValueError(f"goal {goal} must lie on the {self.size} x {self.size} grid")
        if gx == 1:
            raise ValueError("the goal cannot be in the left-most column, where no box may start")
        self.goal = np.array([gx, gy], dtype=np.int64)
        self.render_mode = render_mode
        self._seed = None if seed is None else check_seed(seed)
        self._rng: np.random.Generator | None = None
        self.possible_agents = list(_AGENTS)
        self.agents: list[str] = []
        nvec = [5] * 4
        if self.communication:
            nvec = [5] * 8 + [2 * self.size - 1] * 2
        self._obs_space = {a: spaces.MultiDiscrete(nvec) for a in _AGENTS}
        self._act_space = {a: spaces.Discrete(4) for a in _AGENTS}
        self.state_space = spaces.Box(0, self.size, shape=(8,), dtype=np.int64)
        self.robots = np.zeros((2, 2), dtype=np.int64)
        self.small: np.ndarray | None = None
        self.big: np.ndarray | None = None
        self.t = 0
        self._human = HumanStream("gibbs_marl_box_pushing")

    # ---------------------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.MultiDiscrete:
        return self._obs_space[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space[agent]

    # ---------------------------------------------------------------------------- helpers
    def _on_grid(self, c: np.ndarray) -> bool:
        return bool(1 <= c[0] <= self.size and 1 <= c[1] <= self.size)

    def _big_cells(self) -> list[tuple[int, int]]:
        if self.big is None:
            return []
        x, y = map(int, self.big)
        return [(x, y), (x, y + 1)]

    def _cell_value(self, c: np.ndarray, other: int) -> int:
        if not self._on_grid(c):
            return _WALL
        if self.small is not None and np.array_equal(c, self.small):
            return _B
        if (int(c[0]), int(c[1])) in self._big_cells():
            return _BB
        if np.array_equal(c, self.robots[other]):
            return _ROBOT
        return _NOTHING

    def _cells(self, i: int) -> list[int]:
        return [self._cell_value(self.robots[i] + m, 1 - i) for m in _MOVES]

    def _observe(self) -> dict[str, np.ndarray]:
        own = [self._cells(0), self._cells(1)]
        out = {}
        for i, agent in enumerate(_AGENTS):
            o = list(own[i])
            if self.communication:
                d = self.robots[1 - i] - self.robots[i] + self.size - 1
                o += own[1 - i] + [int(d[0]), int(d[1])]
            out[agent] = np.array(o, dtype=np.int64)
        return out

    def state(self) -> np.ndarray:
        """(x_1, y_1, x_2, y_2, x_B, y_B, x_BB, y_BB); a delivered box reads (0, 0)."""
        zero = np.zeros(2, dtype=np.int64)
        small = zero if self.small is None else self.small
        big = zero if self.big is None else self.big
        return np.concatenate([self.robots[0], self.robots[1], small, big]).astype(np.int64)

    # ---------------------------------------------------------------------------- API
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is not None:
            self._rng = np.random.default_rng(check_seed(seed))
        elif self._rng is None:
            self._rng = np.random.default_rng(self._seed)
        rng, n, g = self._rng, self.size, tuple(self.goal)
        cells = [(x, y) for y in range(1, n + 1) for x in range(1, n + 1)]
        small_ok = [c for c in cells if c != g and c[0] > 1]
        big_ok = [c for c in small_ok if c[1] < n and (c[0], c[1] + 1) != g]
        while True:
            big = big_ok[rng.integers(len(big_ok))]
            small = small_ok[rng.integers(len(small_ok))]
            taken = {big, (big[0], big[1] + 1)}
            if small in taken:
                continue
            taken.add(small)
            free = [c for c in cells if c not in taken]
            k = rng.choice(len(free), size=2, replace=False)
            break
        self.robots = np.array([free[k[0]], free[k[1]]], dtype=np.int64)
        self.small = np.array(small, dtype=np.int64)
        self.big = np.array(big, dtype=np.int64)
        self.t = 0
        self.agents = list(_AGENTS)
        infos = {a: {} for a in self.agents}
        if self.render_mode == "human":
            self.render()
        return self._observe(), infos

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        if not isinstance(actions, Mapping):
            raise ValueError(
                f"step() takes a dict of actions, one per agent {self.agents}, got "
                f"{type(actions).__name__}"
            )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step() needs an action for every live agent, missing {missing}")
        unknown = [a for a in actions if a not in self.agents]
        if unknown:
            raise ValueError(f"step(): no live agent {unknown} (the agents are {self.agents})")
        act = []
        for a in _AGENTS:
            v = actions[a]
            # Discrete.contains takes Python and numpy integers (and 0-d integer arrays) but
            # also True; floats such as 1.5 and strings such as "1" are refused, not truncated
            if isinstance(v, bool | np.bool_) or not self._act_space[a].contains(v):
                raise ValueError(
                    f"{a}: action must be an integer 0 (up), 1 (down), 2 (left) or 3 (right), "
                    f"got {v!r}"
                )
            act.append(int(v))
        old_robots = self.robots.copy()
        old_small = None if self.small is None else self.small.copy()
        new = self._move(act)
        self.robots = new
        self.t += 1

        small_delivered = self.small is not None and np.array_equal(self.small, self.goal)
        big_delivered = self.big is not None and np.array_equal(self.big, self.goal)
        collision = bool(np.array_equal(self.robots[0], self.robots[1]))
        pushed = [False, False]
        if old_small is not None:
            d_old = np.abs(old_small - self.goal).sum()
            d_new = np.abs(self.small - self.goal).sum()
            pushed = [
                bool(d_new < d_old and np.array_equal(self.robots[i], old_small)) for i in (0, 1)
            ]
        del old_robots
        if small_delivered:
            self.small = None
        if big_delivered:
            self.big = None

        if self.reward_kind == "global":
            r = 100.0 if big_delivered else 40.0 if small_delivered else -5.0 if collision else -1.0
            rewards = {a: r for a in _AGENTS}
        else:
            rewards = {}
            for i, a in enumerate(_AGENTS):
                rewards[a] = (
                    100.0 if big_delivered else 0.8 if pushed[i] else -5.0 if collision else -1.0
                )
        done = self.small is None and self.big is None
        trunc = self.t >= self.horizon and not done
        obs = self._observe()
        terminations = {a: done for a in _AGENTS}
        truncations = {a: trunc for a in _AGENTS}
        infos = {
            a: {
                "collision": collision,
                "small_delivered": bool(small_delivered),
                "big_delivered": bool(big_delivered),
                "pushed_small": pushed[i],
            }
            for i, a in enumerate(_AGENTS)
        }
        if done or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _move(self, act: list[int]) -> np.ndarray:
        """Resolve one joint move (module docstring); moves the boxes, returns robot positions."""
        robots = self.robots.copy()
        d = _MOVES[act]  # [2, 2]
        # 1. the big box: both robots push it sideways from the same side
        if self.big is not None and act[0] == act[1] and act[0] in (2, 3):
            dx = int(d[0, 0])
            x, y = map(int, self.big)
            behind = {(x - dx, y), (x - dx, y + 1)}
            if {tuple(map(int, robots[0])), tuple(map(int, robots[1]))} == behind:
                dest = [np.array([x + dx, y]), np.array([x + dx, y + 1])]
                blocked = any(
                    not self._on_grid(c)
                    or (self.small is not None and np.array_equal(c, self.small))
                    for c in dest
                )
                if not blocked:
                    self.big = self.big + np.array([dx, 0])
                    return robots + d
                return robots
        # 2. each robot alone
        target = robots + d
        big = self._big_cells()
        pushers = []
        stay = [False, False]
        for i in (0, 1):
            c = target[i]
            if not self._on_grid(c) or (int(c[0]), int(c[1])) in big:
                stay[i] = True
            elif self.small is not None and np.array_equal(c, self.small):
                beyond = self.small + d[i]
                ok = (
                    self._on_grid(beyond)
                    and (int(beyond[0]), int(beyond[1])) not in big
                    and not np.array_equal(beyond, robots[1 - i])
                )
                if ok:
                    pushers.append(i)
                else:
                    stay[i] = True
        if pushers:
            dirs = {act[i] for i in pushers}
            if len(dirs) == 1:
                self.small = self.small + d[pushers[0]]
            else:
                stay[pushers[0]] = stay[pushers[1]] = True
        for i in (0, 1):
            if (
                i not in pushers
                and self.small is not None
                and np.array_equal(target[i], self.small)
            ):
                stay[i] = True  # the small box now fills the cell it was moving into
        return np.where(np.array(stay)[:, None], robots, target)

    def frame(self) -> np.ndarray:
        """The board as an ``rgb_array`` frame (see ``render_mode`` in the class docstring)."""
        n, k = self.size, cell_pixels(self.size, self.size)
        colours = np.empty((n, n, 3), dtype=np.uint8)  # [row y - 1, column x - 1]
        colours[:] = FLOOR
        colours[self.goal[1] - 1, self.goal[0] - 1] = GOAL_CELL
        if self.small is not None:
            colours[self.small[1] - 1, self.small[0] - 1] = SMALL_BOX
        for x, y in self._big_cells():
            colours[y - 1, x - 1] = BIG_BOX
        img = cell_image(colours, k, 1 if k >= 8 else 0, LINE)
        centres = (self.robots - 0.5) * k  # (x, y) cells to pixel centres
        radius = 0.35 * k
        if np.array_equal(self.robots[0], self.robots[1]):  # one cell: side by side
            centres = centres + np.array([[-0.22 * k, 0.0], [0.22 * k, 0.0]])
            radius = 0.2 * k
        return fill_discs(img, centres, radius, np.array([AGENT, ROBOT_2]))

    def render(self) -> str | np.ndarray | None:
        """The grid as text ("ansi": G goal, b small box, B big box, 1 / 2 robots, * both in one
        cell), or a frame ("rgb_array"; "human" streams it to Rerun and returns None)."""
        if self.render_mode is None:
            return None
        if self.render_mode == "rgb_array":
            return self.frame()
        if self.render_mode == "human":
            self._human.show(self.frame(), self.t)
            return None
        n = self.size
        grid = [["." for _ in range(n)] for _ in range(n)]
        grid[self.goal[1] - 1][self.goal[0] - 1] = "G"
        if self.small is not None:
            grid[self.small[1] - 1][self.small[0] - 1] = "b"
        for x, y in self._big_cells():
            grid[y - 1][x - 1] = "B"
        for i, (x, y) in enumerate(self.robots):
            cur = grid[y - 1][x - 1]
            grid[y - 1][x - 1] = "*" if cur in "12" else str(i + 1)
        return "\n".join(" ".join(row) for row in grid)

    def close(self) -> None:
        self._human.close()


class BoxPushingBatch:
    """Many boards of :class:`BoxPushingEnv` stepped at once with numpy (for training loops).

    The rules are the PettingZoo environment's, vectorised; a test steps both side by side and
    checks that every observation, reward, termination and state agrees. All boards run in
    lockstep: :meth:`reset` starts E episodes (each drawn exactly as ``BoxPushingEnv.reset(seed)``
    draws it) and a board whose episode has ended stays frozen, with zero rewards and
    ``live`` False, until the next reset.

    Arrays: ``robots`` [E, 2, 2], ``small`` / ``big`` [E, 2] with ``small_alive`` / ``big_alive``
    [E], ``t`` [E]. :meth:`step` takes actions [E, 2] and returns (obs [E, 2, D], rewards [E, 2],
    terminated [E], truncated [E], info dict of [E] or [E, 2] arrays).
    """

    def __init__(
        self,
        n_envs: int,
        reward: Literal["global", "local"] = "global",
        communication: bool = False,
        size: int = 5,
        horizon: int = 15,
        goal: tuple[int, int] | None = None,
    ) -> None:
        self.n_envs = check_count(n_envs, "n_envs")
        self._single = BoxPushingEnv(reward, communication, size, horizon, goal)
        self.size, self.horizon = self._single.size, self._single.horizon
        self.goal, self.reward_kind = self._single.goal, reward
        self.communication = self._single.communication
        self.nvec = self._single.observation_space(_AGENTS[0]).nvec
        E = self.n_envs
        self.robots = np.zeros((E, 2, 2), dtype=np.int64)
        self.small = np.zeros((E, 2), dtype=np.int64)
        self.big = np.zeros((E, 2), dtype=np.int64)
        self.small_alive = np.zeros(E, dtype=bool)
        self.big_alive = np.zeros(E, dtype=bool)
        self.t = np.zeros(E, dtype=np.int64)
        self.live = np.zeros(E, dtype=bool)
        self._started = False  # set by reset() or load(): step() before either is refused

    def load(self, row: int, env: BoxPushingEnv) -> None:
        """Copy the state of a PettingZoo board into row ``row``."""
        self.robots[row] = env.robots
        self.small_alive[row] = env.small is not None
        self.big_alive[row] = env.big is not None
        self.small[row] = 0 if env.small is None else env.small
        self.big[row] = 0 if env.big is None else env.big
        self.t[row] = env.t
        self.live[row] = bool(env.agents)
        self._started = True

    def reset(self, seeds: Any) -> np.ndarray:
        """Start one episode per board, board e drawn as ``BoxPushingEnv().reset(seed=seeds[e])``."""
        seeds = np.asarray(seeds)
        if seeds.shape != (self.n_envs,):
            raise ValueError(f"need {self.n_envs} seeds, got shape {seeds.shape}")
        for e, s in enumerate(seeds):
            self._single.reset(seed=int(s))
            self.load(e, self._single)
        return self.observe()

    def _on_grid(self, c: np.ndarray) -> np.ndarray:
        return (c >= 1).all(-1) & (c <= self.size).all(-1)

    def _in_big(self, c: np.ndarray) -> np.ndarray:
        """c [E, ..., 2] in a big-box cell of its board."""
        shape = (-1,) + (1,) * (c.ndim - 2)
        bx, by = self.big[:, 0].reshape(shape), self.big[:, 1].reshape(shape)
        alive = self.big_alive.reshape(shape)
        return alive & (c[..., 0] == bx) & ((c[..., 1] == by) | (c[..., 1] == by + 1))

    def _is_small(self, c: np.ndarray) -> np.ndarray:
        shape = (-1,) + (1,) * (c.ndim - 2)
        alive = self.small_alive.reshape(shape)
        return alive & (c == self.small.reshape(shape + (2,))).all(-1)

    def _cells(self) -> np.ndarray:
        """[E, 2, 4] cell values around each robot."""
        c = self.robots[:, :, None, :] + _MOVES[None, None]  # [E, 2, 4, 2]
        other = self.robots[:, ::-1][:, :, None, :]
        out = np.full(c.shape[:-1], _NOTHING, dtype=np.int64)
        out = np.where((c == other).all(-1), _ROBOT, out)
        out = np.where(self._in_big(c), _BB, out)
        out = np.where(self._is_small(c), _B, out)
        return np.where(self._on_grid(c), out, _WALL)

    def observe(self) -> np.ndarray:
        own = self._cells()
        if not self.communication:
            return own
        rel = self.robots[:, ::-1] - self.robots + self.size - 1
        return np.concatenate([own, own[:, ::-1], rel], axis=-1)

    def features(self, obs: np.ndarray) -> np.ndarray:
        """One-hot of each observation component, concatenated: [..., D] -> [..., sum(nvec)]
        float32 (the input of a linear or neural policy)."""
        offs = np.concatenate([[0], np.cumsum(self.nvec)[:-1]])
        x = np.zeros(obs.shape[:-1] + (int(self.nvec.sum()),), dtype=np.float32)
        np.put_along_axis(x, obs + offs, 1.0, axis=-1)
        return x

    def step(self, actions: Any):
        """One joint move on every board; actions [E, 2] integers in 0..3 (class docstring)."""
        if not self._started:
            raise RuntimeError("BoxPushingBatch.step() called before reset(): no board has begun")
        a = np.asarray(actions)
        want = f"integers in 0..3 of shape ({self.n_envs}, 2)"
        if a.shape != (self.n_envs, 2):
            raise ValueError(f"actions must be {want}, got shape {a.shape}")
        if not np.issubdtype(a.dtype, np.integer):  # 1.5, NaN, None, "1", True are not actions
            bad = a.reshape(-1)[0] if a.size else None
            raise ValueError(f"actions must be {want}, got dtype {a.dtype} (e.g. {bad!r})")
        if a.min() < 0 or a.max() > 3:
            raise ValueError(f"actions must be {want}, got values in [{a.min()}, {a.max()}]")
        live = self.live.copy()
        d = _MOVES[a]  # [E, 2, 2]
        robots, E = self.robots.copy(), self.n_envs
        rows = np.arange(E)
        old_small, old_alive = self.small.copy(), self.small_alive.copy()
        # 1. the big box, pushed sideways by both robots from the same side
        dx = d[:, 0, 0]
        joint = live & self.big_alive & (a[:, 0] == a[:, 1]) & (a[:, 0] >= 2)
        bx, by = self.big[:, 0], self.big[:, 1]
        c1 = np.stack([bx - dx, by], -1)
        c2 = np.stack([bx - dx, by + 1], -1)
        r0, r1 = robots[:, 0], robots[:, 1]
        behind = ((r0 == c1).all(-1) & (r1 == c2).all(-1)) | (
            (r0 == c2).all(-1) & (r1 == c1).all(-1)
        )
        joint &= behind
        dest = np.stack([np.stack([bx + dx, by], -1), np.stack([bx + dx, by + 1], -1)], 1)
        blocked = ~self._on_grid(dest).all(1) | self._is_small(dest).any(1)
        moved_big = joint & ~blocked
        self.big = np.where(moved_big[:, None], self.big + np.stack([dx, 0 * dx], -1), self.big)
        new = np.where(moved_big[:, None, None], robots + d, robots)
        # 2. each robot alone (boards without a joint push)
        alone = live & ~joint
        target = robots + d
        on = self._on_grid(target)
        in_big = self._in_big(target)
        at_small = self._is_small(target) & on
        beyond = self.small[:, None, :] + d
        ok = self._on_grid(beyond) & ~self._in_big(beyond) & ~(beyond == robots[:, ::-1]).all(-1)
        stay = ~on | in_big | (at_small & ~ok)
        pusher = at_small & ok & ~stay
        both = pusher.all(1)
        conflict = both & (a[:, 0] != a[:, 1])
        stay |= conflict[:, None] & pusher
        first = np.where(pusher[:, 0], 0, 1)
        push_dir = d[rows, first]
        small_moves = alone & pusher.any(1) & ~conflict
        self.small = np.where(small_moves[:, None], self.small + push_dir, self.small)
        into_box = ~pusher & self._is_small(target)
        stay |= into_box
        single = np.where(stay[..., None], robots, target)
        new = np.where(alone[:, None, None], single, new)
        self.robots = new
        self.t = self.t + live

        small_del = live & self.small_alive & (self.small == self.goal).all(-1)
        big_del = live & self.big_alive & (self.big == self.goal).all(-1)
        collision = live & (self.robots[:, 0] == self.robots[:, 1]).all(-1)
        closer = np.abs(self.small - self.goal).sum(-1) < np.abs(old_small - self.goal).sum(-1)
        pushed = (live & old_alive & closer)[:, None] & (self.robots == old_small[:, None]).all(-1)
        self.small_alive &= ~small_del
        self.big_alive &= ~big_del
        if self.reward_kind == "global":
            r = np.where(big_del, 100.0, np.where(small_del, 40.0, np.where(collision, -5.0, -1.0)))
            rewards = np.repeat(r[:, None], 2, axis=1)
        else:
            base = np.where(collision, -5.0, -1.0)[:, None]
            rewards = np.where(big_del[:, None], 100.0, np.where(pushed, 0.8, base))
        rewards = np.where(live[:, None], rewards, 0.0)
        done = live & ~self.small_alive & ~self.big_alive
        trunc = live & ~done & (self.t >= self.horizon)
        self.live = live & ~done & ~trunc
        info = {
            "collision": collision,
            "small_delivered": small_del,
            "big_delivered": big_del,
            "pushed_small": pushed,
            "live": live,
        }
        return self.observe(), rewards, done, trunc, info
