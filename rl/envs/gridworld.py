"""Grid worlds: the treasure hunt of Example 3.1 generalised to any size (Sections 3.1-3.2).

A ``rows x cols`` grid of cells (r, c), 0-based, state index s = r * cols + c (row-major, as in
Example 3.1). Actions: 0 up, 1 down, 2 left, 3 right ("down" increases r).

Dynamics (the report's Example 3.1 rule, generalised): a move off the grid or into a wall leaves the
agent where it is, T(s|s,a) = 1. Otherwise it reaches the intended cell with probability 1 - slip
and stumbles into one of the *other* cells adjacent to s (not walls, on the grid) with probability
slip, split equally; ``slip_to="perpendicular"`` only stumbles sideways, as in Gymnasium's
FrozenLake. With no other adjacent cell the whole mass goes to the intended one.

Rewards R(s', a, s): ``pit_reward`` when s' is a pit; otherwise
``shaping * (d(s) - d(s')) + step_reward + goal_reward * [s' is a goal]`` with d the l1 (taxi-cab)
distance to the nearest goal. The treasure hunt is ``pit_reward=-5, shaping=1`` and zeros.

Goals (and walls, which are never entered) are terminal; pits are terminal only with
``pits_terminal``. ``actions="adjacent"`` restricts A(s) to the moves that stay on the grid and off
walls, as in the first formulation of Example 3.1.

The MDP (``env.mdp``) is built vectorised in the successor form of :mod:`rl.mdp` with K = 4 slots
per (s, a), one per direction, so a 300 x 300 grid takes a few megabytes (a dense T would take
259 GB). ``env.P`` is the FrozenLake-style table ``P[s][a] = [(prob, next_state, reward,
terminated)]`` (built on first access; ``transition_table(states)`` builds part of it).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gibbs_marl.raster import HumanStream, cell_image, fill_discs
from rl._checks import check_count
from rl.mdp import TabularMDP

__all__ = ["GridWorld", "ACTION_NAMES", "cell_pixels"]

ACTION_NAMES = ["up", "down", "left", "right"]
_DR = np.array([-1, 1, 0, 0])
_DC = np.array([0, 0, -1, 1])
_VERTICAL = np.array([True, True, False, False])

Cell = tuple[int, int]

# Frame colours (RGB): floor, wall, pit (the report's tar), goal (its diamond), agent, grid lines.
FLOOR, WALL, PIT, GOAL = (235, 235, 235), (60, 60, 60), (70, 45, 25), (240, 200, 40)
AGENT, LINE = (40, 90, 200), (190, 190, 190)


def cell_pixels(rows: int, cols: int) -> int:
    """Side of a cell in ``rgb_array`` frames: ``max(4, min(64, 512 // max(rows, cols)))`` pixels.

    Frames of small grids are about 512 pixels across (64-pixel cells at most); big grids keep
    4-pixel cells, so a 300 x 300 grid draws 1200 x 1200.
    """
    return max(4, min(64, 512 // max(int(rows), int(cols))))


def _cells(cells: Iterable[Cell] | None, rows: int, cols: int, name: str) -> np.ndarray:
    out = np.zeros(rows * cols, dtype=bool)
    for cell in cells or ():
        r, c = (int(x) for x in cell)
        if not (0 <= r < rows and 0 <= c < cols):
            raise ValueError(f"{name}: cell {cell} is outside the {rows} x {cols} grid")
        out[r * cols + c] = True
    return out


class GridWorld(gym.Env):
    """A Gymnasium grid world that also exposes its exact :class:`TabularMDP` (``.mdp``).

    ## Description
    The agent walks on a ``rows x cols`` grid from ``start`` to one of ``goals``, avoiding ``pits``
    and ``walls``; see the module docstring for the dynamics and rewards.

    ## Action space
    ``Discrete(4)``: 0 up, 1 down, 2 left, 3 right. With ``actions="adjacent"`` the actions in A(s)
    are given by ``info["action_mask"]``; the environment treats any other action like a move off
    the grid (the agent stays put), which is also what ``P`` says.

    ## Observation space
    ``Discrete(rows * cols)``, the state index r * cols + c.

    ## Episode end
    ``terminated`` on reaching a goal (or a pit with ``pits_terminal``); ``truncated`` after
    ``horizon`` steps (None: never).

    ## Rendering
    ``render_mode="ansi"``: the grid as text. ``"rgb_array"``: an ``H x W x 3`` ``uint8`` frame,
    ``H = rows * k``, ``W = cols * k`` with ``k = cell_pixels(rows, cols)``: cell (r, c) covers rows
    ``r*k .. r*k + k - 1`` and columns ``c*k .. c*k + k - 1``; floor light grey, walls dark grey, pits
    brown (the report's tar), goals gold, one-pixel grid lines, the agent a blue disc of radius
    0.35 k centred in its cell. ``"human"``: the same frame streamed to a Rerun viewer at every
    reset and step (:class:`gibbs_marl.raster.HumanStream`).

    Examples
    --------
    >>> env = GridWorld(2, 2, goals=[(1, 1)], pits=[(0, 1)], pit_reward=-5.0, horizon=10)
    >>> obs, info = env.reset(seed=0)
    >>> obs, env.mdp.n_states, env.P[0][1]     # from (0,0) "down": 0.8 to (1,0), 0.2 to the pit
    (0, 4, [(0.8, 2, 1.0, False), (0.2, 1, -5.0, False)])
    """

    metadata = {"render_modes": ["ansi", "rgb_array", "human"], "render_fps": 4}

    def __init__(
        self,
        rows: int,
        cols: int,
        *,
        start: Cell | Sequence[Cell] = (0, 0),
        goals: Sequence[Cell] | None = None,
        pits: Sequence[Cell] = (),
        walls: Sequence[Cell] = (),
        slip: float = 0.2,
        slip_to: Literal["adjacent", "perpendicular"] = "adjacent",
        actions: Literal["fixed", "adjacent"] = "fixed",
        pit_reward: float = -5.0,
        goal_reward: float = 0.0,
        step_reward: float = 0.0,
        shaping: float = 1.0,
        pits_terminal: bool = False,
        gamma: float = 1.0,
        horizon: int | None = None,
        render_mode: str | None = None,
        state_labels: Sequence[Any] | None = None,
    ) -> None:
        """Build the grid, its exact MDP (``self.mdp``) and the Gymnasium spaces.

        Parameters
        ----------
        rows, cols : int
            Grid size; cells (r, c) with 0 <= r < rows, 0 <= c < cols, state r * cols + c.
        start : cell or sequence of cells
            Where episodes start (several: uniformly at random, lambda of Definition 3.1).
        goals, pits, walls : sequences of cells
            Goals are terminal (default: the bottom-right cell); pits cost ``pit_reward`` on
            arrival (terminal with ``pits_terminal``); walls are never entered.
        slip : float in [0, 1]
            Probability of stumbling into another cell than the intended one (0.2 in Example 3.1).
        slip_to : "adjacent" or "perpendicular"
            Stumble into any other adjacent cell (the report's rule) or only sideways.
        actions : "fixed" or "adjacent"
            All four actions everywhere (off the grid = stay put), or A(s) = the moves that stay on
            the grid and off walls (``info["action_mask"]``).
        pit_reward, goal_reward, step_reward, shaping : float
            R(s', a, s) = pit_reward if s' is a pit, else shaping (d(s) - d(s')) + step_reward +
            goal_reward [s' is a goal], d = l1 distance to the nearest goal.
        pits_terminal : bool
            Whether pits end the episode.
        gamma : float in [0, 1]
            Discount rate of ``self.mdp`` (Definition 3.4).
        horizon : int or None
            Episode length: ``truncated`` after this many steps (None: never).
        render_mode : None, "ansi", "rgb_array" or "human"
            What ``render()`` gives: text, an RGB frame, or frames streamed to a Rerun viewer
            (see Rendering above).
        state_labels : sequence, optional
            Labels of the states in ``self.mdp`` (default (r, c)).

        Stepping before :meth:`reset` is a RuntimeError, as Gymnasium's ``OrderEnforcing``
        wrapper (applied by ``gym.make``) makes it.
        """
        rows, cols = check_count(rows, "rows"), check_count(cols, "cols")
        if not 0.0 <= slip <= 1.0:
            raise ValueError(f"slip must be a probability in [0, 1], got {slip}")
        if slip_to not in ("adjacent", "perpendicular"):
            raise ValueError(f"slip_to must be 'adjacent' or 'perpendicular', got {slip_to!r}")
        if actions not in ("fixed", "adjacent"):
            raise ValueError(f"actions must be 'fixed' or 'adjacent', got {actions!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        rows, cols = int(rows), int(cols)
        horizon = check_count(horizon, "horizon", 1, allow_none=True)
        S = rows * cols
        self.rows, self.cols, self.horizon, self.render_mode = rows, cols, horizon, render_mode
        self.action_convention = actions
        goals = [(rows - 1, cols - 1)] if goals is None else list(goals)
        if not goals:
            raise ValueError("a grid world needs at least one goal")
        self.goal = _cells(goals, rows, cols, "goals")
        self.pit = _cells(pits, rows, cols, "pits")
        self.wall = _cells(walls, rows, cols, "walls")
        starts = [start] if np.ndim(start) == 1 else list(start)
        start_mask = _cells(starts, rows, cols, "start")
        for name, mask in (("goals", self.goal), ("pits", self.pit)):
            if (mask & self.wall).any():
                raise ValueError(f"{name} and walls overlap")
        if (start_mask & self.wall).any():
            raise ValueError("start is on a wall")

        s = np.arange(S)
        r, c = s // cols, s % cols
        nr, nc = r[:, None] + _DR, c[:, None] + _DC  # [S, 4] neighbour in each direction
        on_grid = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
        nidx = np.where(on_grid, nr * cols + nc, s[:, None])
        valid = on_grid & ~self.wall[nidx]  # [S, d]: moving in direction d is possible
        nidx = np.where(valid, nidx, s[:, None])

        # probs[s, a, d] = probability that action a ends up going in direction d (slot d).
        eye = np.eye(4, dtype=bool)
        if slip_to == "adjacent":
            allowed = ~eye
        else:
            allowed = _VERTICAL[:, None] != _VERTICAL[None, :]
        other = valid[:, None, :] & allowed[None, :, :]  # [S, a, d]
        n_other = other.sum(axis=2, keepdims=True)
        intended = np.where(n_other > 0, 1.0 - slip, 1.0)
        probs = np.where(eye[None], intended, 0.0) + np.where(
            other, slip / np.maximum(n_other, 1), 0.0
        )
        # Blocked intended move: stay put with probability 1 (nidx[s, a] is s itself then).
        blocked = ~valid[:, :, None]  # [S, a, 1]
        probs = np.where(blocked, eye[None].astype(float), probs)
        succ = np.broadcast_to(nidx[:, None, :], (S, 4, 4)).copy()

        goal_r, goal_c = np.divmod(np.flatnonzero(self.goal), cols)
        dist = np.min(np.abs(r[:, None] - goal_r) + np.abs(c[:, None] - goal_c), axis=1)
        rewards = shaping * (dist[:, None, None] - dist[succ]) + step_reward
        rewards = rewards + goal_reward * self.goal[succ]
        rewards = np.where(self.pit[succ], pit_reward, rewards).astype(float)

        terminal = self.goal | self.wall | (self.pit if pits_terminal else False)
        initial = start_mask / start_mask.sum()
        available = np.ones((S, 4), dtype=bool) if actions == "fixed" else valid.copy()
        # The environment's own step table (invalid actions = stay put); the MDP drops them.
        self._succ, self._probs, self._rewards = succ, probs, rewards
        mdp_probs = np.where(available[:, :, None], probs, 0.0)
        labels = [(int(i), int(j)) for i, j in zip(r, c, strict=True)]
        self.mdp = TabularMDP.from_successors(
            succ,
            mdp_probs,
            rewards,
            initial,
            gamma,
            terminal=terminal,
            available=available,
            states=labels if state_labels is None else state_labels,
            actions=list(ACTION_NAMES),
            horizon=horizon,
        )
        self._cum = np.cumsum(probs, axis=2)
        self.observation_space = spaces.Discrete(S)
        self.action_space = spaces.Discrete(4)
        self._P: dict | None = None
        self.s = int(np.flatnonzero(start_mask)[0])
        self.t = 0
        self._needs_reset = True
        self._human = HumanStream(f"gibbs_marl_{type(self).__name__}")

    # ------------------------------------------------------------------ FrozenLake-style table
    def transition_table(self, states: Iterable[int] | None = None) -> dict:
        """``{s: {a: [(prob, next_state, reward, terminated), ...]}}`` for the given states."""
        states = range(self.mdp.n_states) if states is None else states
        term = self.mdp.terminal
        table = {}
        for s in states:
            s = int(s)
            if term[s]:
                table[s] = {a: [(1.0, s, 0.0, True)] for a in range(4)}
                continue
            row = {}
            for a in range(4):
                keep = np.flatnonzero(self._probs[s, a] > 0)
                row[a] = [
                    (
                        float(self._probs[s, a, k]),
                        int(self._succ[s, a, k]),
                        float(self._rewards[s, a, k]),
                        bool(term[self._succ[s, a, k]]),
                    )
                    for k in keep
                ]
            table[s] = row
        return table

    @property
    def P(self) -> dict:
        """FrozenLake-style ``P[s][a] = [(prob, next_state, reward, terminated)]`` (all states)."""
        if self._P is None:
            self._P = self.transition_table()
        return self._P

    # ------------------------------------------------------------------ Gymnasium API
    def _info(self, prob: float) -> dict:
        mask = self.mdp.available[self.s].astype(np.int8)
        return {"prob": prob, "action_mask": mask}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        lam = self.mdp.initial
        self.s = int(self.np_random.choice(lam.size, p=lam))
        self.t = 0
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self.s, self._info(1.0)

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("cannot call step() before reset(): call env.reset() first")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in [0, 4), got {action!r}")
        a = int(action)
        k = int(np.searchsorted(self._cum[self.s, a], self.np_random.random(), side="right"))
        k = min(k, 3)
        while self._probs[self.s, a, k] == 0:  # guard against round-off at the top of cumsum
            k -= 1
        prob = float(self._probs[self.s, a, k])
        reward = float(self._rewards[self.s, a, k])
        self.s = int(self._succ[self.s, a, k])
        self.t += 1
        terminated = bool(self.mdp.terminal[self.s])
        truncated = bool(self.horizon is not None and self.t >= self.horizon and not terminated)
        if self.render_mode == "human":
            self.render()
        return self.s, reward, terminated, truncated, self._info(prob)

    def frame(self) -> np.ndarray:
        """The current state as an ``rgb_array`` frame (see Rendering in the class docstring)."""
        k = cell_pixels(self.rows, self.cols)
        colours = np.empty((self.rows * self.cols, 3), dtype=np.uint8)
        colours[:] = FLOOR
        colours[self.pit], colours[self.goal], colours[self.wall] = PIT, GOAL, WALL
        img = cell_image(colours.reshape(self.rows, self.cols, 3), k, 1 if k >= 8 else 0, LINE)
        r, c = divmod(self.s, self.cols)
        return fill_discs(img, [[(c + 0.5) * k, (r + 0.5) * k]], 0.35 * k, AGENT)

    def render(self):
        if self.render_mode == "rgb_array":
            return self.frame()
        if self.render_mode == "human":
            self._human.show(self.frame(), self.t)
            return None
        if self.render_mode != "ansi":
            return None
        chars = np.full(self.rows * self.cols, ".", dtype="<U1")
        chars[self.pit] = "P"
        chars[self.goal] = "G"
        chars[self.wall] = "#"
        chars[self.s] = "A"
        return "\n".join("".join(row) for row in chars.reshape(self.rows, self.cols)) + "\n"

    def close(self) -> None:
        self._human.close()
