"""Issue 21: residual actions (a policy's bounded correction of Reynolds), the Gibbs reward's
overrides of a run, and the return column computed under the run's own training reward."""

from __future__ import annotations

import json

import pytest
import torch

from flocking.config import FlockingConfig
from flocking.controllers import Reynolds
from flocking.env import FlockingEnv
from flocking.evaluate import actor_for_run
from flocking.evaluation import ControllerActor, PolicyActor, rollout
from flocking.train import (
    TrainConfig,
    _parse_gibbs,
    build_policy,
    load_policy,
    make_env,
    make_reward,
    reward_from_description,
    train,
)


def residual_env(cfg: FlockingConfig, bound: float = 1.0, n_envs: int = 3) -> FlockingEnv:
    return FlockingEnv(cfg, n_envs, seed=4, base=Reynolds.from_config(cfg), residual_bound=bound)


def test_a_zero_correction_is_the_controller_itself():
    """δ = 0 gives Reynolds' accelerations exactly, step after step, and the observation carries
    them (b_i, the last two entries)."""
    cfg = FlockingConfig(n_agents=5, n_obstacles=4)
    env = residual_env(cfg)
    plain = FlockingEnv(cfg, 3, seed=4)
    obs, _ = env.reset()
    plain.reset()
    reynolds = Reynolds.from_config(cfg)
    assert obs.shape == (3, 5, cfg.simple_observation_dim + 2)
    assert env.single_observation_space.shape == (cfg.simple_observation_dim + 2,)
    for _ in range(25):
        w = plain.world
        want = reynolds(w.positions, w.velocities, w.obstacles, w.target_pos, w.target_vel)
        want = want.clamp(-3, 3)
        torch.testing.assert_close(obs[..., -2:], want, rtol=0, atol=0)
        obs, _, _, _, info = env.step(torch.zeros(3, 5, 2))
        _, _, _, _, info_plain = plain.step(want)
        torch.testing.assert_close(info["accelerations"], info_plain["accelerations"])
        torch.testing.assert_close(env.world.positions, plain.world.positions, rtol=0, atol=0)


def test_the_correction_is_bounded_then_the_action_clipped():
    cfg = FlockingConfig(n_agents=4, n_obstacles=2)
    env = residual_env(cfg, bound=0.5)
    obs, _ = env.reset()
    base = obs[..., -2:].clone()
    delta = torch.tensor([10.0, -0.2]).expand(3, 4, 2)
    _, _, _, _, info = env.step(delta)
    want = (base + torch.tensor([0.5, -0.2])).clamp(-3, 3)  # 10 -> 0.5, -0.2 kept
    torch.testing.assert_close(info["accelerations"], want)
    with pytest.raises(ValueError, match="NaN"):
        env.step(torch.full((3, 4, 2), float("nan")))


