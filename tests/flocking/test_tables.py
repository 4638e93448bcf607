"""flocking.tables and flocking.evaluate: learned rows come from evaluation runs of checkpoints;
jobs run in-process or as Ray tasks with the same results."""

from __future__ import annotations

import json

import pytest
import torch

from flocking import evaluate as evaluate_cli
from flocking import tables
from flocking.tables import Method

TINY = (
    "--scheme",
    "gibbs",
    "--policy",
    "attention",
    "--episode-length",
    "20",
    "--hidden",
    "16",
    "--embed-dim",
    "8",
    "--checkpoint-every",
    "1",
    "--ppo",
    "n_steps=10",
    "n_minibatches=2",
    "update_epochs=1",
)


def tiny_method(seeds=(0, 1)) -> Method:
    return Method("Tiny PPO-AA", TINY, seeds=seeds, train_on=((3, 2),))


def test_learned_rows_are_evaluations_of_the_checkpoints(tmp_path, capsys):
    m = tiny_method(seeds=(0,))
    tables.train_jobs((m,), str(tmp_path), budget=20 * 3 * 2, envs=2)  # one round
    run = tmp_path / m.run_name(0)
    assert (run / "policy.pt").exists()
    rows, notes = tables.evaluate_runs((m,), tmp_path, ((3, 2), (4, 1)), episodes=2, steps=50)
    assert [(r.method, r.n_agents, r.n_obstacles, r.episodes) for r in rows] == [
        ("Tiny PPO-AA", 3, 2, 2),
        ("Tiny PPO-AA", 4, 1, 2),  # a shared policy drives other flock sizes
    ]
    assert "trained on (3, 2), seeds [0]" in notes["Tiny PPO-AA"]
    # the same numbers as evaluating the checkpoint directly
    actor, _ = evaluate_cli.actor_for_run(run)
    from flocking.config import FlockingConfig
    from flocking.evaluation import rollout

    direct = rollout(actor, FlockingConfig(n_agents=3, n_obstacles=2), 2, steps=50)
    assert rows[0].success_mean == pytest.approx(float(direct.success.mean()))
    assert rows[0].order_mean == pytest.approx(float(direct.order.nanmean()))
    # the evaluate command prints the same table cells and records an episode
    code = evaluate_cli.main(
        [
            "--run",
            str(run),
            "--episodes",
            "2",
            "--configs",
            "3,2",
            "--record",
            "4,1",
            "--record-steps",
            "5",
            "--no-controllers",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0 and "tracking distance" in out and "recorded" in out
    assert (run / "episode.rrd").stat().st_size > 0
    with pytest.raises(FileNotFoundError, match="policy.pt is missing"):
        tables.evaluate_runs((tiny_method(seeds=(5,)),), tmp_path, ((3, 2),), episodes=1)


def test_ray_tasks_equal_in_process_runs(tmp_path):
    ray = pytest.importorskip("ray")
    m = tiny_method()
    budget = 20 * 3 * 2  # one round of episodes: two iterations
    tables.train_jobs((m,), str(tmp_path / "local"), budget=budget, envs=2)
    try:
        tables.train_jobs((m,), str(tmp_path / "ray"), budget=budget, envs=2, workers=1)
    finally:
        ray.shutdown()
    for s in m.seeds:
        a = torch.load(tmp_path / "local" / m.run_name(s) / "policy.pt", weights_only=True)
        b = torch.load(tmp_path / "ray" / m.run_name(s) / "policy.pt", weights_only=True)
        for k in a["policy"]:
            assert torch.equal(a["policy"][k], b["policy"][k]), (s, k)
        assert json.loads(a["config"])["train"]["seed"] == s


def test_every_method_has_a_command_that_trains_it():
    from flocking.train import _parser, config_from_args

    for m in tables.METHODS:
        argv = m.command(0, "runs", budget=1e6, envs=8)[3:]
        cfg = config_from_args(_parser().parse_args(argv))
        assert cfg.configurations() == m.train_on and cfg.n_envs == 8
        assert cfg.agent_steps == (m.budget or 1_000_000)  # a method's own budget, or the tables'
        assert argv[argv.index("--name") + 1] == m.run_name(0)
    names = [m.run_name(s) for m in tables.METHODS for s in m.seeds]
    assert len(set(names)) == len(names)


def test_shipped_checkpoints_match_their_commands():
    """Every learned row's checkpoint is in results/, loads, and came from its command.txt."""
    import shlex

    from flocking.train import TrainConfig, _parser, config_from_args, load_policy

    for m in tables.METHODS:
        for s in m.seeds:
            run = tables.RESULTS / m.run_name(s)
            assert (run / "policy.pt").exists(), f"{run} not shipped"
            argv = shlex.split((run / "command.txt").read_text())
            assert argv[:3] == ["python", "-m", "flocking.train"]
            cfg = config_from_args(_parser().parse_args(argv[3:]))
            _, desc = load_policy(run)
            # a run from before a setting existed ran with its default (TrainConfig.from_dict)
            assert TrainConfig.from_dict(desc["train"]).to_dict() == cfg.to_dict(), run
            assert (run / "metrics.csv").read_text().startswith("iteration,agent_steps")


def test_the_cli_refuses_methods_and_configs_that_select_nothing(capsys):
    """Issue 24: --methods matching no method exited 0 with the controllers only; --configs 10
    said "not enough values to unpack". Both are refused before any evaluation, by name."""
    with pytest.raises(SystemExit) as e:
        tables.main(["--methods", "nomatch"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--methods 'nomatch' matches no method" in err and "Residual Reynolds" in err
    with pytest.raises(SystemExit) as e:
        tables.main(["--configs", "10"])
    assert "--configs" in str(e.value) or "--configs" in capsys.readouterr().err
