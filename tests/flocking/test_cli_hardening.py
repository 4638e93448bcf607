"""Issue 24, the flocking parts: bad input to the controllers, FlockingConfig, FlockingEnv and the
command lines of training and evaluation is refused with an error naming the problem (never a
silent wrong number, never a raw torch error), and a finished run is never silently mixed with
another one's files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from flocking.config import FlockingConfig
from flocking.controllers import OlfatiSaber, Reynolds
from flocking.env import FlockingEnv

# ------------------------------------------------------------------ controllers and FlockingConfig


def _state(E: int = 2, N: int = 3, O: int = 2) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        "positions": torch.rand(E, N, 2, generator=g),
        "velocities": torch.rand(E, N, 2, generator=g) - 0.5,
        "obstacles": torch.rand(E, O, 2, generator=g) + 2.0,
        "target_position": torch.zeros(E, 2),
        "target_velocity": torch.zeros(E, 2),
    }


@pytest.mark.parametrize("make", [Reynolds, OlfatiSaber])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
@pytest.mark.parametrize(
    "name", ["positions", "velocities", "obstacles", "target_position", "target_velocity"]
)
def test_controllers_refuse_non_finite_inputs_naming_them(make, bad, name):
    controller = make.from_config(FlockingConfig())
    state = _state()
    state[name].view(-1)[1] = bad
    with pytest.raises(ValueError, match=rf"finite.*'{name}'"):
        controller(**state)


def test_controllers_still_act_on_finite_inputs_without_obstacles():
    state = _state(O=0)
    a = Reynolds.from_config(FlockingConfig(n_obstacles=0))(**state)
    assert a.shape == (2, 3, 2) and bool(torch.isfinite(a).all())


@pytest.mark.parametrize("bad", [2.5, "3", True, None])
def test_spawn_max_rounds_must_be_an_int(bad):
    with pytest.raises(ValueError, match="spawn_max_rounds must be an int"):
        FlockingConfig(spawn_max_rounds=bad)


def test_spawn_max_rounds_must_be_at_least_one():
    with pytest.raises(ValueError, match="spawn_max_rounds must be >= 1"):
        FlockingConfig(spawn_max_rounds=0)


# ------------------------------------------------------------------ FlockingEnv


def test_cuda_without_cuda_is_refused_clearly(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for device in ("cuda", "cuda:0", torch.device("cuda")):
        with pytest.raises(ValueError, match="CUDA is not available"):
            FlockingEnv(device=device)


@pytest.mark.parametrize("device", ["meta", "gpu"])
def test_devices_without_data_or_unknown_are_refused(device):
    with pytest.raises(ValueError, match=f"device '{device}'"):
        FlockingEnv(device=device)


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_actions_on_the_meta_device_are_refused(reward):
    env = FlockingEnv(FlockingConfig(n_agents=3, n_obstacles=1), 2, reward, seed=0)
    env.reset(seed=0)
    shape = (2, 3) if env.discrete else (2, 3, 2)
    dtype = torch.long if env.discrete else torch.float32
    with pytest.raises(ValueError, match="actions are on the meta device"):
        env.step(torch.zeros(shape, dtype=dtype, device="meta"))


def _gibbs_env() -> FlockingEnv:
    env = FlockingEnv(FlockingConfig(n_agents=3, n_obstacles=1), 2, "gibbs", seed=0)
    env.reset(seed=0)
    return env


def test_numpy_action_distributions_are_accepted_like_tensors():
    a, b = _gibbs_env(), _gibbs_env()
    idx = np.array([[0, 1, 2], [3, 4, 5]])
    dists = np.random.default_rng(0).dirichlet(np.ones(a.n_actions), size=(2, 3))
    obs_a, rew_a, *_ = a.step(idx, dists)
    obs_b, rew_b, *_ = b.step(torch.from_numpy(idx), torch.from_numpy(dists))
    assert torch.equal(rew_a, rew_b)
    for key in obs_a:
        assert torch.equal(obs_a[key], obs_b[key]), key


def test_bad_numpy_action_distributions_are_refused_by_name():
    env = _gibbs_env()
    idx = np.zeros((2, 3), dtype=np.int64)
    with pytest.raises(ValueError, match="action_distributions must have shape"):
        env.step(idx, np.ones((2, 3, 1)))
    with pytest.raises(ValueError, match="action_distributions must be a numeric array"):
        env.step(idx, np.full((2, 3, env.n_actions), None, dtype=object))
    with pytest.raises(TypeError, match="action_distributions must be a torch.Tensor or numpy"):
        env.step(idx, [[0.5, 0.5]])
    meta = torch.zeros(2, 3, env.n_actions, device="meta")
    with pytest.raises(ValueError, match="action_distributions are on the meta device"):
        env.step(idx, meta)


# ------------------------------------------------------------------ flocking.train's arguments


def _train_cli(argv: list[str], capsys) -> str:
    """flocking.train's main on argv; asserts an argparse-style refusal (exit 2, one error line)
    before any training, and returns that line."""
    from flocking import train as train_module

    with pytest.raises(SystemExit) as info:
        train_module.main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("python -m flocking.train: error: "), err
    assert not any(line.startswith("Traceback") for line in err)
    return err[-1]


@pytest.fixture
def no_training(monkeypatch):
    """flocking.train.train replaced by a failure: a refusal must come before any work."""
    from flocking import train as train_module

    def refuse(*_, **__):
        raise AssertionError("training started")

    monkeypatch.setattr(train_module, "train", refuse)


@pytest.mark.parametrize("name", ["../x", "a/b", "..", ".", "/tmp/x", "", "a\0b"])
def test_train_refuses_names_that_leave_runs(tmp_path, capsys, no_training, name):
    line = _train_cli(["--runs", str(tmp_path / "runs"), "--name", name], capsys)
    assert "--name must be one plain directory name" in line
    assert not (tmp_path / "x").exists() and not (tmp_path / "runs").exists()


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "2.5", "0", "abc"])
def test_train_refuses_agent_steps_that_are_not_a_whole_budget(
    tmp_path, capsys, no_training, value
):
    line = _train_cli(["--runs", str(tmp_path), f"--agent-steps={value}"], capsys)
    assert "--agent-steps" in line and repr(value) in line


def test_train_takes_agent_steps_in_float_notation():
    from flocking.train import _parser, config_from_args

    assert (
        config_from_args(_parser().parse_args(["--agent-steps", "2e7"])).agent_steps == 20_000_000
    )


@pytest.mark.parametrize(
    ("item", "key"),
    [
        ("learning_rate=abc", "learning_rate"),
        ("learning_rate=nan", "learning_rate"),
        ("learning_rate=inf", "learning_rate"),
        ("learning_rate=-1", "learning_rate"),
        ("anneal_lr=true", "anneal_lr"),
        ("anneal_lr=1", "anneal_lr"),
        ("n_steps=2.5", "n_steps"),
        ("n_steps=0", "n_steps"),
        ("gamma=1.5", "gamma"),
        ("target_kl=abc", "target_kl"),
    ],
)
def test_train_refuses_bad_ppo_values_naming_flag_and_key(tmp_path, capsys, no_training, item, key):
    line = _train_cli(["--runs", str(tmp_path), "--ppo", item], capsys)
    assert "--ppo" in line and key in line


def test_train_ppo_values_are_typed_by_the_field():
    from flocking.train import _parse_ppo

    assert _parse_ppo(["learning_rate=1", "anneal_lr=False", "n_steps=50", "target_kl=None"]) == {
        "learning_rate": 1.0,
        "anneal_lr": False,
        "n_steps": 50,
        "target_kl": None,
    }
    assert isinstance(_parse_ppo(["learning_rate=1"])["learning_rate"], float)


@pytest.mark.parametrize("mix", ["10,20 abc", "10,x", "10,20,30", "0,5"])
def test_train_refuses_a_bad_mix(tmp_path, capsys, no_training, mix):
    line = _train_cli(["--runs", str(tmp_path), "--mix", mix], capsys)
    assert "mix" in line


def test_train_refuses_cuda_without_cuda(tmp_path, capsys, no_training, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    line = _train_cli(["--runs", str(tmp_path), "--device", "cuda"], capsys)
    assert "CUDA is not available" in line


@pytest.mark.parametrize(
    "argv",
    [
        ["--agents", "0"],
        ["--envs", "0"],
        ["--seed", "100"],
        ["--base", "reynolds"],  # a residual policy needs the MLP
        ["--residual-bound", "nan"],
        ["--independent", "--mix", "3,2 5,2"],
        ["--gibbs", "c_t2=nan"],
        ["--threads", "0"],
        ["--overwrite"],  # only with --fresh
        # refused inside train() before, after the run directory was made
        ["--hidden", "0"],
        ["--episode-length", "7"],  # n_steps = 100 does not divide it
        ["--gibbs", "form=xyz"],
        ["--mix", "3,1 20,5000"],  # 5000 obstacles do not fit the arena
        ["--agent-steps", "1e30"],  # more rounds of episodes than a seed has (after hours)
    ],
)
def test_train_config_refusals_are_one_argparse_line(tmp_path, capsys, no_training, argv):
    _train_cli(["--runs", str(tmp_path / "runs"), *argv], capsys)
    assert not (tmp_path / "runs").exists()


def test_train_refuses_runs_that_is_a_file(tmp_path, capsys, no_training):
    (tmp_path / "f").write_text("")
    line = _train_cli(["--runs", str(tmp_path / "f")], capsys)
    assert "is not a directory" in line


# ------------------------------------------------------------------ runs: lost work, damage

TINY = dict(
    scheme="gibbs",
    policy="attention",
    agents=3,
    obstacles=2,
    n_envs=2,
    episode_length=20,
    agent_steps=2 * 20 * 3,  # one round of episodes: two iterations
    checkpoint_every=1,
    hidden=(16,),
    embed_dim=8,
    ppo=dict(n_steps=10, n_minibatches=2, update_epochs=1),
)


def _tiny(**kw):
    from flocking.train import TrainConfig

    return TrainConfig(**{**TINY, **kw})


def _tiny_argv(seed: int) -> list[str]:
    return [
        "--agents", "3", "--obstacles", "2", "--envs", "2", "--episode-length", "20",
        "--agent-steps", "120", "--checkpoint-every", "1", "--hidden", "16", "--embed-dim", "8",
        "--ppo", "n_steps=10", "n_minibatches=2", "update_epochs=1", "--seed", str(seed),
    ]  # fmt: skip


def _quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny seed-0 run (copied per test by `run_dir`)."""
    from flocking.train import train

    out = tmp_path_factory.mktemp("finished") / "r"
    train(_tiny(), out, log=_quiet)
    return out


