"""``python -m book.figures`` (``make figures``): every figure the report has a counterpart for, as
PNG screenshots of the recordings in the real Rerun viewer, run headless, under ``runs/figures/``.

========================= ========================= ================================================
PNG                       report                    recording (written first, under ``runs/``)
========================= ========================= ================================================
``figure_2_1.png``        Figure 2.1 (the graph)    ``chapter2.rrd`` (``python -m book.chapter2``)
``figure_2_4.png``        Figure 2.4 (pixels)       ``chapter2.rrd``
``figure_3_3.png``        Figure 3.3 (value grids)  ``chapter3.rrd`` (``python -m book.chapter3``)
``figure_4_3.png``        Figure 4.3 (box pushing)  ``chapter4.rrd`` (``python -m book.chapter4``)
``figure_5_2.png``        Figure 5.2 (Morse curve)  ``figure_5_2.rrd`` (``python -m book.chapter5``)
``figure_6_1.png``        Figure 6.1 (training)     ``figure_6_1.rrd`` (``results/*/metrics.csv``)
``figure_6_2.png``        Figure 6.2 (a flock)      ``chapter6_flock.rrd`` (shipped PPO-AA policy)
========================= ========================= ================================================

Each figure PNG is the view of its recording whose name starts with ``Figure X.Y``; beside them,
``runs/figures/recordings/<name>.png`` shows each whole recording as it opens in the viewer (every
panel, the description included; 1920 x 1080). ``--quick`` shortens the runs behind the recordings
(the tests use it). The viewer renders on the CPU through Mesa's Vulkan driver (lavapipe) in its
headless mode (no X server needed); without a Vulkan driver the script says what to install and
exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

INSTALL = "apt-get install -y mesa-vulkan-drivers"
VULKAN_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d")
VIEWER_SIZE = (1920, 1080)  # the headless viewer's window: every whole-recording PNG is this size


@dataclass(frozen=True)
class Recording:
    """One recording the figures come from: its file name under ``runs/``, how to write it
    (``write(path, quick)``), its figure views, and the timeline and time the screenshots are
    taken at (``time=None``: the timeline's last time)."""

    name: str
    write: Callable[[Path, bool], object]
    figures: tuple[str, ...]
    timeline: str | None = None
    time: int | None = None


def _chapter2(path: Path, quick: bool) -> None:
    from book import chapter2

    chapter2.record_sampling(path, sweeps=60 if quick else 400, seed=0)


def _chapter3(path: Path, quick: bool) -> None:
    from book import chapter3

    chapter3.main(
        path, mc_episodes=200 if quick else 4000, cartpole_steps=2000 if quick else 20_000
    )


def _chapter4(path: Path, quick: bool) -> None:
    from book import chapter4

    chapter4.main(["--out", str(path)] + (["--iterations", "10", "--seeds", "1"] if quick else []))


def _figure_5_2(path: Path, quick: bool) -> None:
    from flocking.render import energy_curve_recording

    energy_curve_recording(path)


def _figure_6_1(path: Path, quick: bool) -> None:
    from book import chapter6

    chapter6.learning_curves_recording(path)


def _figure_6_2(path: Path, quick: bool) -> None:
    from book import chapter6

    chapter6.flock_recording(path, steps=60 if quick else 300)


RECORDINGS = (
    Recording("chapter2", _chapter2, ("Figure 2.1", "Figure 2.4"), "sweep"),
    Recording("chapter3", _chapter3, ("Figure 3.3",)),
    Recording("chapter4", _chapter4, ("Figure 4.3",), "step"),
    Recording("figure_5_2", _figure_5_2, ("Figure 5.2",)),
    Recording("figure_6_1", _figure_6_1, ("Figure 6.1",)),
    Recording("chapter6_flock", _figure_6_2, ("Figure 6.2",), "step"),
)


def png_name(figure: str) -> str:
    """The PNG of a report figure.

    >>> png_name("Figure 2.1")
    'figure_2_1.png'
    """
    return figure.lower().replace(" ", "_").replace(".", "_") + ".png"


def _rerun_executable() -> str | None:
    beside = Path(sys.executable).parent / "rerun"  # the venv's viewer, run as .venv/bin/python
    return str(beside) if beside.exists() else shutil.which("rerun")


def missing_system_packages() -> str | None:
    """None when the headless viewer can render here, else what is missing and how to install it."""
    if _rerun_executable() is None:
        return "the rerun viewer (it comes with rerun-sdk: make setup)"
    if not any(Path(d).glob("*.json") for d in VULKAN_ICD_DIRS if Path(d).is_dir()):
        return f"a Vulkan driver for the viewer (Mesa's lavapipe renders on the CPU): {INSTALL}"
    return None


def write_recordings(
    runs: Path, quick: bool = False, only: list[str] | None = None, verbose: bool = True
) -> list[tuple[Recording, Path]]:
    """Write the recordings the figures come from into ``runs``; returns them with their paths."""
    unknown = set(only or ()) - {r.name for r in RECORDINGS}
    if unknown:
        raise ValueError(f"unknown recordings {sorted(unknown)}: {[r.name for r in RECORDINGS]}")
    runs.mkdir(parents=True, exist_ok=True)
    out = []
    for rec in RECORDINGS:
        if only is not None and rec.name not in only:
            continue
        path = runs / f"{rec.name}.rrd"
        t = time.perf_counter()
        rec.write(path, quick)
        if verbose:
            print(f"wrote {path} ({time.perf_counter() - t:.1f} s)")
        out.append((rec, path))
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def screenshot(recordings: list[tuple[Recording, Path]], out: Path) -> list[Path]:
    """Open each recording in a headless viewer; save its figure views and the whole window."""
    from rerun.experimental import ViewerClient

    exe = _rerun_executable()
    if exe is None:
        raise RuntimeError(f"no rerun viewer: {missing_system_packages()}")
    os.environ.setdefault("RUST_LOG", "warn")  # the viewer's start-up chatter
    if not os.environ.get("XDG_RUNTIME_DIR"):  # else the viewer complains on every start
        import tempfile

        os.environ["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="rerun-xdg-")
    (out / "recordings").mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    viewer = ViewerClient.spawn(
        headless=True, port=_free_port(), hide_welcome_screen=True, executable_path=exe
    )
    time.sleep(8.0)  # the start-up notifications fade before the first screenshot
    try:
        for rec, path in recordings:
            viewer.open(str(path.resolve()))
            time.sleep(0.5)
            if rec.timeline is not None:
                at = rec.time
                if at is None:  # the last time the recording has on its timeline
                    lines = [t for r in viewer.get_state().recordings for t in r.timelines]
                    at = max(t.end for t in lines if t.name == rec.timeline)
                viewer.set_time(rec.timeline, sequence=at, play_state="paused")
            time.sleep(1.0)  # let every view lay out and paint
            whole = out / "recordings" / f"{rec.name}.png"
            viewer.save_screenshot(str(whole.resolve()))
            written.append(whole)
            views = viewer.get_state().views
            for figure in rec.figures:
                view = next((v for v in views if v.name.startswith(figure)), None)
                if view is None:
                    raise RuntimeError(f"{path} has no view named {figure!r}: {views}")
                png = out / png_name(figure)
                png.write_bytes(viewer.take_screenshot(view.view_id))
                written.append(png)
            viewer.close("all")
    finally:
        viewer.quit()
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/figures"), help="PNG folder")
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="recording folder")
    parser.add_argument("--quick", action="store_true", help="shorter runs (the tests use it)")
    parser.add_argument("--only", nargs="*", default=None, help="recording names (default: all)")
    parser.add_argument(
        "--no-write", action="store_true", help="screenshot the recordings already in --runs"
    )
    args = parser.parse_args(argv)
    missing = missing_system_packages()
    if missing:
        print(f"make figures needs {missing}", file=sys.stderr)
        return 2
    if args.no_write:
        chosen = [r for r in RECORDINGS if args.only is None or r.name in args.only]
        todo = [(r, args.runs / f"{r.name}.rrd") for r in chosen]
    else:
        todo = write_recordings(args.runs, args.quick, args.only)
    for png in screenshot(todo, args.out):
        print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
