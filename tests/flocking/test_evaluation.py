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