@pytest.fixture
def run_dir(finished, tmp_path):
    import shutil

    return Path(shutil.copytree(finished, tmp_path / "runs" / "r"))


def test_train_cli_matches_the_tiny_config():
    from flocking.train import _parser, config_from_args

    assert config_from_args(_parser().parse_args(_tiny_argv(0))) == _tiny()


def test_fresh_refuses_a_finished_run(run_dir, capsys):
    from flocking import train as train_module

    before = (run_dir / "policy.pt").read_bytes()
    argv = [*_tiny_argv(1), "--runs", str(run_dir.parent), "--name", "r", "--fresh"]
    line = _train_cli(argv, capsys)
    assert "holds a finished run" in line and "--overwrite" in line
    assert (run_dir / "policy.pt").read_bytes() == before
    with pytest.raises(train_module.RunError, match="finished run"):
        train_module.train(_tiny(seed=1), run_dir, resume=False, log=_quiet)


def test_fresh_overwrite_removes_the_old_run_before_a_killed_new_one(run_dir):
    from flocking.evaluate import actor_for_run
    from flocking.train import load_policy, train

    # the new run killed after its first iteration: nothing of the old run is left to evaluate
    train(_tiny(seed=1), run_dir, resume=False, overwrite=True, log=_quiet, stop_after=1)
    assert not (run_dir / "policy.pt").exists()
    with pytest.raises(FileNotFoundError, match="policy.pt"):
        load_policy(run_dir)
    with pytest.raises(FileNotFoundError, match="policy.pt"):
        actor_for_run(run_dir)
    train(_tiny(seed=1), run_dir, log=_quiet)  # resumes the new run to its end
    _, desc = load_policy(run_dir)
    assert desc["train"]["seed"] == 1


