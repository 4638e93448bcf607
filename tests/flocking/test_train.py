"""flocking.train: a killed run resumes to the same numbers, checkpoints of other runs are refused,
a non-finite loss stops the run and keeps the last good checkpoint, evaluation seeds stay apart."""

from __future__ import annotations

import json

import pytest
import torch

from flocking.evaluation import EVALUATION_SEED
from flocking.train import EpisodeMetricsEnv, TrainConfig, load_policy, train, train_seed
from rl.ppo import PPO, NonFiniteLossError


def tiny(**kw) -> TrainConfig:
    base = dict(
        scheme="gibbs",
        policy="attention",
        agents=3,
        obstacles=2,
        n_envs=2,
        episode_length=20,
        agent_steps=3 * 2 * 20 * 3,  # three rounds of episodes
        checkpoint_every=1,
        hidden=(16,),
        embed_dim=8,
        ppo=dict(n_steps=10, n_minibatches=2, update_epochs=2),
    )
    base.update(kw)
    return TrainConfig(**base)


def _quiet(_: str) -> None:
    pass


def strip(rows):
    return [{k: v for k, v in r.items() if k not in ("wall_s", "agent_steps_per_s")} for r in rows]


@pytest.mark.parametrize("policy", ["attention", "mlp"])
def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path, policy):
    cfg = tiny(policy=policy, scheme="gibbs" if policy == "attention" else "simple")
    train(cfg, tmp_path / "a", log=_quiet)
    train(cfg, tmp_path / "b", log=_quiet, stop_after=3)  # killed after iteration 3 (ckpt at 2)
    assert not (tmp_path / "b" / "policy.pt").exists()
    train(cfg, tmp_path / "b", log=_quiet)  # the same command again resumes
    pa, _ = load_policy(tmp_path / "a")
    pb, desc = load_policy(tmp_path / "b")
    for (k, x), (_, y) in zip(pa.state_dict().items(), pb.state_dict().items(), strict=True):
        assert torch.equal(x, y), k
    ra = (tmp_path / "a" / "metrics.csv").read_text().splitlines()
    rb = (tmp_path / "b" / "metrics.csv").read_text().splitlines()
    assert len(ra) == len(rb) == 7  # header + 6 iterations
    ca = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)
    cb = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)
    assert strip(json.loads(ca["rows"])) == strip(json.loads(cb["rows"]))
    assert desc["train"]["policy"] == policy
    assert (tmp_path / "a" / "training.rrd").stat().st_size > 0


def test_checkpoint_of_another_configuration_is_refused(tmp_path):
    train(tiny(), tmp_path / "r", log=_quiet, stop_after=2)
    other = tiny(ppo=dict(n_steps=10, n_minibatches=2, update_epochs=2, ent_coef=0.5))
    with pytest.raises(ValueError, match=r"another configuration.*ppo\.ent_coef"):
        train(other, tmp_path / "r", log=_quiet)


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    cfg = tiny()
    original = PPO.update
    calls = {"n": 0}

    def update(self, rollout):
        calls["n"] += 1
        if calls["n"] == 3:
            raise NonFiniteLossError("loss is nan")
        return original(self, rollout)

    monkeypatch.setattr(PPO, "update", update)
    said = []
    with pytest.raises(NonFiniteLossError):
        train(cfg, tmp_path / "r", log=said.append)
    assert "stopped at iteration 2" in said[-1] and "checkpoint.pt" in said[-1]
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    assert ckpt["trainer"]["iteration"] == 2


def test_training_seeds_never_reach_evaluation_seeds():
    assert train_seed(99, 9_999) < EVALUATION_SEED
    with pytest.raises(ValueError, match="evaluation seeds"):
        TrainConfig(seed=100)
    with pytest.raises(ValueError, match="too many episodes"):
        train_seed(0, 10_000)


def test_episode_metrics_match_the_evaluation_definitions():
    """The training-time metrics of one episode equal flocking.evaluation's on the same steps."""
    from flocking.config import FlockingConfig
    from flocking.env import FlockingEnv
    from flocking.evaluation import tracking_distance
    from flocking.metrics import flocking_order, success_rate

    cfg = FlockingConfig(
        n_agents=3, n_obstacles=2, episode_length=20, agent_spawn_y=(-0.5, 0.5)
    )  # spawned close together, so robots have neighbours
    env = EpisodeMetricsEnv(FlockingEnv(cfg, 2, seed=0))
    env.reset(seed=3)
    g = torch.Generator().manual_seed(0)
    col, vel, nb, pos, tgt = [], [], [], [], []
    for _ in range(cfg.episode_length):
        a = torch.randn(2, 3, 2, generator=g) * 3
        *_, info = env.step(a)
        col.append(info["collisions"].clone())
        vel.append(info["velocities"].clone())
        nb.append(info["neighbours"].clone())
        pos.append(info["positions"].clone())
        tgt.append(info["target_position"].clone())
    row = env.pop_finished()
    assert row["episodes"] == 2
    assert row["success"] == pytest.approx(float(success_rate(torch.stack(col, 1)).mean()))
    order = flocking_order(torch.stack(vel, 1), torch.stack(nb, 1))
    assert not order.isnan().any()
    assert row["order"] == pytest.approx(float(order.mean()), abs=1e-6)
    track = tracking_distance(torch.stack(pos, 1), torch.stack(tgt, 1))
    assert row["tracking"] == pytest.approx(float(track.mean()), rel=1e-5)
    assert {"term_collision", "term_tracking", "term_distance"} <= set(row)


def test_a_mix_of_flock_sizes_trains_one_shared_policy(tmp_path):
    cfg = tiny(mix=((3, 2), (5, 1)), agent_steps=2 * 20 * 4 * 2)
    train(cfg, tmp_path / "m", log=_quiet)
    rows = json.loads(torch.load(tmp_path / "m" / "checkpoint.pt", weights_only=True)["rows"])
    assert [r["robots"] for r in rows] == [3, 3, 5, 5]  # one round of each, in turn
    assert rows[-1]["agent_steps"] == 2 * (10 * 2 * 3) + 2 * (10 * 2 * 5)
    policy, desc = load_policy(tmp_path / "m")
    assert desc["train"]["mix"] == [[3, 2], [5, 1]]
    with pytest.raises(ValueError, match="shared policy"):
        tiny(mix=((3, 2),), shared=False)
