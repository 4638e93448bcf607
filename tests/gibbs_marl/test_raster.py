"""gibbs_marl.raster against slow per-pixel oracles, and its input errors."""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

from gibbs_marl.raster import HumanStream, canvas, cell_image, fill_discs
from gibbs_marl.raster import spawn_viewer as REAL_SPAWN_VIEWER  # before conftest swaps it


def discs_oracle(image, centres, radii, colours):
    """The module docstring's rule, pixel by pixel and disc by disc."""
    out = image.copy()
    H, W = out.shape[:2]
    for (cx, cy), r, col in zip(centres, radii, colours, strict=True):
        for i in range(H):
            for j in range(W):
                centre_pixel = i == int(np.floor(cy)) and j == int(np.floor(cx))
                if (j + 0.5 - cx) ** 2 + (i + 0.5 - cy) ** 2 <= r**2 or centre_pixel:
                    out[i, j] = col
    return out


@pytest.mark.parametrize("seed", range(5))
def test_fill_discs_matches_oracle(seed):
    rng = np.random.default_rng(seed)
    H, W, n = 23, 31, 6
    # discs partly off the image, sub-pixel ones; far apart so overlaps cannot decide the test
    centres = np.stack([rng.uniform(-3, W + 3, n), rng.uniform(-3, H + 3, n)], 1)
    radii = rng.uniform(0, 4, n)
    radii[0] = 0.2
    colours = rng.integers(0, 256, (n, 3))
    base = canvas(H, W, (255, 255, 255))
    for k in range(n):  # one disc a call: overlapping discs of one call may show either colour
        want = discs_oracle(base, centres[k : k + 1], radii[k : k + 1], colours[k : k + 1])
        got = fill_discs(base.copy(), centres[k : k + 1], radii[k], colours[k])
        assert np.array_equal(got, want)


def test_fill_discs_many_at_once_and_no_discs():
    base = canvas(20, 40, (0, 0, 0))
    centres = np.array([[5.0, 5.0], [20.0, 10.0], [35.0, 15.0]])
    got = fill_discs(base.copy(), centres, [2.0, 3.0, 1.5], (9, 8, 7))
    want = discs_oracle(base, centres, [2.0, 3.0, 1.5], [(9, 8, 7)] * 3)
    assert np.array_equal(got, want)
    assert np.array_equal(fill_discs(base.copy(), np.zeros((0, 2)), 1.0, (1, 2, 3)), base)


def test_sub_pixel_disc_paints_its_pixel():
    img = fill_discs(canvas(5, 5, (0, 0, 0)), [[2.9, 1.1]], 0.01, (255, 0, 0))
    assert img[1, 2].tolist() == [255, 0, 0] and int((img[..., 0] > 0).sum()) == 1


def test_cell_image_matches_oracle():
    rng = np.random.default_rng(0)
    colours = rng.integers(0, 256, (3, 4, 3)).astype(np.uint8)
    k, line, lc = 6, 1, (1, 2, 3)
    got = cell_image(colours, k, line, lc)
    assert got.shape == (18, 24, 3) and got.dtype == np.uint8
    for i in range(18):
        for j in range(24):
            on_line = i % k >= k - line or j % k >= k - line or i < line or j < line
            want = lc if on_line else colours[i // k, j // k]
            assert got[i, j].tolist() == list(want), (i, j)
    assert np.array_equal(cell_image(colours, 2), np.kron(colours, np.ones((2, 2, 1), np.uint8)))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: canvas(0, 3, (0, 0, 0)), "at least one pixel"),
        (lambda: canvas(2, 3, (0, 0, 300)), r"\[0, 255\]"),
        (lambda: cell_image(np.zeros((2, 2)), 4), "rows, cols, 3"),
        (lambda: cell_image(np.zeros((2, 2, 3)), 4, 4), "line < cell"),
        (lambda: fill_discs(np.zeros((4, 4, 3)), [[1, 1]], 1, (0, 0, 0)), "uint8"),
        (lambda: fill_discs(np.zeros((4, 4), np.uint8), [[1, 1]], 1, (0, 0, 0)), "H x W x 3"),
        (lambda: fill_discs(canvas(4, 4, (0, 0, 0)), [[1, 1]], -1, (0, 0, 0)), "radii >= 0"),
        (lambda: fill_discs(canvas(4, 4, (0, 0, 0)), [[np.nan, 1]], 1, (0, 0, 0)), "finite"),
        (
            lambda: fill_discs(canvas(4, 4, (0, 0, 0)), [[1, 1]] * 2, 1, [(0, 0, 0)] * 3),
            r"\(2, 3\)",
        ),
    ],
)
def test_bad_input_is_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_human_stream_logs_frames(tmp_path, monkeypatch):
    """``show`` logs each frame as an Image on the step timeline of the viewer's stream."""
    from rerun.chunk import RrdReader

    import gibbs_marl.raster as raster

    path = tmp_path / "live.rrd"
    monkeypatch.setattr(raster, "spawn_viewer", lambda rec: rec.save(str(path)))
    stream = HumanStream("gibbs_marl_test")
    for t in range(3):
        stream.show(canvas(4, 5, (t, 0, 0)), t)
    stream.close()
    rows = sum(
        c.num_rows for c in RrdReader(path).stream().to_chunks() if c.entity_path == "/frame"
    )
    assert rows == 3


def _fake_interpreter(tmp_path, with_viewer):
    """A bin/ holding a `python` (and a `rerun` when asked), as an unactivated venv has."""
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    (bin_ / "python").write_text("")
    if with_viewer:
        (bin_ / "rerun").write_text("#!/bin/sh\n")
        (bin_ / "rerun").chmod(0o755)
    return bin_


