"""book/chapter6.py: every metric and target check pinned; the controllers' table is printed."""

import pytest

import book.chapter6 as chapter6

AGREEMENTS = [
    "Phi_s, 5 robots, one collides (Def. 6.1)",
    "Phi_order, all headings equal (Def. 6.2)",
    "Phi_order, two robots head-on",
    "Phi_order, at right angles (cos 90° = 0)",
    *(
        f"({n} robots, {o} obstacles): success rate = (n - 1) / n, one crash"
        for n, o in [(5, 10), (5, 20), (5, 50), (10, 10), (10, 20), (10, 50), (30, 50)]
    ),
    "target x after T = 500 steps with drag: the integrator here = flocking.world's",
]
ERRATA = [
    "Phi_order (Def. 6.2), one robot with no neighbour: the code vs as printed",
    "read literally (no drag): the target stays in the arena |x| <= 7.5 for T = 500 steps",
]


def test_chapter6_checks_and_table(capsys):
    book = chapter6.main(["--episodes", "1", "--steps", "4"])
    text = capsys.readouterr().out
    # Every check pinned: one that turns into an ERRATUM (or back), or is dropped, fails here.
    assert book.agreements == AGREEMENTS
    assert book.errata == ERRATA
    assert book.agree == len(AGREEMENTS) == 12
    assert "after 87 steps" in text  # the literal reading leaves the arena
    assert "counts them as 0 (isolated='zero': 0.4714)" in text
    for header in ("flocking order (Table 6.1)", "success rate (Table 6.2)"):
        assert header in text
    for n, o in [(5, 10), (5, 20), (5, 50), (10, 10), (10, 20), (10, 50), (30, 50)]:
        assert f"({n}, {o})" in text
    assert text.count("Reynolds") >= 2 and text.count("Olfati-Saber") >= 2


def test_figure_6_1_learning_curves_from_the_shipped_runs(tmp_path):
    """Each method's curve is the mean over its seeds of metrics.csv's logged mean_return, per
    training configuration (checked against a plain csv reading), and every plot is recorded."""
    import csv

    import numpy as np

    from book.common import recording_rows
    from flocking.tables import METHODS, RESULTS

    curves = chapter6.learning_curves(RESULTS)
    tuned = next(m for m in METHODS if m.name == "Simple method (ours, tuned)")
    seeds, per_config = curves[tuned.name]
    assert seeds == len(tuned.seeds) == 3
    returns = []
    for s in tuned.seeds:
        with open(RESULTS / tuned.run_name(s) / "metrics.csv") as f:
            rows = [r for r in csv.DictReader(f) if (r["robots"], r["obstacles"]) == ("30", "50")]
        returns.append([float(r["mean_return"]) for r in rows if r["mean_return"] != "nan"])
    n = min(map(len, returns))
    steps, mean = per_config[30, 50]
    assert len(mean) == n > 10
    assert mean == pytest.approx(np.mean([r[:n] for r in returns], axis=0))
    assert (np.diff(steps) > 0).all()

    path = chapter6.learning_curves_recording(tmp_path / "figure_6_1.rrd")
    rows = recording_rows(path)
    for scheme, prefix in (("simple", "Simple method"), ("gibbs", "PPO-AA")):
        methods = [m for m in METHODS if m.name.startswith(prefix)]  # Figure 6.1's two rows
        for n_robots, n_obstacles in ((10, 20), (30, 50)):
            plot = f"/figure_6_1/{scheme}_{n_robots}_{n_obstacles}"
            assert rows[f"{plot}/axes/titles"] == 1
            for m in methods:
                assert rows[f"{plot}/series/{m.run_name(0)[:-3]}"] == 1
    assert rows["/description"] == 1
