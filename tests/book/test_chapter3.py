"""book/chapter3.py runs, prints the worked examples and writes a readable Rerun recording."""

from rerun.chunk import RrdReader

import book.chapter3 as chapter3
from book.common import recording_rows

AGREEMENTS = [
    "R((2,1), down, (1,1))",
    "T((2,1) | (1,1), down)",
    "T((1,2) | (1,1), down)  (stumbling)",
    "T((1,1) | (1,1), up)  (fixed actions: off the grid)",
    "every row of T sums to 1 (both action conventions)",
    "A((1,1)), A((1,2)), A((2,1)), A((2,2))",
    "v11 equation: constant",
    "v11 equation: coefficients of v11, v21, v12",
    "v12 equation: constant",
    "v12 equation: coefficients of v12, v11, v22",
    "v21 equation: constant",
    "v21 equation: coefficients of v21, v11, v22",
    "v_pi((1, 1))  (Bellman's equation 3.1)",
    "v_pi((1, 2))  (Bellman's equation 3.1)",
    "v_pi((2, 1))  (Bellman's equation 3.1)",
    "v_pi((2, 2))  (Bellman's equation 3.1)",
    "iterative policy evaluation agrees",
    "chance of staying in the pit under pi",
    "Lemma 3.1: v = sum_a pi q",
    "Algorithm 1's g_t = sum_{k=t+1}^T gamma^(k-t-1) r_k = rl's discounted_returns",
    "value iteration gives the same policy",
    "value iteration gives the same v*",
    "log pi(a|s) = sum_{i=1}^d log N(a_i; h_i, f(h_{d+i})^2) (rl's act)",
    "Theorem 3.1 gradient = autograd of lambda^T v",
    "mu-form x sum eta = grad J (the 'proportional to')",
    "  the same, each step also ending the episode with probability 1 - gamma",
    "Algorithm 2's w <- w + a_w A grad V lowers |g - V|",
    "treasure_hunt/reinforce: greedy policy after 300 episodes = policy iteration's",
    "treasure_hunt/baseline: greedy policy after 300 episodes = policy iteration's",
]
ERRATA = [
    "that sum as printed, |-1| + |-1| - |0| + |-1|",
    "T(s'|s,a) over s' lies in",
    "v_pi((1, 1)) of the 10-step task",
    "v_pi((1, 2)) of the 10-step task",
    "v_pi((2, 1)) of the 10-step task",
    "Lemma 3.2 last line: q((1,1), down)",
    "r_T, the step onto the diamond ('R_{T+k} = 0 for k >= 0'; REINFORCE: 'r_T = 0')",
    "the report's improvement rule: argmax_a T(s*|(1,1), a), s* = argmax v",
    "log pi(a|s) as printed: means h_1..h_{d/2}, N(a_i; h_i, f(h_{d/2+i})^2)^d",
    "Def. 3.10, gamma = 0.9: mean steps at (1,1) per episode = eta((1,1)) (3.3)",
    "printed w <- w - a_w (g - V) grad V lowers |g - V| (from 1; g = 1, a_w = 0.1)",
    "'update theta via stochastic gradient descent': theta + a grad J is",
    "Algorithm 3's g at t = 0, sum_{l=t+1}^T gamma^(l-t-1) r_{l,k}, r_{t,k} stored t = 0..T-1",
]


def test_chapter3_prints_checks_and_writes_figure_3_3(tmp_path, capsys):
    path = tmp_path / "chapter3.rrd"
    book = chapter3.main(rrd_path=path, mc_episodes=200)
    out = capsys.readouterr().out
    # Example 3.2's values agree; the 10-step task and the report's typos are marked as errata
    assert "✓        v_pi((1, 1))  (Bellman's equation 3.1)" in out
    assert any("10-step task" in e for e in book.errata)
    assert any("Lemma 3.2" in e for e in book.errata)
    assert not any("Bellman's equation 3.1" in e for e in book.errata)
    assert "value iteration gives the same policy" in out
    # Every check pinned: one that turns into an ERRATUM (or back) fails here.
    assert book.agreements == AGREEMENTS
    assert book.errata == ERRATA
    assert book.agree == len(AGREEMENTS) == 29
    # the new rows' computed values: the last reward 1 (not 0), |g - V| 1 -> 1.10 under the printed
    # value update, 4.00 steps at (1,1) against eta's discounted 2.73, Algorithm 3's g 2 (not 1)
    assert "computed 1            report 0" in out and "1 -> 1.10" in out
    assert "spend 4.00 steps" in out and "computed 2            report 1" in out
    # The Example 3.1 bracket check is computed by rl's reward code: 1, against the line's 3.
    assert "computed 1            report 3" in out
    rows = recording_rows(path)
    for panel in ("uniform", "uniform_10_steps", "optimal"):
        assert rows[f"/figure_3_3/{panel}/cells"] == 1
        assert rows[f"/figure_3_3/{panel}/values"] == 1
    assert rows["/figure_3_3/optimal/policy"] == 1
    assert "/figure_3_3/uniform/policy" not in rows
    for panel in ("uniform", "uniform_10_steps", "optimal"):
        assert rows[f"/figure_3_3/{panel}/labels"] == 1 and rows[f"/figure_3_3/{panel}/title"] == 1
    labels = [
        row
        for chunk in RrdReader(str(path)).stream().to_chunks()
        if str(chunk.entity_path) == "/figure_3_3/uniform/labels"
        for row in chunk.to_record_batch().column("Points2D:labels").to_pylist()
    ]
    assert "v = -9" in labels[0] and "v = -9.5" in labels[0]  # Example 3.2's values, in the cells
    # value iteration and both learning curves: static plots (seen on any timeline), one strip
    # per series, v_0 .. v_40 in each value-iteration strip
    for s in ("11", "12", "21", "22"):
        assert rows[f"/value_iteration/series/{s}"] == 1
    strips = [
        row
        for chunk in RrdReader(str(path)).stream().to_chunks()
        if str(chunk.entity_path) == "/value_iteration/series/11"
        for row in chunk.to_record_batch().column("LineStrips2D:strips").to_pylist()
    ]
    assert len(strips[0][0]) == 41
    for task in ("treasure_hunt", "cartpole"):
        for algorithm in ("reinforce", "baseline"):
            assert rows[f"/training/{task}/series/{algorithm}"] == 1
        assert rows[f"/training/{task}/axes/titles"] == 1 and rows[f"/training/{task}/legend"] == 1
    assert rows["/description"] == 1


def test_book_records_through_the_flocking_helper():
    """One start_recording, in flocking/render.py: book.common no longer carries a copy."""
    import book.chapter2 as chapter2
    import book.common
    import flocking.render

    assert not hasattr(book.common, "start_recording")
    assert chapter2.start_recording is chapter3.start_recording is flocking.render.start_recording
