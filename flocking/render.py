"""Rerun recordings of the flocking task: an episode (the report's Figure 6.2) and the position
alignment energy against distance (Figure 5.2).

Both write an ``.rrd`` file with no viewer and no wall-clock timeline (so equal inputs give equal
files); open one with ``rerun FILE.rrd``.

Episode layout (entity paths under ``/world``, one row per logged step on the ``step`` timeline):

===================== ================ ============================================================
entity                archetype        what
===================== ================ ============================================================
/world/arena          LineStrips2D     the arena's walls (static)
/world/obstacles      Points2D         obstacles, filled discs of their radius (logged on reset)
/world/robots         Points2D         robots, filled discs of their radius; red once collided
/world/target         Points2D         the flocking target p_c (light green, as in Figure 6.2)
/world/lidar/rays     LineStrips2D     each LIDAR ray, from where it starts to its reading
/world/lidar/hits     Points2D         the ray ends (Figure 6.2's "black lines with dots")
/world/actions        Arrows2D         each robot's acceleration, scaled by ``action_scale``
/metrics/<name>       Scalars          per-step metrics (success rate, flocking order, reward ...)
===================== ================ ============================================================

Figure 5.2 is a time-series view whose x axis is the distance: the timeline ``distance_mm`` runs over
d_ij in millimetres (Rerun timelines are integers or times), with series ``/figure_5_2/psi_d``, the
well's floor ``/figure_5_2/minimum`` (= -c_p1) and ``/figure_5_2/mirror`` = psi_d(2 d_r - d), the
curve reflected about d_r: where ``psi_d`` lies above its mirror (d < d_r) Proposition 5.1's
asymmetry shows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from flocking.energies import GibbsCoefficients, position_alignment

if TYPE_CHECKING:
    from flocking.config import FlockingConfig

__all__ = [
    "EpisodeRecorder",
    "energy_curve_recording",
    "record_episode",
    "record_rollout",
    "start_recording",
]

ROBOT_COLOUR = (40, 90, 200)
COLLIDED_COLOUR = (220, 40, 40)
OBSTACLE_COLOUR = (90, 90, 90)
TARGET_COLOUR = (140, 230, 120)
LIDAR_COLOUR = (150, 150, 150)  # Figure 6.2 draws black on white; grey reads on either theme
ACTION_COLOUR = (60, 140, 255)


def start_recording(
    app_id: str, path: str | Path, blueprint: rrb.Blueprint | None = None
) -> rr.RecordingStream:
    """A recording written to ``path``: no viewer, no wall clock, no tick timeline.

    The recording id is the app id, so the same inputs write the same file. The book's chapter
    scripts record through this helper too.
    """
    rec = rr.RecordingStream(app_id, recording_id=app_id)
    rec.save(str(path), default_blueprint=blueprint)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    return rec


# --------------------------------------------------------------------------------------------------
# Figure 5.2


def energy_curve_recording(
    path: str | Path,
    coefficients: GibbsCoefficients | None = None,
    *,
    d_max: float | None = None,
) -> Path:
    """Write Figure 5.2, psi_d against d_ij, to ``path``; returns the path.

    ``coefficients`` default to the figure's own ``d_r = 0.6, c_p1 = 0.03, c_p2 = 1`` (which are also
    ``GibbsCoefficients()``'s). The curve is sampled every millimetre on ``[0, d_max]``, ``d_max``
    defaulting to ``5 d_r`` (3 m, the figure's range).
    """
    k = GibbsCoefficients(d_r=0.6, c_p1=0.03, c_p2=1.0) if coefficients is None else coefficients
    d_max = 5 * k.d_r if d_max is None else float(d_max)
    if not (math.isfinite(d_max) and d_max > 0):
        raise ValueError(f"d_max must be positive and finite, got {d_max!r}")
    mm = np.arange(0, int(round(d_max * 1000)) + 1)
    d = torch.from_numpy(mm / 1000.0)
    psi = position_alignment(d, k).numpy()
    inner = mm <= int(round(2 * k.d_r * 1000))  # where the mirror 2 d_r - d is a distance >= 0
    mirror = position_alignment(2 * k.d_r - d[inner], k).numpy()

    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            rrb.TimeSeriesView(
                origin="/figure_5_2",
                name="Figure 5.2: psi_d against d_ij (mm)",
                axis_x=rrb.TimeAxis(
                    view_range=rrb.TimeRange(
                        start=rrb.TimeRangeBoundary.absolute(seq=0),
                        end=rrb.TimeRangeBoundary.absolute(seq=int(mm[-1])),
                    )
                ),
            ),
            rrb.TextDocumentView(origin="/notes", name="parameters"),
            column_shares=[3, 1],
        ),
        rrb.TimePanel(state="collapsed"),
    )
    rec = start_recording("gibbs_marl_figure_5_2", path, blueprint)
    styles = {
        "psi_d": ((30, 90, 200), f"psi_d (d_r={k.d_r}, c_p1={k.c_p1}, c_p2={k.c_p2})"),
        "minimum": ((150, 150, 150), "-c_p1 (Prop 5.1)"),
        "mirror": ((230, 120, 30), "psi_d(2 d_r - d): mirror about d_r"),
    }
    for name, (colour, label) in styles.items():
        rec.log(f"figure_5_2/{name}", rr.SeriesLines(colors=colour, names=label), static=True)
    rec.send_columns(
        "figure_5_2/psi_d",
        indexes=[rr.TimeColumn("distance_mm", sequence=mm)],
        columns=rr.Scalars.columns(scalars=psi),
    )
    rec.send_columns(
        "figure_5_2/minimum",
        indexes=[rr.TimeColumn("distance_mm", sequence=mm[[0, -1]])],
        columns=rr.Scalars.columns(scalars=np.full(2, -k.c_p1)),
    )
    rec.send_columns(
        "figure_5_2/mirror",
        indexes=[rr.TimeColumn("distance_mm", sequence=mm[inner])],
        columns=rr.Scalars.columns(scalars=mirror),
    )
    at_zero = float(psi[0])
    rec.log(
        "notes",
        rr.TextDocument(
            "\n".join(
                [
                    "# Figure 5.2: position alignment energy",
                    "",
                    "psi_d = c_p1 [1 - exp(-c_p2 (d_ij - d_r))]^2 - c_p1",
                    "",
                    f"d_r = {k.d_r}, c_p1 = {k.c_p1}, c_p2 = {k.c_p2}",
                    "",
                    f"minimum -c_p1 = {-k.c_p1} at d_ij = d_r (Proposition 5.1, parts 1-2);",
                    "for 0 < eps < d_r, psi_d(d_r - eps) > psi_d(d_r + eps) (part 3): the curve",
                    "lies above its mirror left of d_r.",
                    "",
                    f"psi_d(0) = {at_zero:.5f}; psi_d -> 0 as d -> infinity. "
                    + (
                        "Since c_p2 d_r < ln 2, the inner wall is lower than the outer plateau."
                        if at_zero < 0
                        else "Since c_p2 d_r >= ln 2, the inner wall tops the outer plateau."
                    ),
                ]
            ),
            media_type=rr.MediaType.MARKDOWN,
        ),
        static=True,
    )
    rec.flush()
    rec.disconnect()
    return Path(path)


# --------------------------------------------------------------------------------------------------
# episodes (Figure 6.2)


def _numpy(x: object, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """``x`` as a float64 array of ``shape`` (None: any length), with a clear error otherwise."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != len(shape) or any(
        s is not None and s != n for s, n in zip(shape, a.shape, strict=True)
    ):
        want = tuple("n" if s is None else s for s in shape)
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return a