def test_fresh_overwrite_runs_from_the_cli(run_dir, capsys):
    from flocking import train as train_module
    from flocking.train import load_policy

    argv = [*_tiny_argv(1), "--runs", str(run_dir.parent), "--name", "r", "--fresh", "--overwrite"]
    assert train_module.main(argv) == 0
    assert load_policy(run_dir)[1]["train"]["seed"] == 1


def test_a_policy_beside_another_runs_run_json_is_refused(run_dir, capsys):
    """Today's lost-work state: a killed --fresh --seed 1 run wrote its run.json beside the old
    seed-0 policy.pt; evaluation names the mismatch instead of scoring the old policy."""
    import json

    from flocking import evaluate as evaluate_module
    from flocking.train import RunError, load_policy

    desc = json.loads((run_dir / "run.json").read_text())
    desc["train"]["seed"] = 1
    (run_dir / "run.json").write_text(json.dumps(desc))
    with pytest.raises(RunError, match=r"different runs.*train\.seed: run\.json 1, policy\.pt 0"):
        load_policy(run_dir)
    with pytest.raises(RunError, match="different runs"):
        evaluate_module.actor_for_run(run_dir)
    with pytest.raises(SystemExit) as info:
        evaluate_module.main(["--run", str(run_dir), "--episodes", "1", "--record", "none"])
    assert info.value.code == 2
    assert "different runs" in capsys.readouterr().err


