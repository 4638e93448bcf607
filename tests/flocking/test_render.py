"""Tests of flocking.render: the recordings are read back and their rows and values checked."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from rerun.chunk import RrdReader

from book.common import recording_rows
from flocking.config import FlockingConfig
from flocking.energies import GibbsCoefficients, position_alignment
from flocking.render import (
    EpisodeRecorder,
    Plot,
    energy_curve_recording,
    nice_ticks,
    record_rollout,
    series_colour,
)


def column(path, entity: str, component: str) -> list:
    """Every logged value of one component of one entity, in file order (flattened per row)."""
    values = []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if str(chunk.entity_path) == entity:
            batch = chunk.to_record_batch()
            if component in batch.schema.names:
                values.extend(batch.column(component).to_pylist())
    return values


def strip(path, entity: str) -> np.ndarray:
    """The one line strip of a static plot series, in view coordinates ``[n, 2]``."""
    (strips,) = column(path, entity, "LineStrips2D:strips")  # one row of one strip
    (first,) = strips
    return np.array(first, dtype=np.float64)


def test_figure_5_2_curve(tmp_path):
    path = energy_curve_recording(tmp_path / "fig52.rrd")
    rows = recording_rows(path)
    # every series, axis part and label is one static row; the description panel too
    for name in ("psi_d", "mirror", "minimum"):
        assert rows[f"/figure_5_2/series/{name}"] == 1
    for part in ("frame", "grid", "x_ticks", "y_ticks", "titles"):
        assert rows[f"/figure_5_2/axes/{part}"] == 1
    assert rows["/figure_5_2/legend"] == 1 and rows["/description"] == 1
    psi = strip(path, "/figure_5_2/series/psi_d")
    mirror = strip(path, "/figure_5_2/series/mirror")
    floor = strip(path, "/figure_5_2/series/minimum")
    assert psi.shape == (3001, 2) and mirror.shape == (1201, 2)  # every millimetre to 3 m, 1.2 m
    d = psi[:, 0] / psi[-1, 0] * 3.0  # x is linear in metres from 0
    assert psi[0, 0] == 0.0 and d[600] == pytest.approx(0.6)
    # the view's y grows downwards: the lowest energy is the largest y, at d_r, on the floor
    assert psi[:, 1].argmax() == 600 and psi[600, 1] == pytest.approx(floor[0, 1], abs=1e-5)
    # y is linear in psi_d: the drawn shape has the true ratios of psi_d + c_p1
    k = GibbsCoefficients(d_r=0.6, c_p1=0.03, c_p2=1.0)
    true = position_alignment(torch.tensor([0.0, 3.0], dtype=torch.float64), k).numpy() + 0.03
    drawn = floor[0, 1] - psi[[0, -1], 1]
    assert drawn[0] / drawn[1] == pytest.approx(true[0] / true[1], rel=1e-4)
    assert (psi[:600, 1] < mirror[:600, 1]).all()  # Prop 5.1's asymmetry: psi above its mirror


def test_figure_5_2_other_parameters_and_errors(tmp_path):
    k = GibbsCoefficients(d_r=0.2, c_p1=1.0, c_p2=5.0)
    path = energy_curve_recording(tmp_path / "k.rrd", k, d_max=1.0)
    psi = strip(path, "/figure_5_2/series/psi_d")
    assert psi.shape == (1001, 2) and psi[:, 1].argmax() == 200
    with pytest.raises(ValueError, match="d_max"):
        energy_curve_recording(tmp_path / "bad.rrd", d_max=-1.0)


def test_plot_maps_data_into_its_box_and_back():
    p = Plot("p", x_range=(-1.0, 3.0), y_range=(10.0, 20.0), x_label="x", y_label="y")
    corners = p.to_view([-1.0, 3.0], [10.0, 20.0])
    assert corners.tolist() == [[0.0, 0.0], [p.width, -p.height]]  # y up the page = view y down
    xy = np.random.default_rng(0).uniform(-5, 25, (20, 2))
    assert p.from_view(p.to_view(xy[:, 0], xy[:, 1])) == pytest.approx(xy)
    with pytest.raises(ValueError, match="y_range"):
        Plot("p", x_range=(0, 1), y_range=(1, 1), x_label="x", y_label="y")
    with pytest.raises(ValueError, match="x_range"):
        Plot("p", x_range=(0, float("nan")), y_range=(0, 1), x_label="x", y_label="y")


def test_plot_drops_nan_points_and_keeps_a_legend_entry_per_series(tmp_path):
    import rerun as rr

    rec = rr.RecordingStream("t_plot", recording_id="t_plot")
    rec.save(str(tmp_path / "p.rrd"))
    p = Plot("p", x_range=(0, 4), y_range=(0, 1), x_label="x", y_label="y")
    p.log_axes(rec)
    p.log_line(rec, "a", [0, 1, 2, 3], [np.nan, 0.5, 0.6, np.nan], series_colour(0), "a")
    p.log_line(rec, "b", [0, 4], [0, 1], series_colour(1), "b")
    p.log_legend(rec)
    rec.flush()
    rec.disconnect()
    path = tmp_path / "p.rrd"
    assert p.from_view(strip(path, "/p/series/a")) == pytest.approx(np.array([[1, 0.5], [2, 0.6]]))
    assert column(path, "/p/legend", "Points2D:labels") == [["a", "b"]]
    ticks = column(path, "/p/axes/x_ticks", "Points2D:labels")
    assert ticks == [[str(v) for v in (0, 1, 2, 3, 4)]]


def test_ticks_and_series_colours():
    assert nice_ticks(0, 1).tolist() == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert nice_ticks(-4.3, 17).tolist() == [0.0, 5.0, 10.0, 15.0]
    assert nice_ticks(123, 124, n=2).tolist() == [123.0, 123.5, 124.0]
    with pytest.raises(ValueError, match="tick range"):
        nice_ticks(1, 1)
    assert series_colour(0) != series_colour(1) and series_colour(8) == series_colour(0)
    with pytest.raises(ValueError, match="series index"):
        series_colour(-1)


def test_episode_recording(tmp_path):
    cfg = FlockingConfig(n_agents=3, n_obstacles=2)
    rng = np.random.default_rng(0)
    steps = 4
    with EpisodeRecorder(tmp_path / "ep.rrd", cfg) as rec:
        rec.log_obstacles(rng.uniform(-3, 3, (2, 2)))
        for t in range(steps):
            lidar = np.full((3, cfg.lidar_rays), cfg.lidar_range)
            lidar[0, 0] = 0.05
            rec.log_step(
                t,
                rng.uniform(-7, 7, (3, 2)),
                np.array([0.1 * t, 0.0]),
                actions=np.tile([3.0, 0.0], (3, 1)),
                lidar=lidar,
                collided=np.array([t >= 2, False, False]),
                metrics={"collided": float(t >= 2), "flocking_order": 0.5},
            )
    path = tmp_path / "ep.rrd"
    rows = recording_rows(path)
    for entity in ("robots", "target", "actions", "lidar/rays", "lidar/hits"):
        assert rows[f"/world/{entity}"] == steps, entity
    assert rows["/world/obstacles"] == 1 and rows["/world/arena"] == 1
    assert rows["/legend/key"] == 1 and rows["/description"] == 1
    # each metric: its whole curve in one static row, a marker per step (+ its static style)
    for name in ("collided", "flocking_order"):
        assert rows[f"/metrics/{name}/series/value"] == 1
        assert rows[f"/metrics/{name}/now"] == steps + 1
        assert rows[f"/metrics/{name}/axes/titles"] == 1
    radii = column(path, "/world/robots", "Points2D:radii")
    assert all(r == pytest.approx([cfg.agent_radius]) for r in radii)
    obstacle_radii = column(path, "/world/obstacles", "Points2D:radii")
    assert obstacle_radii == [pytest.approx([cfg.obstacle_radius])]
    strips = column(path, "/world/lidar/rays", "LineStrips2D:strips")
    assert len(strips[0]) == 1  # only the ray that hits something (reading < range) is drawn
    # robot 0's first ray (along +x) starts on its surface and is 0.05 long
    (x0, y0), (x1, y1) = strips[0][0]
    assert x1 - x0 == pytest.approx(0.05, abs=1e-5) and y1 == pytest.approx(y0, abs=1e-5)
    (px, py) = column(path, "/world/robots", "Points2D:positions")[0][0]
    assert x0 - px == pytest.approx(cfg.agent_radius, abs=1e-5) and y0 == pytest.approx(
        py, abs=1e-5
    )
    arrows = column(path, "/world/actions", "Arrows2D:vectors")
    assert arrows[0][0] == pytest.approx([0.3, 0.0])  # |a| = 3 drawn 0.3 m long
    marker = [xy[0] for xy in column(path, "/metrics/collided/now", "Points2D:positions")]
    assert [x for x, _ in marker] == sorted(x for x, _ in marker)  # one per step, left to right
    ys = [y for _, y in marker]  # collided 0, 0, 1, 1: the last two drawn higher (view y down)
    assert ys[0] == ys[1] > ys[2] == ys[3]
    colours = column(path, "/world/robots", "Points2D:colors")
    assert colours[0][0] != colours[3][0] and colours[3][1] == colours[0][1]


def test_episode_recorder_refuses_bad_shapes(tmp_path):
    cfg = FlockingConfig(n_agents=3, n_obstacles=2)
    rec = EpisodeRecorder(tmp_path / "bad.rrd", cfg)
    with pytest.raises(ValueError, match="positions must have shape"):
        rec.log_step(0, np.zeros((4, 2)), np.zeros(2))
    with pytest.raises(ValueError, match="lidar"):
        rec.log_step(0, np.zeros((3, 2)), np.zeros(2), lidar=np.zeros((3, 5)))
    rec.close()
    with pytest.raises(ValueError, match="closed"):
        rec.log_step(0, np.zeros((3, 2)), np.zeros(2))
    with pytest.raises(ValueError, match="ray_angles"):
        EpisodeRecorder(tmp_path / "b2.rrd", cfg, ray_angles=np.zeros(3))
    with pytest.raises(ValueError, match="follow"):
        EpisodeRecorder(tmp_path / "b3.rrd", cfg, follow=0.0)


def test_record_rollout_through_the_env(tmp_path):
    from flocking.controllers import OlfatiSaber

    cfg = FlockingConfig(n_agents=4, n_obstacles=3)
    path = record_rollout(tmp_path / "roll.rrd", OlfatiSaber.from_config(cfg), cfg, steps=6)
    rows = recording_rows(path)
    assert rows["/world/robots"] == 7 and rows["/world/actions"] == 6  # step 0 has no action
    for name in ("collided", "flocking_order", "mean_reward"):
        assert rows[f"/metrics/{name}/now"] == 6 + 1
    assert rows["/world"] == 7  # the view follows the flock: one transform per step
    with pytest.raises(ValueError, match="steps"):
        record_rollout(tmp_path / "bad.rrd", OlfatiSaber(), cfg, steps=0)
