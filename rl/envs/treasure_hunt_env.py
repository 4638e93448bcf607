"""The treasure hunt of Example 3.1 as a Gymnasium environment (``gibbs_marl/TreasureHunt-v0``)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from rl.envs.gridworld import GridWorld
from rl.treasure_hunt import TREASURE_STATES

__all__ = ["TreasureHuntEnv"]


class TreasureHuntEnv(GridWorld):
    """The drunk treasure hunter (Example 3.1): the 2 x 2 case of :class:`GridWorld`.

    ## Description
    Start at (1,1); the diamond at (2,2) ends the episode (``terminated``); the pit at (1,2) costs
    -5 per arrival (or stay) but is not terminal. After ``horizon`` = 10 steps the hunter falls
    asleep (``truncated``). States are the report's (row, column) labels indexed row-major:
    (1,1)=0, (1,2)=1, (2,1)=2, (2,2)=3 (``env.mdp.states``).

    ## Action space
    ``Discrete(4)``: 0 up, 1 down, 2 left, 3 right. ``actions="fixed"``: a move off the grid stays
    put. ``actions="adjacent"``: A(s) is ``info["action_mask"]``; other actions also stay put.

    ## Rewards
    -5 on entering the pit, otherwise |s - (2,2)|_1 - |s' - (2,2)|_1.

    ## Rendering
    As :class:`GridWorld` (``"rgb_array"``: a 128 x 128 frame of 64-pixel cells; ``"human"``:
    streamed to Rerun), except that ``"ansi"`` draws the report's letters.

    ``env.mdp`` equals :func:`rl.treasure_hunt` with the same arguments; ``env.unwrapped.P`` is the
    FrozenLake-style table.

    >>> import gymnasium as gym, rl
    >>> env = gym.make("gibbs_marl/TreasureHunt-v0")
    >>> env.reset(seed=0)
    (0, {'prob': 1.0, 'action_mask': array([1, 1, 1, 1], dtype=int8)})
    >>> env.unwrapped.P[0][0]      # "up" from (1,1) bumps into the edge
    [(1.0, 0, 0.0, False)]
    """

    def __init__(
        self,
        actions: Literal["fixed", "adjacent"] = "fixed",
        slip: float = 0.2,
        horizon: int | None = 10,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(
            2,
            2,
            start=(0, 0),
            goals=[(1, 1)],
            pits=[(0, 1)],
            slip=slip,
            actions=actions,
            pit_reward=-5.0,
            shaping=1.0,
            gamma=1.0,
            horizon=horizon,
            render_mode=render_mode,
            state_labels=list(TREASURE_STATES),
        )
        # In the report's picture the pit is tar and the goal a diamond.
        self._legend = np.array(["H", "P", ".", "D"])

    def render(self):
        """Text with "ansi" (H hunter, P pit, D diamond); frames as :class:`GridWorld` draws them."""
        if self.render_mode != "ansi":
            return super().render()
        chars = np.array([".", "P", ".", "D"], dtype="<U1")
        chars[self.s] = "H"
        return "\n".join("".join(row) for row in chars.reshape(2, 2)) + "\n"