def test_final_observations_carry_the_controller_action_of_the_final_state():
    """At the episode's end the final observation's b_i is Reynolds' action at the final state
    (before the reset), the next observation's that of the new episode."""
    cfg = FlockingConfig(n_agents=3, n_obstacles=2, episode_length=4)
    env = residual_env(cfg, n_envs=2)
    env.reset()
    reynolds = Reynolds.from_config(cfg)
    for _ in range(3):
        env.step(torch.zeros(2, 3, 2))
    w = env.world
    before = (w.positions.clone(), w.velocities.clone(), w.target_pos.clone(), w.target_vel.clone())
    obstacles = w.obstacles.clone()
    obs, _, _, trunc, info = env.step(torch.zeros(2, 3, 2))
    assert trunc.all()
    final = info["final_observations"]
    assert not torch.equal(before[0], env.world.positions)  # reset happened
    # the final observation's positions are the state before the reset; its b_i is Reynolds'
    # action there (obstacles did not move during the episode)
    fp, fv = final[..., 0:2], final[..., 2:4]
    target = fp[:, 0] - final[:, 0, 4:6]
    want = reynolds(fp, fv, obstacles, target, info["target_velocity"]).clamp(-3, 3)
    torch.testing.assert_close(final[..., -2:], want, rtol=1e-6, atol=1e-6)
    w = env.world
    now = reynolds(w.positions, w.velocities, w.obstacles, w.target_pos, w.target_vel)
    torch.testing.assert_close(obs[..., -2:], now.clamp(-3, 3), rtol=0, atol=0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(actions="discrete"), "continuous"),
        (dict(observations="neighbourhood"), "vector"),
        (dict(residual_bound=0.0), "residual_bound"),
        (dict(residual_bound=float("inf")), "residual_bound"),
        (dict(residual_bound="1"), "residual_bound"),
    ],
)
def test_residual_actions_refuse_what_they_cannot_do(kwargs, message):
    cfg = FlockingConfig(n_agents=3, n_obstacles=1)
    with pytest.raises(ValueError, match=message):
        FlockingEnv(cfg, 1, base=Reynolds.from_config(cfg), **kwargs)
    with pytest.raises(TypeError, match="base must be a controller"):
        FlockingEnv(cfg, 1, base=3)


def tiny_residual(**kw) -> TrainConfig:
    base = dict(
        scheme="gibbs",
        policy="mlp",
        base="reynolds",
        init_std=0.3,
        agents=3,
        obstacles=2,
        n_envs=2,
        episode_length=20,
        agent_steps=3 * 2 * 20 * 2,
        checkpoint_every=1,
        hidden=(16,),
        ppo=dict(n_steps=10, n_minibatches=2, update_epochs=2),
    )
    base.update(kw)
    return TrainConfig(**base)


def test_an_untrained_residual_policy_drives_exactly_as_reynolds():
    """Its correction's mean starts at exactly 0, so deterministic evaluation is Reynolds."""
    cfg = tiny_residual()
    flock = FlockingConfig(n_agents=4, n_obstacles=3)
    policy = build_policy(cfg, flock)
    actor = PolicyActor(
        policy,
        "continuous",
        "vector",
        deterministic=True,
        env_options={"base": Reynolds.from_config(flock), "residual_bound": 1.0},
    )
    learned = rollout(actor, flock, 2, steps=60)
    reynolds = rollout(ControllerActor(Reynolds.from_config(flock)), flock, 2, steps=60)
    for name in ("success", "order", "tracking", "cohesion", "nearest"):
        a, b = getattr(learned, name), getattr(reynolds, name)
        torch.testing.assert_close(a, b, rtol=0, atol=0, equal_nan=True)
    mean, std = policy.distribution_params(torch.randn(2, 4, flock.simple_observation_dim + 2))
    assert torch.equal(mean, torch.zeros_like(mean))
    # σ is state-dependent: init_std at a zero input, within a few % elsewhere (0.01 out-gain)
    torch.testing.assert_close(std, torch.full_like(std, 0.3), rtol=0, atol=0.02)


def test_a_residual_run_trains_and_evaluates_with_its_controller(tmp_path):
    cfg = tiny_residual()
    train(cfg, tmp_path / "r", log=lambda _: None)
    actor, desc = actor_for_run(tmp_path / "r")
    assert desc["train"]["base"] == "reynolds" and actor.deterministic
    assert isinstance(actor.env_options["base"], Reynolds)
    m = rollout(actor, FlockingConfig(n_agents=5, n_obstacles=2), 2, steps=10)
    assert m.success.shape == (2,)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(policy="attention"), "continuous MLP"),
        (dict(base="olfati"), "base must be one of"),
        (dict(residual_bound=-1.0), "residual_bound"),
        (dict(init_std=float("nan")), "init_std"),
        (dict(gibbs={"c_zz": 1.0}), "unknown Gibbs reward settings"),
        (dict(scheme="simple", gibbs={"c_t2": 0.3}), "scheme='gibbs'"),
    ],
)
def test_train_config_refuses_bad_residual_and_reward_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        tiny_residual(**kwargs)


