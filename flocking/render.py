"""Rerun recordings of the flocking task: an episode (the report's Figure 6.2) and the position
alignment energy against distance (Figure 5.2).

Both write an ``.rrd`` file with no viewer and no wall-clock timeline (so equal inputs give equal
files); open one with ``rerun FILE.rrd``.

Episode layout (entity paths under ``/world``, one row per logged step on the ``step`` timeline):

======================== ================ =========================================================
entity                   archetype        what
======================== ================ =========================================================
/world                   Transform3D      with ``follow``: -(the flock's centre), the view's camera
/world/arena             LineStrips2D     the arena's walls (static)
/world/obstacles         Points2D         obstacles, filled discs of their radius (logged on reset)
/world/robots            Points2D         robots, filled discs of their radius; red once collided
/world/target            Points2D         the flocking target p_c (light green, as in Figure 6.2)
/world/lidar/rays        LineStrips2D     the LIDAR rays that hit something (reading < range)
/world/lidar/hits        Points2D         their ends (Figure 6.2's "black lines with dots")
/world/actions           Arrows2D         each robot's acceleration, scaled by ``action_scale``
/legend/panel, /key      Image, Points2D  the key to the markers, on an opaque panel (static)
/metrics/<name>/...      a Plot           per-step metrics, each a titled static plot (at close)
/metrics/<name>/now      Points2D         the current step's value on that plot
/description             TextDocument     which report figure it is, what it shows
======================== ================ =========================================================

Figure 5.2 is a static :class:`Plot` in a 2D view (Rerun's time-series views plot against the one
active timeline and title no axis): ``/figure_5_2/series/psi_d`` over d_ij in metres, its floor
``/figure_5_2/series/minimum`` (= -c_p1) and ``/figure_5_2/series/mirror`` = psi_d(2 d_r - d), the
curve reflected about d_r: where ``psi_d`` lies above its mirror (d < d_r) Proposition 5.1's
asymmetry shows.

Every recording of the project follows one look (:func:`figure_blueprint`): the figure's views beside
a text panel (``/description``: which report figure it is and what it shows), opening on the
timeline its views need, with each series in its one colour from :data:`PALETTE`.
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

ROBOT_COLOUR = (70, 140, 230)
COLLIDED_COLOUR = (230, 50, 50)
OBSTACLE_COLOUR = (120, 120, 120)
TARGET_COLOUR = (140, 230, 120)
LIDAR_COLOUR = (200, 200, 200, 110)  # Figure 6.2 draws black on white; faint light grey on black
ACTION_COLOUR = (255, 200, 60)  # Figure 6.2's "long lines": a warm colour, apart from the robots'

# Figure 6.2's markers, for the legend drawn beside the flock: (label, colour)
EPISODE_LEGEND = (
    ("robot", ROBOT_COLOUR),
    ("robot that has collided", COLLIDED_COLOUR),
    ("obstacle", OBSTACLE_COLOUR),
    ("target p_c", TARGET_COLOUR),
    ("action (acceleration)", ACTION_COLOUR),
    ("LIDAR ray that hits", LIDAR_COLOUR[:3]),
)
# the per-step metrics record_episode logs: name -> (axis title, y range or None for the data's)
EPISODE_METRICS = {
    "collided": ("robots that have collided so far", None),
    "flocking_order": ("flocking order Phi_order (Def. 6.2)", (-1.0, 1.0)),
    "mean_reward": ("mean reward per robot this step", None),
}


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
# one look for every recording: a palette, static line plots with titled axes, a description panel

# A series keeps its colour in every panel and every recording: look it up with `series_colour`.
# The first seven are Okabe and Ito's colour-blind-safe palette (brightened blue), then grey.
PALETTE = (
    (230, 159, 0),  # orange
    (86, 180, 233),  # sky blue
    (0, 158, 115),  # bluish green
    (240, 228, 66),  # yellow
    (70, 140, 230),  # blue
    (213, 94, 0),  # vermillion
    (204, 121, 167),  # reddish purple
    (170, 170, 170),  # grey
)
AXIS_COLOUR = (200, 200, 200)
GRID_COLOUR = (70, 70, 70)


def series_colour(index: int) -> tuple[int, int, int]:
    """The ``index``-th colour of :data:`PALETTE` (wrapping round), for the ``index``-th series."""
    if not isinstance(index, int) or index < 0:
        raise ValueError(f"series index must be an int >= 0, got {index!r}")
    return PALETTE[index % len(PALETTE)]


def nice_ticks(lo: float, hi: float, n: int = 6) -> np.ndarray:
    """About ``n`` round tick values (steps of 1, 2 or 5 times a power of ten) within [lo, hi].

    >>> nice_ticks(0.0, 3.0).tolist()
    [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    >>> nice_ticks(-0.031, 0.0).tolist()
    [-0.03, -0.02, -0.01, 0.0]
    """
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ValueError(f"tick range must be finite with hi > lo, got [{lo!r}, {hi!r}]")
    raw = (hi - lo) / max(n, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return np.round(np.arange(first, last + 1) * step, 12) + 0.0  # + 0.0: no -0 tick


def _tick_text(value: float) -> str:
    return f"{value:.6g}"


class Plot:
    """A static line plot drawn in a 2D view, with titled axes, ticks and a legend beside the data.

    Rerun 0.41's time-series views plot against the viewer's one active timeline (so a panel on
    another timeline shows nothing) and give axes no titles; a ``Plot`` is always visible, on any
    timeline, and reads like a figure. Data ``(x, y)`` is drawn at ``(X, Y) = (sx (x - x0),
    -sy (y - y0))`` (the 2D view's y axis points down) in a ``width x height`` box; the legend
    stands to the right of the box, never over the data.

    >>> p = Plot("p", x_range=(0, 3), y_range=(-0.03, 0), x_label="d (m)", y_label="psi")
    >>> p.to_view([0.6], [-0.03]).tolist()
    [[0.8, 0.0]]
    >>> p.from_view(p.to_view([0.6], [-0.03])).round(12).tolist()
    [[0.6, -0.03]]
    """

    def __init__(
        self,
        path: str,
        *,
        x_range: tuple[float, float],
        y_range: tuple[float, float],
        x_label: str,
        y_label: str,
        width: float = 4.0,
        height: float = 2.5,
        legend_width: float = 1.6,
        x_ticks: np.ndarray | None = None,
        y_ticks: np.ndarray | None = None,
        offset: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        (x0, x1), (y0, y1) = map(float, x_range), map(float, y_range)
        for name, lo, hi in (("x_range", x0, x1), ("y_range", y0, y1)):
            if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
                raise ValueError(f"{name} must be finite with hi > lo, got ({lo!r}, {hi!r})")
        self.path = path.strip("/")
        self.x_range, self.y_range = (x0, x1), (y0, y1)
        self.x_label, self.y_label = x_label, y_label
        self.width, self.height, self.legend_width = float(width), float(height), legend_width
        self.x_ticks = nice_ticks(x0, x1) if x_ticks is None else np.asarray(x_ticks, float)
        self.y_ticks = nice_ticks(y0, y1) if y_ticks is None else np.asarray(y_ticks, float)
        self.offset = np.array(offset, dtype=np.float64)  # where the box's bottom-left corner is
        self._legend: list[tuple[str, tuple[int, ...]]] = []

    def to_view(self, x: object, y: object) -> np.ndarray:
        """Data coordinates -> view coordinates, ``[n, 2]``."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        sx = self.width / (x1 - x0)
        sy = self.height / (y1 - y0)
        return np.stack([sx * (x - x0), -sy * (y - y0)], axis=-1) + self.offset

    def from_view(self, xy: object) -> np.ndarray:
        """View coordinates ``[n, 2]`` -> data coordinates (the inverse of :meth:`to_view`)."""
        xy = np.asarray(xy, np.float64) - self.offset
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        x = xy[..., 0] * (x1 - x0) / self.width + x0
        y = -xy[..., 1] * (y1 - y0) / self.height + y0
        return np.stack([x, y], axis=-1)

    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, x1, y0, y1)`` in the view: the box, its tick labels and titles, and the legend."""
        (ox, oy) = map(float, self.offset)
        return (ox - 0.75, ox + self.width + self.legend_width, oy - self.height - 0.45, oy + 0.55)

    def bounds(self) -> rrb.VisualBounds2D:
        """The view's visual bounds: this plot's :meth:`extent`."""
        return plots_bounds([self])

    def log_axes(self, rec: rr.RecordingStream) -> None:
        """The frame, grid lines, tick labels and the two axis titles (static)."""
        w, h = self.width, self.height
        o = self.offset
        xt = self.to_view(self.x_ticks, np.full(len(self.x_ticks), self.y_range[0]))[:, 0] - o[0]
        yt = self.to_view(np.full(len(self.y_ticks), self.x_range[0]), self.y_ticks)[:, 1] - o[1]
        grid = [[[x, 0.0], [x, -h]] for x in xt] + [[[0.0, y], [w, y]] for y in yt]
        grid = [np.array(g) + o for g in grid]
        rec.log(
            f"{self.path}/axes/grid",
            rr.LineStrips2D(grid, colors=GRID_COLOUR, radii=rr.Radius.ui_points(0.5)),
            static=True,
        )
        frame = np.array([[0.0, -h], [0.0, 0.0], [w, 0.0]]) + o
        rec.log(
            f"{self.path}/axes/frame",
            rr.LineStrips2D([frame], colors=AXIS_COLOUR, radii=rr.Radius.ui_points(1.0)),
            static=True,
        )
        # a label is drawn centred under its point: x ticks just under the axis, y ticks left of it
        rec.log(
            f"{self.path}/axes/x_ticks",
            rr.Points2D(
                np.stack([xt, np.full(len(xt), 0.02)], 1) + o,
                radii=0.0,
                colors=AXIS_COLOUR,
                labels=[_tick_text(v) for v in self.x_ticks],
                show_labels=True,
            ),
            static=True,
        )
        rec.log(
            f"{self.path}/axes/y_ticks",
            rr.Points2D(
                np.stack([np.full(len(yt), -0.25), yt - 0.06], 1) + o,
                radii=0.0,
                colors=AXIS_COLOUR,
                labels=[_tick_text(v) for v in self.y_ticks],
                show_labels=True,
            ),
            static=True,
        )
        rec.log(
            f"{self.path}/axes/titles",
            rr.Points2D(
                np.array([[w / 2, 0.25], [w / 2, -h - 0.3]]) + o,
                radii=0.0,
                colors=AXIS_COLOUR,
                labels=[self.x_label, self.y_label],
                show_labels=True,
            ),
            static=True,
        )

    def log_line(
        self,
        rec: rr.RecordingStream,
        name: str,
        x: object,
        y: object,
        colour: tuple[int, ...],
        label: str,
        *,
        width: float = 1.5,
    ) -> None:
        """One series as a static line strip under ``<path>/series/<name>``, and its legend entry.

        NaN points are dropped (a training curve before the first finished episode)."""
        xy = self.to_view(x, y)
        xy = xy[np.isfinite(xy).all(axis=1)]
        rec.log(
            f"{self.path}/series/{name}",
            rr.LineStrips2D([xy], colors=colour, radii=rr.Radius.ui_points(width)),
            static=True,
        )
        self._legend.append((label, tuple(colour)))

    def log_legend(self, rec: rr.RecordingStream) -> None:
        """The legend: one coloured dot and label per series, stacked right of the box (static)."""
        if not self._legend:
            return
        x = self.width + self.legend_width / 2
        y = -self.height + 0.05 + 0.42 * np.arange(len(self._legend))
        rec.log(
            f"{self.path}/legend",
            rr.Points2D(
                np.stack([np.full(len(y), x), y], 1) + self.offset,
                radii=rr.Radius.ui_points(4.0),
                colors=[c for _, c in self._legend],
                labels=[label for label, _ in self._legend],
                show_labels=True,
            ),
            static=True,
        )


def plots_bounds(plots: list[Plot]) -> rrb.VisualBounds2D:
    """Visual bounds holding every plot of a view (several plots side by side or stacked)."""
    if not plots:
        raise ValueError("plots_bounds needs at least one plot")
    x0, x1, y0, y1 = zip(*(p.extent() for p in plots), strict=True)
    return rrb.VisualBounds2D(x_range=[min(x0), max(x1)], y_range=[min(y0), max(y1)])


def log_description(rec: rr.RecordingStream, markdown: str, path: str = "description") -> None:
    """The recording's text panel (static markdown): which report figure it is, what it shows."""
    rec.log(path, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def figure_blueprint(
    main: rrb.Container | rrb.View,
    *,
    timeline: str | None = None,
    description: str = "/description",
    text_share: float = 1.0,
    main_share: float = 3.0,
) -> rrb.Blueprint:
    """The blueprint every recording uses: the figure's views beside its description panel,
    the blueprint and selection panels collapsed, the time panel on ``timeline`` (collapsed), or
    hidden when everything is static (``timeline=None``)."""
    return rrb.Blueprint(
        rrb.Horizontal(
            main,
            rrb.TextDocumentView(origin=description, name="about this figure"),
            column_shares=[main_share, text_share],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        # static-only recordings need no time panel; the others open on their one timeline
        rrb.TimePanel(state="hidden")
        if timeline is None
        else rrb.TimePanel(state="collapsed", timeline=timeline),
    )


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
    d = mm / 1000.0
    psi = position_alignment(torch.from_numpy(d), k).numpy()
    inner = mm <= int(round(2 * k.d_r * 1000))  # where the mirror 2 d_r - d is a distance >= 0
    mirror = position_alignment(torch.from_numpy(2 * k.d_r - d[inner]), k).numpy()
    lo, hi = float(min(psi.min(), mirror.min())), float(max(psi.max(), mirror.max()))
    pad = 0.06 * (hi - lo)
    plot = energy_curve_plot(k, d_max, (lo - pad, hi + pad))

    blueprint = figure_blueprint(
        rrb.Spatial2DView(
            origin="/figure_5_2", name="Figure 5.2: psi_d against d_ij", visual_bounds=plot.bounds()
        ),
        main_share=2.6,
    )
    rec = start_recording("gibbs_marl_figure_5_2", path, blueprint)
    plot.log_axes(rec)
    plot.log_line(rec, "psi_d", d, psi, series_colour(0), "psi_d(d_ij)")
    plot.log_line(
        rec, "mirror", d[inner], mirror, series_colour(1), "psi_d(2 d_r - d_ij), mirrored"
    )
    plot.log_line(rec, "minimum", d[[0, -1]], [-k.c_p1] * 2, PALETTE[-1], "-c_p1", width=0.75)
    plot.log_legend(rec)
    # d_r: a dashed marker up the plot, and the minimum itself labelled beside the curve
    top = plot.y_range[1]
    rec.log(
        "figure_5_2/d_r",
        rr.LineStrips2D(
            [plot.to_view([k.d_r, k.d_r], [lo, top])],
            colors=PALETTE[-1],
            radii=rr.Radius.ui_points(0.75),
        ),
        static=True,
    )
    rec.log(
        "figure_5_2/minimum_point",
        rr.Points2D(
            plot.to_view([k.d_r], [-k.c_p1]),
            radii=rr.Radius.ui_points(4.0),
            colors=series_colour(0),
        ),
        static=True,
    )
    rec.log(
        "figure_5_2/d_r_label",
        rr.Points2D(
            plot.to_view([k.d_r], [top]) - [0.0, 0.12],
            radii=0.0,
            colors=AXIS_COLOUR,
            labels=[f"d_r = {k.d_r:g} m: minimum -c_p1 = {-k.c_p1:g}"],
            show_labels=True,
        ),
        static=True,
    )
    at_zero = float(psi[0])
    log_description(
        rec,
        "\n".join(
            [
                "# Figure 5.2: the position alignment energy",
                "",
                "The report's Figure 5.2 (Section 5.2.1): the Morse-like energy of a pair of robots "
                "against their distance,",
                "",
                "psi_d = c_p1 [1 - exp(-c_p2 (d_ij - d_r))]^2 - c_p1,",
                "",
                f"with the figure's d_r = {k.d_r:g} m, c_p1 = {k.c_p1:g}, c_p2 = {k.c_p2:g}.",
                "",
                f"- **Minimum** -c_p1 = {-k.c_p1:g} at d_ij = d_r (Proposition 5.1, parts 1-2).",
                "- **Asymmetry** (part 3): for 0 < eps < d_r, psi_d(d_r - eps) > psi_d(d_r + eps): "
                "left of d_r the curve lies above its mirror image about d_r (second series).",
                f"- psi_d(0) = {at_zero:.5f}; psi_d -> 0 as d_ij -> infinity. "
                + (
                    "Since c_p2 d_r < ln 2, the wall at contact is *lower* than the far plateau: "
                    "this energy alone does not keep robots apart (psi_v does)."
                    if at_zero < 0
                    else "Since c_p2 d_r >= ln 2, the wall at contact tops the far plateau."
                ),
                "",
                "x: distance d_ij between two robots in metres; y: psi_d (dimensionless energy).",
            ]
        ),
    )
    rec.flush()
    rec.disconnect()
    return Path(path)


def energy_curve_plot(k: GibbsCoefficients, d_max: float, y_range: tuple[float, float]) -> Plot:
    """The axes of Figure 5.2 (the recording's entity ``/figure_5_2``): d_ij in metres, psi_d."""
    return Plot(
        "figure_5_2",
        x_range=(0.0, d_max),
        y_range=y_range,
        x_label="distance between two robots d_ij (m)",
        y_label="psi_d (energy)",
        legend_width=1.9,
    )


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
        follow: half-width in metres of a view that follows the flock's centre (as Figure 6.2,
            "most obstacles off-screen"); None shows the whole arena.
        description: the markdown of the text panel (default: what Figure 6.2 shows).

    Use as a context manager, or call :meth:`close`. Per step call :meth:`log_step` with one
    environment's arrays (``[N, 2]`` positions and actions, ``[N, l]`` LIDAR, ``[2]`` target), and
    :meth:`log_obstacles` whenever the obstacles change (at the first step and after a reset).
    Metrics are kept until :meth:`close`, which draws each in its own titled plot
    (``/metrics/<name>``), with a marker at the current step.
    """

    def __init__(
        self,
        path: str | Path,
        config: FlockingConfig,
        *,
        action_scale: float = 0.1,
        ray_angles: np.ndarray | None = None,
        app_id: str = "gibbs_marl_episode",
        follow: float | None = None,
        description: str | None = None,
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
        if follow is not None and not (math.isfinite(follow) and follow > 0):
            raise ValueError(f"follow must be a positive half-width in metres, got {follow!r}")
        self._directions = np.stack([np.cos(angles), np.sin(angles)], -1)  # [l, 2]
        self._ray_start = config.agent_radius if config.lidar_from_surface else 0.0
        self.follow = follow
        L = config.arena_half_size
        half = L if follow is None else float(follow)
        legend_x = half * 1.55
        blueprint = figure_blueprint(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    origin="/",
                    contents=["+ /world/**", "+ /legend/**"],
                    name="Figure 6.2: the flock" + (" (view follows its centre)" if follow else ""),
                    visual_bounds=rrb.VisualBounds2D(
                        x_range=[-half, half * 2.1], y_range=[-half, half]
                    ),
                ),
                rrb.Spatial2DView(
                    origin="/metrics",
                    name="metrics per step",
                    visual_bounds=rrb.VisualBounds2D(
                        x_range=[-0.75, 4.3], y_range=[-2.1, 2.6 * (len(EPISODE_METRICS) - 1) + 0.6]
                    ),
                ),
                column_shares=[2, 1],
            ),
            timeline="step",
            main_share=4.0,
        )
        self._rec = start_recording(app_id, self.path, blueprint)
        corners = [[-L, -L], [L, -L], [L, L], [-L, L], [-L, -L]]
        self._rec.log(
            "world/arena",
            rr.LineStrips2D([corners], colors=AXIS_COLOUR, radii=rr.Radius.ui_points(1.0)),
            static=True,
        )
        # the key, right of the flock, on an opaque panel drawn over the world passing beneath it
        self._rec.log(
            "legend/panel",
            rr.Transform3D(
                translation=[half * 1.02, -3 * half, 0.0], scale=[half * 2, half * 6, 1]
            ),
            rr.Image(np.full((1, 1, 3), 13, np.uint8), draw_order=40.0),
            static=True,
        )
        ys = half * (-0.8 + 0.22 * np.arange(len(EPISODE_LEGEND)))
        self._rec.log(
            "legend/key",
            rr.Points2D(
                np.stack([np.full(len(ys), legend_x), ys], 1),
                radii=rr.Radius.ui_points(5.0),
                colors=[c for _, c in EPISODE_LEGEND],
                labels=[label for label, _ in EPISODE_LEGEND],
                show_labels=True,
                draw_order=50.0,
            ),
            static=True,
        )
        log_description(self._rec, description or EPISODE_DESCRIPTION)
        self._metrics: dict[str, list[tuple[int, float]]] = {}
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
        ``lidar [N, l]`` (readings: only rays that hit something, reading < range, are drawn),
        ``collided [N]`` (bool: colours those robots red) and ``metrics`` (name -> number, each
        plotted against the step when the recording closes).
        """
        if self._closed:
            raise ValueError("the recording is closed")
        n = self.config.n_agents
        p = _numpy(positions, "positions", (n, 2))
        rec = self._rec
        rec.set_time("step", sequence=int(step))
        if self.follow is not None:  # the camera: /world moves so the flock's centre stays put
            centre = p.mean(axis=0)
            rec.log("world", rr.Transform3D(translation=[-centre[0], -centre[1], 0.0]))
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
            touching = readings < self.config.lidar_range - 1e-9  # [N, l]
            strips = np.stack([start[touching], end[touching]], 1)  # [k, 2, 2]
            rec.log(
                "world/lidar/rays",
                rr.LineStrips2D(strips, colors=LIDAR_COLOUR, radii=rr.Radius.ui_points(0.75)),
            )
            rec.log(
                "world/lidar/hits",
                rr.Points2D(end[touching], radii=rr.Radius.ui_points(1.5), colors=LIDAR_COLOUR),
            )
        if actions is not None:
            a = _numpy(actions, "actions", (n, 2))
            rec.log(
                "world/actions",
                rr.Arrows2D(
                    origins=p,
                    vectors=a * self.action_scale,
                    colors=ACTION_COLOUR,
                    radii=rr.Radius.ui_points(1.5),
                ),
            )
        for name, value in (metrics or {}).items():
            self._metrics.setdefault(name, []).append((int(step), float(value)))

    def _log_metric_plots(self) -> None:
        """Each metric in its own plot, stacked: the whole curve static, a marker per step."""
        rec = self._rec
        for i, (name, points) in enumerate(self._metrics.items()):
            steps = np.array([t for t, _ in points], dtype=np.float64)
            values = np.array([v for _, v in points], dtype=np.float64)
            title, y_range = EPISODE_METRICS.get(name, (name, None))
            y_ticks = None
            if name == "collided":  # a count from 0: a flat 0 reads as "no collision"
                y_range = (0.0, max(1.0, float(np.nanmax(values))) * 1.05)
                y_ticks = nice_ticks(*y_range)
                y_ticks = y_ticks[y_ticks == np.round(y_ticks)]
            elif y_range is None:
                lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
                pad = max(0.08 * (hi - lo), 1e-3)
                y_range = (lo - pad, hi + pad)
            x_hi = max(float(steps.max()), float(steps.min()) + 1.0)
            plot = Plot(
                f"metrics/{name}",
                x_range=(float(steps.min()), x_hi),
                y_range=y_range,
                x_label="step (dt = 0.1 s)",
                y_label=title,
                height=1.6,
                legend_width=0.3,
                y_ticks=y_ticks,
                offset=(0.0, 2.6 * i),
            )
            plot.log_axes(rec)
            plot.log_line(rec, "value", steps, values, series_colour(i), title)
            xy = plot.to_view(steps, values)
            rec.send_columns(
                f"metrics/{name}/now",
                indexes=[rr.TimeColumn("step", sequence=steps.astype(np.int64))],
                columns=rr.Points2D.columns(positions=xy).partition([1] * len(xy)),
            )
            rec.log(
                f"metrics/{name}/now",
                rr.Points2D.from_fields(radii=rr.Radius.ui_points(4.0), colors=series_colour(i)),
                static=True,
            )

    def close(self) -> Path:
        """Draw the metric plots, flush and close the file; returns its path."""
        if not self._closed:
            self._log_metric_plots()
            self._rec.flush()
            self._rec.disconnect()
            self._closed = True
        return self.path

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


EPISODE_DESCRIPTION = """# Figure 6.2: a flock among obstacles

The report's Figure 6.2 (Section 6.2): robots flocking among obstacles towards a target.

- **blue discs**: robots (red once a robot has collided; Def. 6.1 counts it a failure)
- **grey discs**: obstacles; **green**: the target p_c the flock tracks
- **yellow arrows**: each robot's action, its acceleration (0.1 m of arrow per unit)
- **faint grey lines with dots**: LIDAR rays that hit a robot or an obstacle (12 rays,
  range 0.2 m); rays that see nothing are not drawn

Right: per step, robots collided so far, the flocking order (Def. 6.2: 1 when every robot
heads the way of its neighbours) and the mean reward. Scrub the time panel's `step`.
"""


def record_episode(
    path: str | Path,
    actor: object,
    config: FlockingConfig | None = None,
    *,
    steps: int = 200,
    seed: int | None = None,
    env_index: int = 0,
    follow: float | None = 3.0,
    note: str = "",
) -> Path:
    """Record one environment of an evaluation episode of ``actor`` (Figure 6.2's view).

    ``actor`` is a ``flocking.evaluation`` actor (a classical controller in ``ControllerActor``, a
    learned policy in ``PolicyActor``); the episode is the one ``flocking.evaluation.rollout`` runs
    with the same ``seed`` (default ``EVALUATION_SEED``). Defaults: the figure's 30 robots and 50
    obstacles, and a view that follows the flock (``follow`` metres each side of its centre; None:
    the whole arena). Metrics per step: ``collided`` (robots that have collided so far: Definition
    6.1's success rate is one minus its last value over N), ``flocking_order`` (Definition 6.2 at
    that step) and ``mean_reward``. ``note`` (markdown) is added to the description panel.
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
    description = EPISODE_DESCRIPTION + (f"\n{note}\n" if note else "")
    with EpisodeRecorder(path, config, follow=follow, description=description) as rec:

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
                    "collided": float(collided.sum()),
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
