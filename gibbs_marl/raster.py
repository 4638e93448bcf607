"""Frames for ``render_mode="rgb_array"``: ``H x W x 3`` ``uint8`` images drawn with numpy alone.

One piece of drawing code for every environment (the grids of ``rl.envs`` and the flocking arena),
with no matplotlib and no pygame. Coordinates are *pixel units*: x grows to the right from the
image's left edge, y grows downwards from its top edge; pixel (row i, column j) is the unit square
[j, j + 1) x [i, i + 1) with its centre at (j + 0.5, i + 0.5).

- :func:`canvas` — a blank image of one colour.
- :func:`cell_image` — a grid of coloured cells, each ``cell`` pixels square, with optional grid lines.
- :func:`fill_discs` — filled discs: a pixel is painted when its centre lies within the radius,
  (x + 0.5 - c_x)^2 + (y + 0.5 - c_y)^2 <= r^2, and the pixel holding the centre always is (so a disc
  smaller than a pixel still shows). Vectorised over discs.
- :class:`HumanStream` — ``render_mode="human"``: each frame logged as a Rerun ``Image`` to a live
  viewer (spawned, or one already running), on the ``step`` timeline.

>>> img = canvas(4, 6, (255, 255, 255))
>>> img.shape, img.dtype
((4, 6, 3), dtype('uint8'))
>>> fill_discs(img, [[3.0, 2.0]], 1.0, (0, 0, 0))[:, :, 0]
array([[255, 255, 255, 255, 255, 255],
       [255, 255,   0,   0, 255, 255],
       [255, 255,   0,   0, 255, 255],
       [255, 255, 255, 255, 255, 255]], dtype=uint8)
"""

from __future__ import annotations

import os
import shutil
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import rerun as rr

__all__ = [
    "HumanStream",
    "canvas",
    "cell_image",
    "fill_discs",
    "spawn_viewer",
    "viewer_executable",
]

Colour = tuple[int, int, int]


def _colours(colours: object, n: int, name: str = "colours") -> np.ndarray:
    c = np.asarray(colours)
    if c.shape == (3,):
        c = np.broadcast_to(c, (n, 3))
    if c.shape != (n, 3):
        raise ValueError(f"{name} must be one RGB triple or an ({n}, 3) array, got shape {c.shape}")
    if not np.issubdtype(c.dtype, np.number) or np.any((c < 0) | (c > 255)):
        raise ValueError(f"{name} must be numbers in [0, 255]")
    return c.astype(np.uint8)


def canvas(height: int, width: int, colour: Colour) -> np.ndarray:
    """A ``height x width x 3`` ``uint8`` image filled with ``colour``."""
    if int(height) < 1 or int(width) < 1:
        raise ValueError(f"an image needs at least one pixel, got {height} x {width}")
    out = np.empty((int(height), int(width), 3), dtype=np.uint8)
    out[...] = _colours(colour, 1, "colour")[0]
    return out


def cell_image(
    colours: np.ndarray, cell: int, line: int = 0, line_colour: Colour = (0, 0, 0)
) -> np.ndarray:
    """Grid ``colours`` ``[R, C, 3]`` drawn as ``R*cell x C*cell`` pixels, one square per cell.

    With ``line > 0`` each cell's last ``line`` rows and columns, and the image's first ones, are
    ``line_colour`` (grid lines between and around the cells).
    """
    c = np.asarray(colours)
    if c.ndim != 3 or c.shape[2] != 3:
        raise ValueError(f"colours must have shape (rows, cols, 3), got {c.shape}")
    if int(cell) < 1 or not 0 <= int(line) < int(cell):
        raise ValueError(f"cell must be >= 1 pixel and 0 <= line < cell, got {cell}, {line}")
    rgb = _colours(c.reshape(-1, 3), c.shape[0] * c.shape[1]).reshape(c.shape)
    img = np.repeat(np.repeat(rgb, cell, axis=0), cell, axis=1)
    if line:
        lc = _colours(line_colour, 1, "line_colour")[0]
        edge = (np.arange(cell) >= cell - line)[None]
        rows = np.tile(edge, c.shape[0]).ravel()
        cols = np.tile(edge, c.shape[1]).ravel()
        rows[:line] = cols[:line] = True
        img[rows] = lc
        img[:, cols] = lc
    return img


