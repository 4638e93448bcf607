"""book/chapter5.py: the checks run, the errata are exactly the known ones, Figure 5.2 is written."""

import book.chapter5 as chapter5
from book.common import recording_rows

AGREEMENTS = [
    "delta_p",
    "delta_d",
    "desired distance d_r",
    "LIDAR rays, range",
    "1. argmin_d psi_d(d)",
    "2. psi_d(d_r) = -c_p1",
    "3. psi_d(d_r - eps) > psi_d(d_r + eps) for all eps in (0, d_r)",
    "  the same inequality at x = 1",
    "p_ji = p_j - p_i",
    "|p_ji|^2",
    "psi_o = 0 for d_oi > d_or (the first case)",
    "E_p at the desired spacing (6 robots) = -c_p1 |V|",
    "Ê_p at the desired spacing = -c_p1 |V|",
    "E_p with a 7th, isolated robot = -c_p1 |V|",
]
ERRATA = [
    "delta_c (R^c = -delta_c * #rays touching, delta_c > 0)",
    "Prop. 5.2's minimum -c_p1 |V| with N_i as printed (self-edges (i, i))",
    "proof of 3: 'e^x - 1 > 1 - e^-x iff x > 0': holds at x = -1",
    "proof of 3: psi_p|d_r - eps = c_p1 [1 - exp(c_p2 eps)]^2 - c_p1 (closing at 1 m/s)",
    "'energy increases sharply as robots close in': psi_d(0) > psi_d(far)",
    "v_ji = v_j - v_i",
    "v_ji . p_ji",
    "psi_v / c_v (3 s.f.)",
    "'the relative velocity points along the relative position'",
    "psi_o > 0 'for d_oi > d_or, however' (the second case as printed)",
    "psi_b, heading at an obstacle 0.1 m away at 1 m/s: v_oi 'the relative position'",
    "one joint o maximises r_1 and r_2 at once",
    "Ê_p with a 7th, isolated robot = -c_p1 |V| (the proposition)",
    "E_p (5.1) with no edges: the code's value vs |V| / |E| * sum as printed",
    "v_ji . p_ji > 0: |p_ji| after dt = 0.1 below d_r ('move towards one another')",
    "v_ji . p_ji = 0: |p_ji| after 1 s, v_ji held ('kept constant')",
]


def test_chapter5_checks_and_errata(tmp_path, capsys):
    out = tmp_path / "figure_5_2.rrd"
    book = chapter5.main(["--out", str(out)])
    text = capsys.readouterr().out
    assert "0.463" in text and "-3.19" in text
    # the new rows' computed values: e^x - 1 and 1 - e^-x at x = -1, |p| after the two motions
    assert "-0.632" in text and "-1.718" in text
    assert "0.6 -> 0.6100" in text and "computed 0.781" in text
    # Every check pinned: one that turns into an ERRATUM (or back), or is dropped, fails here.
    assert book.agreements == AGREEMENTS
    assert book.errata == ERRATA
    assert book.agree == len(AGREEMENTS) == 14
    rows = recording_rows(out)
    assert rows["/figure_5_2/series/psi_d"] == 1 and rows["/description"] == 1
