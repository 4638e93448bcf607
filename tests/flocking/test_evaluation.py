"""flocking.evaluation: the one rollout path, tracking distance against a loop, the tables."""

from __future__ import annotations

import math

import pytest
import torch

from flocking.config import FlockingConfig
from flocking.controllers import Reynolds
from flocking.evaluation import (
    EVALUATION_SEED,
    ControllerActor,
    Evaluation,
    evaluate,
    format_table,
    rollout,
    tracking_distance,
)


def test_tracking_distance_matches_loop():
    g = torch.Generator().manual_seed(0)
    p = torch.randn(3, 7, 4, 2, generator=g)
    c = torch.randn(3, 7, 2, generator=g)
    got = tracking_distance(p, c)
    for e in range(3):
        ds = [
            math.dist(p[e, t, i].tolist(), c[e, t].tolist()) for t in range(3, 7) for i in range(4)
        ]
        assert got[e].item() == pytest.approx(sum(ds) / len(ds), rel=1e-5)
    with pytest.raises(ValueError, match="positions"):
        tracking_distance(p, c[:, :3])


class Still:
    """Zero acceleration: never collides (robots spawn apart), never moves."""

    def __call__(self, positions, velocities, obstacles, target_position, target_velocity):
        return torch.zeros_like(positions)


def test_standing_still_is_safe_but_far_from_the_target():
    cfg = FlockingConfig(n_agents=4, n_obstacles=3)
    m = rollout(ControllerActor(Still()), cfg, 2, steps=30)
    assert torch.equal(m.success, torch.ones(2))
    assert (m.tracking > 4.0).all()  # robots spawn 4.5 m or more from the target
    r = rollout(ControllerActor(Reynolds.from_config(cfg)), cfg, 2, steps=30)
    assert (r.tracking < m.tracking).all()  # Reynolds heads for it


def test_every_method_meets_the_same_episodes():
    cfg = FlockingConfig(n_agents=3, n_obstacles=2)
    seen = []

    def record(t, env, obs, actions, rewards, info):
        if t == 0:
            seen.append(env.world.obstacles.clone())

    rollout(ControllerActor(Still()), cfg, 2, steps=3, on_step=record)
    rollout(ControllerActor(Reynolds.from_config(cfg)), cfg, 2, steps=3, on_step=record)
    assert torch.equal(seen[0], seen[1])
    rollout(ControllerActor(Still()), cfg, 2, steps=3, seed=EVALUATION_SEED + 1, on_step=record)
    assert not torch.equal(seen[0], seen[2])


def test_evaluate_pools_seeds_and_formats_three_tables():
    a = ControllerActor(Still())
    res = evaluate({"still": [a, a]}, ((3, 1),), episodes=2, steps=5)
    (r,) = res
    assert (r.method, r.episodes, r.seeds, r.success_mean) == ("still", 4, 2, 1.0)
    text = format_table(res, notes={"still": "no training"})
    assert "tracking distance" in text and "still: no training" in text
    assert "2 episodes of 5 steps per cell and seed" in text
    old = Evaluation("X", 5, 10, 1, 3, 1.0, 0.0, 0.5, 0.0)  # no tracking: printed as "-"
    assert "0.79 ± 0.05" in format_table([old])


# ---------------------------------------------------------------- issue 21: the statistics
def test_bootstrap_interval_covers_the_mean_as_often_as_it_claims():
    """Frequentist check on a known distribution: of 200 samples of 30 Bernoulli(0.7) episodes,
    the 95 % interval holds 0.7 in about 95 % (binomial 95 % band for 200 trials: 178-196)."""
    import numpy as np

    from flocking.evaluation import bootstrap_ci

    rng = np.random.default_rng(0)
    hits = 0
    for k in range(200):
        lo, hi = bootstrap_ci(rng.random(30) < 0.7, resamples=2000, seed=k)
        hits += lo <= 0.7 <= hi
    assert 178 <= hits <= 198


def test_bootstrap_interval_is_seeded_and_handles_constants_and_nans():
    from flocking.evaluation import bootstrap_ci

    x = [[0.1, 0.4, 0.9, 0.3], [0.2, 0.5, 0.8, float("nan")]]
    assert bootstrap_ci(x) == bootstrap_ci(x)
    assert bootstrap_ci([1.0] * 7) == (1.0, 1.0)
    assert all(math.isnan(b) for b in bootstrap_ci([float("nan")] * 3))
    lo, hi = bootstrap_ci(x)
    assert 0.1 <= lo < hi <= 0.9
    with pytest.raises(ValueError, match="multiple of 500"):
        bootstrap_ci(x, resamples=10)


def test_paired_difference_sees_a_small_shift_that_unpaired_intervals_miss():
    """Episodes differ a lot among themselves, the methods little on each: pairing is what
    makes the difference significant."""
    import numpy as np

    from flocking.evaluation import bootstrap_ci, paired_difference

    rng = np.random.default_rng(1)
    ref = rng.random(20)
    better = ref + 0.02 + 0.005 * rng.standard_normal(20)
    m, lo, hi = paired_difference(better, ref)
    assert lo > 0 and abs(m - 0.02) < 0.005
    a, b = bootstrap_ci(better), bootstrap_ci(ref)
    assert a[0] < b[1]  # the unpaired intervals overlap
    m, lo, hi = paired_difference(np.stack([ref, ref]), ref)  # two seeds equal to the reference
    assert (m, lo, hi) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="same episodes"):
        paired_difference(ref, ref[:5])


def test_tables_mark_rows_better_or_worse_than_reynolds_on_the_same_episodes():
    """compare() pairs rows with Reynolds by episode; ▲ / ▼ follow each metric's direction
    (tracking: lower is better)."""
    import dataclasses

    from flocking.evaluation import EpisodeMetrics, compare, summarise

    g = torch.Generator().manual_seed(0)

    def metrics(shift: float) -> EpisodeMetrics:
        base = torch.rand(20, generator=torch.Generator().manual_seed(9)) * 0.5
        noise = 1e-3 * torch.randn(20, generator=g)
        return EpisodeMetrics(
            torch.ones(20),
            base + shift + noise,
            1.0 + base + shift + noise,  # tracking grows with the shift: worse
            torch.zeros(20),
            base + 0.4,
            torch.zeros(20),
            torch.ones(20),
            torch.zeros(20),
        )

    reference = metrics(0.0)
    rows = [
        summarise("Reynolds", 5, 10, [reference], 50),
        summarise("Up", 5, 10, [metrics(0.05), metrics(0.06)], 50),
        summarise("Same", 5, 10, [reference], 50),  # the very same episodes: no mark
    ]
    out = compare(rows)
    up, same = out[1], out[2]
    assert up.reference == "Reynolds" and up.vs["order"][1] > 0 and up.vs["tracking"][1] > 0
    assert same.vs["order"] == (0.0, 0.0, 0.0)
    text = format_table(out)
    order_line = next(line for line in text.splitlines() if line.startswith("Up"))
    assert order_line.rstrip().endswith("▲")
    same_line = next(line for line in text.splitlines() if line.startswith("Same"))
    assert "▲" not in same_line and "▼" not in same_line
    tracking_lines = text.split("tracking distance")[1].splitlines()
    assert next(line for line in tracking_lines if line.startswith("Up")).rstrip().endswith("▼")
    assert "cohesion" in text and "heading change" in text
    # a row on other episodes cannot be paired
    other = dataclasses.replace(rows[1], values={k: [v[0][:5]] for k, v in rows[1].values.items()})
    with pytest.raises(ValueError, match="do not share"):
        compare([rows[0], other])