def fill_discs(image: np.ndarray, centres: object, radii: object, colours: object) -> np.ndarray:
    """Paint filled discs into ``image`` (in place) and return it.

    ``centres`` ``[n, 2]`` (x, y) in pixel units, ``radii`` one number or ``[n]`` (pixels),
    ``colours`` one RGB triple or ``[n, 3]``. The rule is the module docstring's; parts off the
    image are clipped. Where discs of one call overlap, which colour shows is unspecified: draw
    layers (obstacles, then robots, ...) in separate calls.
    """
    if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3):
        raise ValueError("image must be an H x W x 3 array")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {image.dtype}")
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    n = c.shape[0]
    if n == 0:
        return image
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,))
    if not (np.isfinite(c).all() and np.isfinite(r).all()) or np.any(r < 0):
        raise ValueError("centres and radii must be finite, radii >= 0")
    col = _colours(colours, n)
    H, W = image.shape[:2]
    k = int(np.ceil(r.max())) + 1
    off = np.arange(-k, k + 1)
    ci = np.floor(c[:, 1]).astype(np.int64)  # the rows and columns holding the centres
    cj = np.floor(c[:, 0]).astype(np.int64)
    ii = ci[:, None, None] + off[None, :, None]  # [n, 2k+1, 1]
    jj = cj[:, None, None] + off[None, None, :]  # [n, 1, 2k+1]
    dy = ii + 0.5 - c[:, 1, None, None]
    dx = jj + 0.5 - c[:, 0, None, None]
    inside = (dx**2 + dy**2 <= r[:, None, None] ** 2) | (
        (ii == ci[:, None, None]) & (jj == cj[:, None, None])
    )
    inside &= (ii >= 0) & (ii < H) & (jj >= 0) & (jj < W)
    d, a, b = np.nonzero(inside)
    image[ii[d, a, 0], jj[d, 0, b]] = col[d]
    return image


# --------------------------------------------------------------------------------------------------
# render_mode="human"


def viewer_executable() -> str | None:
    """The Rerun viewer to start: the one beside ``sys.executable`` first, else ``rerun`` on PATH.

    ``.venv/bin/python`` run without activating the environment has the viewer beside it
    (``.venv/bin/rerun``) but not on PATH; None when neither exists.
    """
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("rerun")


VIEWER_PORT = 9876  # where rerun's spawn() starts the viewer, or finds one already running


def _can_show_a_window() -> bool:
    """False on a Linux machine without a display, where a spawned viewer exits at once."""
    if not sys.platform.startswith("linux"):
        return True
    return any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def _viewer_listening(port: int = VIEWER_PORT) -> bool:
    """True when something (a viewer started by hand) accepts connections on ``port``."""
    import socket

    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def spawn_viewer(rec: rr.RecordingStream) -> bool:
    """Connect ``rec`` to a live Rerun viewer: spawn one, or reuse one listening on 9876.

    Returns True when ``rec`` is connected. Without a viewer (none beside ``sys.executable`` nor
    on PATH, or no display for its window and none already running), or when it fails to start, it
    warns and returns False instead of raising: the caller
    (:class:`HumanStream`) then drops its frames, so ``render()`` never fails for want of a window.
    """
    import rerun as rr

    exe = viewer_executable()
    if exe is None:
        why = "no `rerun` executable beside the interpreter nor on PATH"
        hint = "install rerun-sdk (make setup), or start `.venv/bin/rerun` yourself first"
    elif not _can_show_a_window() and not _viewer_listening():
        why = "there is no display for its window (DISPLAY and WAYLAND_DISPLAY are unset)"
        hint = f"use render_mode='rgb_array' here, or start a viewer on port {VIEWER_PORT} first"
    else:
        try:
            rr.spawn(port=VIEWER_PORT, executable_path=exe, recording=rec)
            return True
        except (RuntimeError, OSError) as e:
            why = f"the viewer {exe} could not be started ({e})"
            hint = f"start `{exe}` yourself first"
    warnings.warn(
        f"render_mode='human' streams to the Rerun viewer, and {why}; the frames are dropped "
        f"({hint})",
        RuntimeWarning,
        stacklevel=2,
    )
    return False


FLUSH_TIMEOUT_S = 5.0  # how long close() waits for the viewer to take the last frames


class HumanStream:
    """Streams frames to a Rerun viewer: ``render_mode="human"`` of every gibbs-marl environment.

    The viewer is started on the first :meth:`show` (through :func:`spawn_viewer`); each frame is
    logged as an ``Image`` at ``frame`` on the ``step`` timeline (the step number passed in). When
    no viewer can be started, :func:`spawn_viewer` warns once and every later frame is dropped
    (not buffered): :meth:`show` never raises for want of a viewer.
    """

    def __init__(self, app_id: str) -> None:
        self.app_id = app_id
        self._rec: rr.RecordingStream | None = None
        self._no_viewer = False

    def show(self, frame: np.ndarray, step: int) -> None:
        if self._no_viewer:
            return
        import rerun as rr

        if self._rec is None:
            rec = rr.RecordingStream(self.app_id)
            if spawn_viewer(rec) is False:  # warned; do not try again on every frame
                self._no_viewer = True
                return
            self._rec = rec
        self._rec.set_time("step", sequence=int(step))
        self._rec.log("frame", rr.Image(frame))

    def close(self) -> None:
        """Flush the frames to the viewer and disconnect; a viewer that went away only warns."""
        if self._rec is not None:
            rec, self._rec = self._rec, None
            try:
                rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            except RuntimeError as e:  # the viewer exited (closed by hand, or could not open)
                warnings.warn(
                    f"render_mode='human': the Rerun viewer did not take the last frames ({e})",
                    RuntimeWarning,
                    stacklevel=2,
                )
            rec.disconnect()