class EpisodeRecorder:
    """Log one environment's episode, step by step, to a Rerun file (the report's Figure 6.2).

    Args:
        path: where the ``.rrd`` goes.
        config: the scenario (radii, arena, LIDAR rays and range, where rays start).
        action_scale: metres of arrow per unit of acceleration (0.1: the bound 3 draws 0.3 m).
        ray_angles: the LIDAR's ray angles; default ``2 pi k / l`` as in ``flocking.energies``.
        app_id: the recording's application (and recording) id.

    Use as a context manager, or call :meth:`close`. Per step call :meth:`log_step` with one
    environment's arrays (``[N, 2]`` positions and actions, ``[N, l]`` LIDAR, ``[2]`` target), and
    :meth:`log_obstacles` whenever the obstacles change (at the first step and after a reset).
    """

    def __init__(
        self,
        path: str | Path,
        config: FlockingConfig,
        *,
        action_scale: float = 0.1,
        ray_angles: np.ndarray | None = None,
        app_id: str = "gibbs_marl_episode",
    ) -> None:
        self.path = Path(path)
        self.config = config
        self.action_scale = float(action_scale)
        n = config.lidar_rays
        angles = (
            2 * np.pi * np.arange(n) / n if ray_angles is None else np.asarray(ray_angles, float)
        )
        if angles.shape != (n,):
            raise ValueError(f"ray_angles must have shape ({n},), got {angles.shape}")
        self._directions = np.stack([np.cos(angles), np.sin(angles)], -1)  # [l, 2]
        self._ray_start = config.agent_radius if config.lidar_from_surface else 0.0
        L = config.arena_half_size
        blueprint = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    origin="/world",
                    name="flock",
                    visual_bounds=rrb.VisualBounds2D(x_range=[-L, L], y_range=[-L, L]),
                ),
                rrb.TimeSeriesView(origin="/metrics", name="metrics"),
                column_shares=[2, 1],
            ),
            rrb.TimePanel(state="collapsed"),
        )
        self._rec = start_recording(app_id, self.path, blueprint)
        corners = [[-L, -L], [L, -L], [L, L], [-L, L], [-L, -L]]
        self._rec.log(
            "world/arena", rr.LineStrips2D([corners], colors=(150, 150, 150)), static=True
        )
        self._metric_names: set[str] = set()
        self._closed = False

    def log_obstacles(self, obstacles: object, step: int = 0) -> None:
        """Log the obstacle centres ``[O, 2]`` as discs of the obstacle radius, from ``step`` on."""
        o = _numpy(obstacles, "obstacles", (None, 2))
        self._rec.set_time("step", sequence=int(step))
        self._rec.log(
            "world/obstacles",
            rr.Points2D(o, radii=self.config.obstacle_radius, colors=OBSTACLE_COLOUR),
        )

    def log_step(
        self,
        step: int,
        positions: object,
        target_position: object,
        *,
        actions: object | None = None,
        lidar: object | None = None,
        collided: object | None = None,
        metrics: Mapping[str, float] | None = None,
    ) -> None:
        """Log the state after step ``step`` of one environment.

        ``positions [N, 2]``, ``target_position [2]``; optional ``actions [N, 2]`` (accelerations),
        ``lidar [N, l]`` (readings), ``collided [N]`` (bool: colours those robots red) and
        ``metrics`` (name -> number, each a time series under ``/metrics``).
        """
        if self._closed:
            raise ValueError("the recording is closed")
        n = self.config.n_agents
        p = _numpy(positions, "positions", (n, 2))
        rec = self._rec
        rec.set_time("step", sequence=int(step))
        colours = np.tile(np.array(ROBOT_COLOUR, np.uint8), (n, 1))
        if collided is not None:
            hit = _numpy(collided, "collided", (n,)).astype(bool)
            colours[hit] = COLLIDED_COLOUR
        rec.log(
            "world/robots",
            rr.Points2D(p, radii=self.config.agent_radius, colors=colours),
        )
        c = _numpy(target_position, "target_position", (2,))
        rec.log("world/target", rr.Points2D(c[None], radii=0.08, colors=TARGET_COLOUR))
        if lidar is not None:
            readings = _numpy(lidar, "lidar", (n, self.config.lidar_rays))
            start = p[:, None, :] + self._ray_start * self._directions[None]
            end = start + readings[..., None] * self._directions[None]
            strips = np.stack([start, end], 2).reshape(-1, 2, 2)
            rec.log("world/lidar/rays", rr.LineStrips2D(strips, colors=LIDAR_COLOUR, radii=0.004))
            rec.log(
                "world/lidar/hits", rr.Points2D(end.reshape(-1, 2), radii=0.01, colors=LIDAR_COLOUR)
            )
        if actions is not None:
            a = _numpy(actions, "actions", (n, 2))
            rec.log(
                "world/actions",
                rr.Arrows2D(origins=p, vectors=a * self.action_scale, colors=ACTION_COLOUR),
            )
        for name, value in (metrics or {}).items():
            if name not in self._metric_names:
                rec.log(f"metrics/{name}", rr.SeriesLines(names=name), static=True)
                self._metric_names.add(name)
            rec.log(f"metrics/{name}", rr.Scalars(float(value)))

    def close(self) -> Path:
        """Flush and close the file; returns its path."""
        if not self._closed:
            self._rec.flush()
            self._rec.disconnect()
            self._closed = True
        return self.path

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def record_episode(
    path: str | Path,
    actor: object,
    config: FlockingConfig | None = None,
    *,
    steps: int = 200,
    seed: int | None = None,
    env_index: int = 0,
) -> Path:
    """Record one environment of an evaluation episode of ``actor`` (Figure 6.2's view).

    ``actor`` is a ``flocking.evaluation`` actor (a classical controller in ``ControllerActor``, a
    learned policy in ``PolicyActor``); the episode is the one ``flocking.evaluation.rollout`` runs
    with the same ``seed`` (default ``EVALUATION_SEED``). Defaults: the figure's 30 robots and 50
    obstacles. Metrics per step: ``success_rate`` (robots not yet collided), ``flocking_order``
    (Definition 6.2 at that step) and ``mean_reward``.
    """
    from flocking.config import FlockingConfig
    from flocking.evaluation import EVALUATION_SEED, rollout
    from flocking.metrics import flocking_order

    config = FlockingConfig(n_agents=30, n_obstacles=50) if config is None else config
    seed = EVALUATION_SEED if seed is None else seed
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an int >= 1, got {steps!r}")
    e = env_index
    collided = torch.zeros(config.n_agents, dtype=torch.bool)
    with EpisodeRecorder(path, config) as rec:

        def lidar_of(obs: object) -> torch.Tensor:
            return obs["lidar"][e] if isinstance(obs, dict) else obs[e, :, 6:]  # type: ignore[index]

        def on_step(
            t: int, env: object, obs: object, actions: object, rewards: torch.Tensor, info: dict
        ) -> None:
            if t == 0:
                rec.log_obstacles(env.world.obstacles[e])  # type: ignore[attr-defined]
                rec.log_step(
                    0, info["positions"][e], info["target_position"][e], lidar=lidar_of(obs)
                )
                return
            collided.logical_or_(info["collisions"][e].cpu())
            order = flocking_order(info["velocities"][e : e + 1], info["neighbours"][e : e + 1])
            rec.log_step(
                t,
                info["positions"][e],
                info["target_position"][e],
                actions=info["accelerations"][e],
                lidar=lidar_of(obs),
                collided=collided,
                metrics={
                    "success_rate": 1.0 - collided.float().mean().item(),
                    "flocking_order": float(order.nan_to_num(0.0)),
                    "mean_reward": float(rewards[e].mean()),
                },
            )

        rollout(actor, config, env_index + 1, steps=steps, seed=seed, on_step=on_step)  # type: ignore[arg-type]
    return Path(path)