def _damage(path: Path, kind: str) -> None:
    data = path.read_bytes()
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "random":
        path.write_bytes(np.random.default_rng(0).bytes(len(data)))
    elif kind == "header":  # the archive's first bytes overwritten
        path.write_bytes(b"\xff" * 64 + data[64:])
    elif kind == "keyless":
        torch.save({}, path)
    elif kind == "not_a_dict":
        torch.save([1, 2, 3], path)
    elif kind == "bad_json":
        blob = torch.load(path, weights_only=True)
        key = "run" if "run" in blob else "config"
        blob[key] = "{not json"
        torch.save(blob, path)
    else:
        raise AssertionError(kind)


DAMAGE = ["empty", "truncated", "random", "header", "keyless", "not_a_dict", "bad_json"]


@pytest.mark.parametrize("kind", DAMAGE)
def test_a_damaged_checkpoint_is_named_and_points_to_fresh(run_dir, capsys, kind):
    from flocking import train as train_module

    ckpt = run_dir / "checkpoint.pt"
    _damage(ckpt, kind)
    with pytest.raises(train_module.RunError) as info:
        train_module.train(_tiny(), run_dir, log=_quiet)
    message = str(info.value)
    assert f"{ckpt} is damaged" in message and "--fresh --overwrite" in message
    assert "weights_only" not in message
    line = _train_cli([*_tiny_argv(0), "--runs", str(run_dir.parent), "--name", "r"], capsys)
    assert "checkpoint.pt is damaged" in line and "weights_only" not in line


def test_a_checkpoint_whose_trainer_state_does_not_load_is_damaged(run_dir):
    from flocking import train as train_module

    ckpt = run_dir / "checkpoint.pt"
    blob = torch.load(ckpt, weights_only=True)
    blob["trainer"] = {"nothing": 1}
    torch.save(blob, ckpt)
    with pytest.raises(train_module.RunError, match="trainer state does not load.*--fresh"):
        train_module.train(_tiny(), run_dir, log=_quiet)


