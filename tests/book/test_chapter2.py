"""book/chapter2.py: every worked example is checked, the errata are exactly the known ones, and
the Rerun recording holds the sampled images and the falling error."""

import book.chapter2 as chapter2
from book.common import recording_rows


def test_chapter2_checks_errata_and_recording(tmp_path, capsys):
    out = tmp_path / "chapter2.rrd"
    book = chapter2.main(["--out", str(out), "--sweeps", "40", "--seed", "1"])
    text = capsys.readouterr().out
    assert "406740" in text and "0.983429" in text
    # Figure 2.3's three wrong rows, its sum, its P(1,1,1), and the MRF-properties sentence.
    assert book.errata == [
        "phi(A=1, B=0, C=0) = phi(a,b) phi(a,c) phi(b,c)",
        "phi(A=1, B=0, C=1) = phi(a,b) phi(a,c) phi(b,c)",
        "phi(A=0, B=1, C=1) = phi(a,b) phi(a,c) phi(b,c)",
        "Z of Figure 2.3's table (report: same distribution, Z = 406740)",
        "P(1,1,1) under Figure 2.3 (report: the same ~0.9834)",
        "P(0000)=P(1111)=1/2 on A-B, C-D is an MRF (Def. 2.5) with the global property",
    ]
    assert book.agree >= 14
    rows = recording_rows(out)
    for model in ("ising", "pixel"):
        assert rows[f"/{model}/sample/image"] == 40
        assert rows[f"/{model}/estimate/image"] == 40
        assert rows[f"/{model}/exact/image"] == 1
        assert rows[f"/errors/series/{model}"] == 1  # the error curve: one static strip
        for panel in ("sample", "estimate", "exact"):
            assert rows[f"/{model}/{panel}/title"] == 1  # every image is titled
    assert rows["/pixel/clean/image"] == 1 and rows["/pixel/noisy/image"] == 1
    assert rows["/pixel/scale"] == 1 and rows["/description"] == 1
    # Figure 2.1: three countries, three wars
    assert rows["/figure_2_1/nodes"] == 1 and rows["/figure_2_1/edges"] == 1


def test_sampling_error_falls_towards_the_exact_marginals(tmp_path):
    errors = chapter2.record_sampling(tmp_path / "r.rrd", sweeps=200, seed=0)
    for model in ("ising", "pixel"):
        assert errors[model] < 0.1 < errors[f"{model}_first"]
    assert errors["denoised_accuracy"] > errors["noisy_accuracy"]