def record_rollout(
    path: str | Path,
    controller: object,
    config: FlockingConfig | None = None,
    *,
    steps: int = 200,
    seed: int | None = None,
    env_index: int = 0,
) -> Path:
    """`record_episode` of a classical ``flocking.controllers.Controller`` (state -> accelerations).

    The simple scheme's environment is used, so the LIDAR drawn sees robots and obstacles, as in
    Figure 6.2.
    """
    from flocking.evaluation import ControllerActor

    return record_episode(
        path,
        ControllerActor(controller),
        config,
        steps=steps,
        seed=seed,
        env_index=env_index,  # type: ignore[arg-type]
    )


def main() -> None:
    """``python -m flocking.render``: write runs/figure_5_2.rrd and runs/figure_6_2.rrd (Olfati-Saber,
    30 robots, 50 obstacles, 300 steps); open them with ``rerun FILE.rrd``."""
    from flocking.config import FlockingConfig
    from flocking.controllers import OlfatiSaber

    runs = Path("runs")
    runs.mkdir(exist_ok=True)
    print(energy_curve_recording(runs / "figure_5_2.rrd"))
    config = FlockingConfig(n_agents=30, n_obstacles=50)
    print(
        record_rollout(runs / "figure_6_2.rrd", OlfatiSaber.from_config(config), config, steps=300)
    )


if __name__ == "__main__":
    main()
