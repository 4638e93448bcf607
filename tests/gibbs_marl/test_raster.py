"""gibbs_marl.raster against slow per-pixel oracles, and its input errors."""

from __future__ import annotations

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


def test_a_missing_viewer_is_named(monkeypatch):
    """Without a `rerun` executable, human mode says what to do (the real spawn_viewer)."""
    import rerun as rr

    def no_viewer(self, **kwargs):
        raise RuntimeError("Failed to find Rerun Viewer executable in PATH.")

    monkeypatch.setattr(rr.RecordingStream, "spawn", no_viewer)
    with pytest.raises(RuntimeError, match=r"render_mode='human' .* start `\.venv/bin/rerun`"):
        REAL_SPAWN_VIEWER(rr.RecordingStream("gibbs_marl_test"))
