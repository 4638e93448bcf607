"""Issue 24, the flocking parts: bad input to the controllers, FlockingConfig, FlockingEnv and the
command lines of training and evaluation is refused with an error naming the problem (never a
silent wrong number, never a raw torch error), and a finished run is never silently mixed with
another one's files."""

from __future__ import annotations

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