@pytest.mark.parametrize("kind", [*DAMAGE, "weights"])
def test_a_damaged_policy_is_named_and_points_to_retraining(run_dir, capsys, kind):
    from flocking import evaluate as evaluate_module
    from flocking.train import RunError, load_policy

    path = run_dir / "policy.pt"
    if kind == "weights":  # weights that do not fit the policy they describe
        blob = torch.load(path, weights_only=True)
        blob["policy"].pop(next(iter(blob["policy"])))
        torch.save(blob, path)
    else:
        _damage(path, kind)
    with pytest.raises(RunError) as info:
        load_policy(run_dir)
    message = str(info.value)
    assert f"{path} is damaged" in message and "retrain" in message
    assert "weights_only" not in message
    with pytest.raises(SystemExit) as exit_info:
        evaluate_module.main(["--run", str(run_dir), "--episodes", "1", "--record", "none"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "policy.pt is damaged" in err and "Traceback" not in err


# ------------------------------------------------------------------ flocking.evaluate's arguments


@pytest.fixture
def no_evaluation(monkeypatch):
    """Evaluation replaced by failures: a refusal must come before any work."""
    from flocking import evaluate as evaluate_module

    def refuse(*_, **__):
        raise AssertionError("evaluation started")

    for name in ("evaluate", "evaluate_controllers", "actor_for_run"):
        monkeypatch.setattr(evaluate_module, name, refuse)


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--record", "abc"], "--record"),
        (["--record", "10,20 30,50"], "--record"),
        (["--record", "0,5"], "--record"),
        (["--configs", "abc"], "--configs"),
        (["--configs", "10"], "--configs"),
        (["--configs", "0,5"], "--configs"),
        (["--episodes", "0"], "--episodes"),
        (["--steps", "0"], "--steps"),
        (["--record-steps", "0"], "--record-steps"),
        (["--threads", "0"], "--threads"),
    ],
)
def test_evaluate_checks_each_argument_before_any_work(run_dir, capsys, no_evaluation, argv, flag):
    from flocking import evaluate as evaluate_module

    with pytest.raises(SystemExit) as info:
        evaluate_module.main(["--run", str(run_dir), *argv])
    assert info.value.code == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith(f"python -m flocking.evaluate: error: {flag} "), line


def test_evaluate_refuses_a_missing_run_or_policy(tmp_path, capsys, no_evaluation):
    from flocking import evaluate as evaluate_module

    for run, why in ((tmp_path / "nope", "no such directory"), (tmp_path, "no policy.pt")):
        with pytest.raises(SystemExit) as info:
            evaluate_module.main(["--run", str(run)])
        assert info.value.code == 2
        assert f"--run {run}: {why}" in capsys.readouterr().err


def test_evaluate_runs_and_records_a_good_run(run_dir, capsys):
    from flocking import evaluate as evaluate_module

    argv = ["--run", str(run_dir), "--episodes", "1", "--steps", "5", "--configs", "3,2"]
    argv += ["--no-controllers", "--record", "3,2", "--record-steps", "3"]
    assert evaluate_module.main(argv) == 0
    assert (run_dir / "episode.rrd").stat().st_size > 0


def test_a_finished_run_of_another_configuration_without_checkpoint_is_refused(run_dir):
    from flocking.train import RunError, load_policy, train

    (run_dir / "checkpoint.pt").unlink()
    with pytest.raises(RunError, match=r"finished run of another configuration.*train\.seed"):
        train(_tiny(seed=1), run_dir, log=_quiet)
    assert load_policy(run_dir)[1]["train"]["seed"] == 0  # the old run untouched, still whole


def test_loading_onto_a_missing_device_is_not_called_damage(run_dir, monkeypatch):
    from flocking.train import load_policy

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="CUDA is not available") as info:
        load_policy(run_dir, device="cuda")
    assert "damaged" not in str(info.value)


@pytest.mark.parametrize("name", ["policy.pt", "checkpoint.pt"])
def test_a_run_file_that_cannot_be_opened_is_named(run_dir, name):
    from flocking.train import RunError, load_policy, train

    path = run_dir / name
    path.unlink()
    path.mkdir()  # exists, but cannot be read as a file
    with pytest.raises(RunError, match=f"{path} cannot be read"):
        if name == "policy.pt":
            load_policy(run_dir)
        else:
            train(_tiny(), run_dir, log=_quiet)
