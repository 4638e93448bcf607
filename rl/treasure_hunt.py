"""The drunk treasure hunter: Example 3.1 of the report as a TabularMDP (Figure 3.2).

A 2 x 2 grid, states (row, column) in {1, 2}^2 indexed row-major::

    (1,1)=0 start | (1,2)=1 pit
    (2,1)=2       | (2,2)=3 diamond (terminal)

Actions, always in this order: up, down, left, right ("down" increases the row).

* ``actions="adjacent"``: A(s) holds the two moves that stay on the grid, e.g.
  A((1,1)) = {down, right}. T(s'|s,a) = 0.8 if moving in direction a leads to s', 0.2 if s' is the
  other cell adjacent to s, 0 otherwise.
* ``actions="fixed"``: all four actions everywhere; a move off the grid leaves the hunter where he is
  (T(s|s,a) = 1), otherwise T is as above.

With ``slip`` = 0.2 the numbers are the report's; ``slip`` is the probability of stumbling into
the other adjacent cell. Rewards (the same for both action conventions)::

    R(s', a, s) = -5                               if s' = (1,2) (the pit)
                = |s - (2,2)|_1 - |s' - (2,2)|_1   otherwise

The pit is not terminal; the episode ends at the diamond or after ``horizon`` = 10 steps.
gamma defaults to 1 (Example 3.2); only policy evaluation with a policy that reaches the diamond is
defined then.

The code follows the report's case analysis state by state (four states: clarity over speed);
:class:`rl.envs.GridWorld` builds the same MDP vectorised, and a test checks they agree.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from rl._checks import check_probability
from rl.mdp import TabularMDP

__all__ = ["treasure_hunt", "l1_distance", "TREASURE_STATES", "MOVES", "ACTIONS", "DIAMOND"]

TREASURE_STATES = [(1, 1), (1, 2), (2, 1), (2, 2)]
ACTIONS = ["up", "down", "left", "right"]
MOVES = {"up": (-1, 0), "down": (1, 0), "left": (0, -1), "right": (0, 1)}
START, PIT, DIAMOND = (1, 1), (1, 2), (2, 2)


def l1_distance(x: tuple[int, int], y: tuple[int, int]) -> int:
    """||x - y||_1 = |x_1 - y_1| + |x_2 - y_2|, the distance in the rewards of Example 3.1.

    >>> l1_distance((1, 1), DIAMOND) - l1_distance((2, 1), DIAMOND)   # R((2,1), down, (1,1))
    1
    """
    return abs(x[0] - y[0]) + abs(x[1] - y[1])


def treasure_hunt(
    slip: float = 0.2,
    actions: Literal["fixed", "adjacent"] = "fixed",
    horizon: int | None = 10,
    gamma: float = 1.0,
) -> TabularMDP:
    """Example 3.1 as a :class:`~rl.mdp.TabularMDP` (see the module docstring for the layout).

    >>> mdp = treasure_hunt()
    >>> s, a, s2 = mdp.state_index((1, 1)), mdp.action_index("down"), mdp.state_index((2, 1))
    >>> mdp.rewards[s, a, s2]                     # R((2,1), down, (1,1)) = 1
    np.float64(1.0)
    >>> mdp.transitions[s, a]                     # 0.8 down, 0.2 into the pit
    array([0. , 0.2, 0.8, 0. ])
    >>> mdp.transitions[s, mdp.action_index("up")]  # off the grid: stay put
    array([1., 0., 0., 0.])
    >>> adj = treasure_hunt(actions="adjacent")
    >>> [[adj.actions[a] for a in np.flatnonzero(adj.available[s])] for s in range(4)]
    [['down', 'right'], ['down', 'left'], ['up', 'right'], ['up', 'left']]
    """
    slip = check_probability(slip, "slip")
    if actions not in ("fixed", "adjacent"):
        raise ValueError(f"actions must be 'fixed' or 'adjacent', got {actions!r}")
    S, A = len(TREASURE_STATES), len(ACTIONS)
    T = np.zeros((S, A, S))
    R = np.zeros((S, A, S))
    available = np.zeros((S, A), dtype=bool)
    for i, s in enumerate(TREASURE_STATES):
        adjacent = [t for t in TREASURE_STATES if l1_distance(s, t) == 1]
        for j, a in enumerate(ACTIONS):
            target = (s[0] + MOVES[a][0], s[1] + MOVES[a][1])
            on_grid = target in TREASURE_STATES
            available[i, j] = on_grid or actions == "fixed"
            if not on_grid:
                if actions == "fixed":
                    T[i, j, i] = 1.0  # off the grid: he stays where he is
                continue
            (other,) = [t for t in adjacent if t != target]  # the other adjacent cell
            T[i, j, TREASURE_STATES.index(target)] = 1.0 - slip
            T[i, j, TREASURE_STATES.index(other)] += slip
        for k, s2 in enumerate(TREASURE_STATES):
            R[i, :, k] = -5.0 if s2 == PIT else l1_distance(s, DIAMOND) - l1_distance(s2, DIAMOND)
    initial = np.array([float(s == START) for s in TREASURE_STATES])
    terminal = np.array([s == DIAMOND for s in TREASURE_STATES])
    return TabularMDP(
        T,
        R,
        initial,
        gamma,
        terminal=terminal,
        available=available,
        states=list(TREASURE_STATES),
        actions=list(ACTIONS),
        horizon=horizon,
    )