def test_gibbs_overrides_reach_the_reward():
    cfg = tiny_residual(gibbs={"tracking_floor": False, "c_t2": 0.3, "alignment_energy": 0.5})
    r = make_reward(cfg, cfg.flocking_config())
    assert r.tracking_floor is False and r.alignment_energy == 0.5
    assert r.coefficients.c_t2 == 0.3 and r.coefficients.c_t1 == 0.2  # the tuned value kept
    assert r.contact_energy == 20.0 and r.form == "log"  # tuned defaults not overridden
    assert _parse_gibbs(["tracking_floor=False", "c_t2=0.3"]) == {
        "tracking_floor": False,
        "c_t2": 0.3,
    }
    for bad in ("tracking_floor=no", "c_t2=abc", "c_t2=nan", "nope=1", "c_t2="):
        with pytest.raises(SystemExit, match="--gibbs"):
            _parse_gibbs([bad])


@pytest.mark.parametrize("scheme", ["gibbs", "simple"])
def test_the_return_reported_is_the_training_env_reward_over_the_same_episode(tmp_path, scheme):
    """The evaluation's return equals the sum of the training env's own rewards (its run.json's
    reward, not the scheme's defaults) over the same episode, actions and starting state."""
    extra = dict(gibbs={"alignment_energy": 0.7}) if scheme == "gibbs" else {}
    cfg = tiny_residual(scheme=scheme, simple_constants="tuned", **extra)
    train(cfg, tmp_path / "r", log=lambda _: None)
    actor, desc = actor_for_run(tmp_path / "r")
    flock = FlockingConfig(n_agents=3, n_obstacles=2)
    steps = 12
    m = rollout(actor, flock, 2, steps=steps, seed=77)
    # the same episode in the training env (make_env: the run's reward, constants and base)
    env = make_env(cfg, n_envs=2, flock=cfg.flocking_config(), seed=77)
    policy, _ = load_policy(tmp_path / "r")
    obs, _ = env.reset(seed=77)
    total = torch.zeros(2, 3)
    for _ in range(steps):
        obs, rew, _, _, _ = env.step(policy.mode(obs)[0])
        total += rew
    torch.testing.assert_close(m.returns, total.mean(-1), rtol=1e-5, atol=1e-5)
    # and it differs from the scheme's default reward's return (what the column was before)
    default = rollout(
        PolicyActor(policy, "continuous", "vector", scheme, True, actor.env_options),
        flock,
        2,
        steps=steps,
        seed=77,
    )
    assert not torch.allclose(default.returns, m.returns)
    rebuilt = reward_from_description(json.loads((tmp_path / "r" / "run.json").read_text()), 3, 2)
    assert type(rebuilt) is type(make_reward(cfg, cfg.flocking_config()))


def test_the_return_uses_the_reward_run_json_records_not_todays_defaults(tmp_path, monkeypatch):
    """A run trained under tuned constants keeps its return when the tuned defaults change later:
    the evaluation rebuilds the reward from run.json (reward_from_description)."""
    import flocking.train as train_module

    cfg = tiny_residual()
    train(cfg, tmp_path / "r", log=lambda _: None)
    flock = FlockingConfig(n_agents=3, n_obstacles=2)
    before = rollout(actor_for_run(tmp_path / "r")[0], flock, 2, steps=12, seed=5).returns
    monkeypatch.setattr(train_module, "TUNED_ALIGNMENT_ENERGY", 5.0)
    monkeypatch.setattr(train_module, "TUNED_GIBBS", train_module.GibbsCoefficients())
    assert make_reward(cfg, cfg.flocking_config()).alignment_energy == 5.0  # today's changed
    after = rollout(actor_for_run(tmp_path / "r")[0], flock, 2, steps=12, seed=5).returns
    torch.testing.assert_close(after, before, rtol=0, atol=0)