def test_the_viewer_beside_the_interpreter_is_found_without_path(tmp_path, monkeypatch):
    """``.venv/bin/python`` run unactivated: the viewer is taken from beside ``sys.executable``."""
    import rerun as rr

    bin_ = _fake_interpreter(tmp_path, with_viewer=True)
    monkeypatch.setattr(sys, "executable", str(bin_ / "python"))
    monkeypatch.setenv("PATH", "")
    monkeypatch.setenv("DISPLAY", ":0")
    spawned = []
    monkeypatch.setattr(rr, "spawn", lambda **kw: spawned.append(kw))
    rec = rr.RecordingStream("gibbs_marl_test")
    assert REAL_SPAWN_VIEWER(rec) is True
    assert spawned == [{"port": 9876, "executable_path": str(bin_ / "rerun"), "recording": rec}]


def test_no_display_and_no_running_viewer_warns_before_spawning(tmp_path, monkeypatch):
    """On a headless Linux machine a spawned viewer exits at once: do not start it, say why."""
    import rerun as rr

    import gibbs_marl.raster as raster

    bin_ = _fake_interpreter(tmp_path, with_viewer=True)
    monkeypatch.setattr(sys, "executable", str(bin_ / "python"))
    monkeypatch.setattr(sys, "platform", "linux")
    for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(v, raising=False)
    monkeypatch.setattr(raster, "_viewer_listening", lambda port=9876: False)
    monkeypatch.setattr(rr, "spawn", lambda **kw: pytest.fail("spawned without a display"))
    with pytest.warns(RuntimeWarning, match=r"no display for its window.*rgb_array"):
        assert REAL_SPAWN_VIEWER(rr.RecordingStream("gibbs_marl_test")) is False
    spawned = []  # a viewer already listening (started by hand) is still used
    monkeypatch.setattr(raster, "_viewer_listening", lambda port=9876: True)
    monkeypatch.setattr(rr, "spawn", lambda **kw: spawned.append(kw))
    assert REAL_SPAWN_VIEWER(rr.RecordingStream("gibbs_marl_test")) is True
    assert len(spawned) == 1


def test_close_after_the_viewer_went_away_warns_instead_of_raising(monkeypatch):
    import rerun as rr

    import gibbs_marl.raster as raster

    monkeypatch.setattr(raster, "spawn_viewer", lambda rec: True)

    def gone(self, **kw):
        raise RuntimeError("gRPC has been unable to connect for 6s")

    monkeypatch.setattr(rr.RecordingStream, "flush", gone)
    stream = HumanStream("gibbs_marl_test")
    stream.show(canvas(4, 5, (0, 0, 0)), 0)
    with pytest.warns(RuntimeWarning, match="did not take the last frames"):
        stream.close()
    stream.close()  # a second close has nothing left to flush


def test_a_missing_viewer_warns_once_and_render_goes_on(tmp_path, monkeypatch):
    """No viewer beside the interpreter nor on PATH: one warning, frames dropped, no raise."""
    import rerun as rr

    import gibbs_marl.raster as raster

    bin_ = _fake_interpreter(tmp_path, with_viewer=False)
    monkeypatch.setattr(sys, "executable", str(bin_ / "python"))
    monkeypatch.setenv("PATH", "")
    monkeypatch.setattr(raster, "spawn_viewer", REAL_SPAWN_VIEWER)

    def must_not_spawn(**kw):
        raise AssertionError("spawn called without an executable")

    monkeypatch.setattr(rr, "spawn", must_not_spawn)
    stream = HumanStream("gibbs_marl_test")
    with pytest.warns(RuntimeWarning, match=r"render_mode='human' .* no `rerun` executable"):
        stream.show(canvas(4, 5, (0, 0, 0)), 0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a second frame neither warns nor tries again
        stream.show(canvas(4, 5, (1, 0, 0)), 1)
    stream.close()


def test_a_viewer_that_fails_to_start_warns_instead_of_raising(tmp_path, monkeypatch):
    import rerun as rr

    bin_ = _fake_interpreter(tmp_path, with_viewer=True)
    monkeypatch.setattr(sys, "executable", str(bin_ / "python"))
    monkeypatch.setenv("DISPLAY", ":0")

    def no_viewer(**kwargs):
        raise RuntimeError("Failed to start the Rerun Viewer.")

    monkeypatch.setattr(rr, "spawn", no_viewer)
    with pytest.warns(RuntimeWarning, match=r"could not be started \(Failed to start"):
        assert REAL_SPAWN_VIEWER(rr.RecordingStream("gibbs_marl_test")) is False


def test_check_env_tours_human_mode_without_a_viewer(tmp_path, monkeypatch):
    """The issue's case: check_env on TreasureHunt-v0 with no viewer reachable does not raise."""
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import gibbs_marl.raster as raster

    bin_ = _fake_interpreter(tmp_path, with_viewer=False)
    monkeypatch.setattr(sys, "executable", str(bin_ / "python"))
    monkeypatch.setenv("PATH", "")
    monkeypatch.setattr(raster, "spawn_viewer", REAL_SPAWN_VIEWER)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(gym.make("gibbs_marl:gibbs_marl/TreasureHunt-v0"))
    env = gym.make("gibbs_marl:gibbs_marl/TreasureHunt-v0", render_mode="human")
    with pytest.warns(RuntimeWarning, match="frames are dropped"):
        env.reset(seed=0)  # human mode streams the first frame at reset
    assert env.render() is None
    env.step(1)
    env.close()
