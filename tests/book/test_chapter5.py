"""book/chapter5.py: the checks run, the errata are exactly the known ones, Figure 5.2 is written."""

import book.chapter5 as chapter5
from book.common import recording_rows


def test_chapter5_checks_and_errata(tmp_path, capsys):
    out = tmp_path / "figure_5_2.rrd"
    book = chapter5.main(["--out", str(out)])
    text = capsys.readouterr().out
    assert "0.463" in text and "-3.19" in text
    assert book.errata == [
        "delta_c (R^c = -delta_c * #rays touching, delta_c > 0)",
        "'energy increases sharply as robots close in': psi_d(0) > psi_d(far)",
        "v_ji = v_j - v_i",
        "v_ji . p_ji",
        "psi_v / c_v (3 s.f.)",
        "'the relative velocity points along the relative position'",
        "Ê_p with a 7th, isolated robot = -c_p1 |V| (the proposition)",
    ]
    assert book.agree == 12
    rows = recording_rows(out)
    assert rows["/figure_5_2/series/psi_d"] == 1 and rows["/description"] == 1
