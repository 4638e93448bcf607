"""book/chapter4.py runs, pins every check (agreements and errata) and writes its recording."""

import pytest
from rerun.chunk import RrdReader

import book.chapter4 as chapter4
from book.common import recording_rows

AGREEMENTS = [
    "b_0 = lambda (Definition 4.2)",
    "Bayes filter = posterior over every state trajectory",
    "every b_t is a distribution",
    "Dec-Tiger optimal value, h = 1 (published)",
    "Dec-Tiger optimal value, h = 2 (published)",
    "Dec-Tiger optimal value, h = 3 (published)",
    "Dec-Tiger optimal value, h = 4 (published)",
    "brute force over tree pairs = MAA*, h = 2",
    "brute force over tree pairs = MAA*, h = 3",
    "Example 4.1: small box on goal (global)",
    "Example 4.1: R1 wanders while R2 delivers the small box: R1's reward",
    "Example 4.1: big box on goal (both push from the same side)",
    "Example 4.1: robots collide",
    "Example 4.1: otherwise",
    "Example 4.2: R_i when robot i moves the small box towards the goal",
    "Example 4.2: the other robot meanwhile",
    "Example 4.2: big box on goal, R_i",
]
ERRATA = [
    "b_0((1,1)) given o_0 = (1,1), uniform lambda",
    "Example 4.2: R_1 + R_2 = R (big box on goal)",
    "p(i, up) - x_i with (1,1) the top-left cell",
    "o_{i,left} beside the big box's bottom half",
    "o_{i,up} with the other robot in that cell",
]


def test_chapter4_checks_errata_table_and_recording(tmp_path, capsys):
    path = tmp_path / "chapter4.rrd"
    book = chapter4.main(["--out", str(path), "--iterations", "3", "--seeds", "1"])
    out = capsys.readouterr().out
    assert book.agreements == AGREEMENTS
    assert book.errata == ERRATA
    # the Dec-Tiger values the code computes (published: -4, 5.19, 4.80)
    for value in ("-4.0000", "5.1908", "4.8028"):
        assert value in out
    assert "horizon 5 is out of reach" in out  # without clustering
    # the experiment's table comes out of the runs, one row per setting
    for setting in ("random", "global", "local", "local+comm"):
        assert any(line.split()[:1] == [setting] for line in out.splitlines())
    rows = recording_rows(path)
    assert rows["/belief/cells"] == 1  # the grid, static; b_0 .. b_6 fill it step by step
    assert rows["/belief/true_state"] == 7
    assert rows["/box_pushing/robots"] >= 2
    assert rows["/belief/fill"] == 7 + 1 and rows["/belief/labels"] == 7  # + its placement
    # the learning curves: static titled plots (seen on the step timeline), 400 updates a seed
    (strips,) = [
        row
        for chunk in RrdReader(str(path)).stream().to_chunks()
        if str(chunk.entity_path) == "/dec_tiger/h4/series/seed_0"
        for row in chunk.to_record_batch().column("LineStrips2D:strips").to_pylist()
    ]
    assert len(strips[0]) == 400 and rows["/dec_tiger/h3/series/seed_2"] == 1
    assert rows["/dec_tiger/h4/series/optimum"] == 1 and rows["/dec_tiger/h4/legend"] == 1
    assert rows["/training/series/local_comm"] == 1  # the mean over seeds, smoothed
    assert rows["/description"] == 1


def test_box_pushing_curves_are_the_mean_over_seeds_smoothed():
    import numpy as np

    a, b = np.arange(8.0), np.arange(10.0) ** 2
    got = chapter4._smoothed_mean([a, b])
    mean = (a + b[:8]) / 2  # cut to the shortest run
    k = chapter4.SMOOTHING
    want = [mean[max(0, i + 1 - k) : i + 1].mean() for i in range(8)]
    assert got == pytest.approx(want)
