"""book/figures.py: every recording behind the report's figures follows the one rule (a blueprint
that opens on the timeline its data uses, every view showing data, a description panel), its
entities and row counts are read back, and the headless viewer's PNGs exist, have the expected
size and are not blank (skipped, with the install command, where no Vulkan driver is installed).
"""

from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader

from book import figures
from book.common import recording_rows


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, object]:
    """Every figure's recording, written once with ``--quick``'s shorter runs."""
    runs = tmp_path_factory.mktemp("runs")
    written = figures.write_recordings(runs, quick=True, verbose=False)
    return {rec.name: (rec, path) for rec, path in written}


def blueprint(path) -> tuple[list[dict], str | None]:
    """The recording's default blueprint: its views (class, name, origin, contents) and the
    timeline its time panel opens on."""
    reader = RrdReader(str(path))
    (store,) = reader.blueprints()
    views: dict[str, dict] = {}
    timeline = None
    for chunk in reader.stream(store=store).to_chunks():
        entity = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        row = {n: batch.column(n).to_pylist()[0] for n in batch.schema.names if ":" in n}
        if entity == "/time_panel":
            timeline = (row.get("TimePanelBlueprint:timeline") or [None])[0]
        elif entity.startswith("/view/"):
            key = entity.split("/")[2]
            view = views.setdefault(key, {})
            if "ViewBlueprint:space_origin" in row:
                view["class"] = row["ViewBlueprint:class_identifier"][0]
                view["name"] = row["ViewBlueprint:display_name"][0]
                view["origin"] = row["ViewBlueprint:space_origin"][0]
            if "ViewContents:query" in row:
                view["contents"] = row["ViewContents:query"]
    return list(views.values()), timeline


def timelines(path) -> set[str]:
    """The timelines the recording's (non-static) data is logged on."""
    names: set[str] = set()
    for chunk in RrdReader(str(path)).stream().to_chunks():
        names.update(n for n in chunk.timeline_names if not n.startswith("rerun."))
    return names


def test_every_recording_follows_the_rule(recordings):
    for name, (rec, path) in recordings.items():
        rows = recording_rows(path)
        views, timeline = blueprint(path)
        used = timelines(path)
        # one timeline at most, and the viewer opens on it: no panel is blank on another one
        assert len(used) <= 1, (name, used)
        assert timeline == (next(iter(used)) if used else None) == rec.timeline, name
        # the description panel: which report figure, what it shows
        assert rows["/description"] == 1, name
        assert any(v["class"] == "TextDocument" and v["origin"] == "/description" for v in views)
        for figure in rec.figures:  # each figure the PNGs are taken from is a view of its own
            assert any(v["name"].startswith(figure) for v in views), (name, figure)
        for view in views:  # every view shows data: some entity under its origin or contents
            roots = [view["origin"]] if view["origin"] != "/" else []
            roots += [q.split()[-1].removesuffix("/**") for q in view["contents"] if "+" in q]
            roots = [r.replace("$origin", view["origin"]) for r in roots]
            assert any(e == r or e.startswith(r.rstrip("/") + "/") for r in roots for e in rows), (
                name,
                view,
            )


# Per recording: entity -> rows, read back (quick runs: 60 sweeps, a 60-step episode)
EXPECTED_ROWS = {
    "chapter2": {
        "/figure_2_1/nodes": 1,
        "/figure_2_1/edges": 1,
        "/pixel/noisy/image": 1,
        "/pixel/sample/image": 60,
        "/pixel/estimate/image": 60,
        "/ising/sample/image": 60,
        "/errors/series/pixel": 1,
        "/pixel/scale": 1,
    },
    "chapter3": {
        "/figure_3_3/uniform/cells": 1,
        "/figure_3_3/optimal/policy": 1,
        "/value_iteration/series/11": 1,
        "/training/cartpole/series/baseline": 1,
        "/training/treasure_hunt/legend": 1,
    },
    "chapter4": {
        "/belief/labels": 7,
        "/dec_tiger/h4/series/seed_0": 1,
        "/training/series/global": 1,
    },
    "figure_5_2": {"/figure_5_2/series/psi_d": 1, "/figure_5_2/legend": 1},
    "figure_6_1": {
        "/figure_6_1/simple_30_50/series/simple_method_ours_tuned": 1,
        "/figure_6_1/gibbs_10_20/series/ppoaa_ours_tuned": 1,
    },
    "chapter6_flock": {
        "/world/robots": 61,
        "/world/actions": 60,
        "/world": 61,
        "/metrics/collided/now": 61,
        "/metrics/flocking_order/series/value": 1,
        "/legend/key": 1,
    },
}


def test_recordings_read_back(recordings):
    assert set(recordings) == set(EXPECTED_ROWS) == {r.name for r in figures.RECORDINGS}
    for name, expected in EXPECTED_ROWS.items():
        rows = recording_rows(recordings[name][1])
        assert {e: rows.get(e) for e in expected} == expected, name


def test_unknown_recording_names_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown recordings"):
        figures.write_recordings(tmp_path, only=["chapter9"])


def test_missing_vulkan_names_the_install_command(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(figures, "VULKAN_ICD_DIRS", (str(tmp_path / "none"),))
    assert "mesa-vulkan-drivers" in figures.missing_system_packages()
    assert figures.main(["--no-write", "--runs", str(tmp_path)]) == 2
    assert "apt-get install -y mesa-vulkan-drivers" in capsys.readouterr().err


@pytest.fixture(scope="module")
def pngs(recordings, tmp_path_factory):
    missing = figures.missing_system_packages()
    if missing:
        pytest.skip(f"the headless viewer needs {missing}")
    out = tmp_path_factory.mktemp("figures")
    return figures.screenshot(list(recordings.values()), out), out


def _pixels(path) -> np.ndarray:
    from PIL import Image  # pillow: a dependency of rerun-sdk

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def test_every_figure_png_exists_has_its_size_and_is_not_blank(pngs):
    written, out = pngs
    wanted = [figures.png_name(f) for r in figures.RECORDINGS for f in r.figures]
    assert sorted(p.name for p in written if p.parent == out) == sorted(wanted)
    for rec in figures.RECORDINGS:
        whole = _pixels(out / "recordings" / f"{rec.name}.png")
        assert whole.shape[1::-1] == figures.VIEWER_SIZE, rec.name
    for name in wanted:
        image = _pixels(out / name)
        h, w, _ = image.shape
        # a view of the 1920 x 1080 window, big enough to read
        assert 300 <= w <= figures.VIEWER_SIZE[0] and 300 <= h <= figures.VIEWER_SIZE[1], name
        flat = image.reshape(-1, 3)
        colours, counts = np.unique(flat, axis=0, return_counts=True)
        background = counts.max() / len(flat)  # a blank view is one colour; a flock is sparse
        assert len(colours) > 50 and background < 0.995, (name, len(colours), background)
