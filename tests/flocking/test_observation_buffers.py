"""The neighbourhood observation's reused output memory (flocking.env._Buffers, issue 12).

``neighbour_actions`` is written into pooled memory that is reused only once nothing outside the
pool refers to it. What must hold: an observation a caller keeps, in any form (the dict, a view, a
numpy array, the storage object), keeps its values however many steps follow; and memory nobody
holds is reused (else the speed it buys is not there).
"""

from __future__ import annotations

import dataclasses
import gc

import numpy as np
import pytest
import torch

from flocking import FlockingConfig, FlockingEnv
from flocking.env import _Buffers

CFG = FlockingConfig(n_agents=6, n_obstacles=2, agent_spawn_x=(-7.5, -6.5))


def gibbs_env(n_envs: int = 3) -> FlockingEnv:
    return FlockingEnv(CFG, n_envs=n_envs, reward="gibbs", seed=4)


def actions(env: FlockingEnv, g: torch.Generator) -> torch.Tensor:
    return torch.randint(0, env.n_actions, (env.n_envs, CFG.n_agents), generator=g)


def probabilities(env: FlockingEnv, g: torch.Generator) -> torch.Tensor:
    return torch.softmax(torch.randn(env.n_envs, CFG.n_agents, env.n_actions, generator=g), -1)


def test_a_kept_observation_keeps_its_values_in_every_form():
    env = gibbs_env()
    obs, _ = env.reset()
    g = torch.Generator().manual_seed(0)
    kept = []  # (what the caller holds, a copy of its values then)
    for t in range(8):
        obs, *_ = env.step(actions(env, g), probabilities(env, g))
        acts = obs["neighbour_actions"]
        assert acts.abs().sum() > 0  # the robots have neighbours: something to overwrite
        held = {
            0: obs,  # the whole dict
            1: acts[1:],  # a view
            2: acts.numpy(),  # numpy over the same memory
            3: acts.untyped_storage(),  # the bare storage
        }[t % 4]
        kept.append((held, acts.clone()))
        del acts
    for t, (held, want) in enumerate(kept):
        if t % 4 == 0:
            got = held["neighbour_actions"]
        elif t % 4 == 1:
            got, want = held, want[1:]
        elif t % 4 == 2:
            got = torch.from_numpy(held)
        else:
            got = torch.tensor([], dtype=want.dtype).set_(held).view(want.shape)
        assert torch.equal(got, want), f"the observation of step {t + 1} was overwritten"


def test_observation_info_final_observations_survive_the_next_steps():
    env = FlockingEnv(dataclasses.replace(CFG, episode_length=3), n_envs=2, reward="gibbs", seed=1)
    env.reset()
    g = torch.Generator().manual_seed(1)
    finals = []
    for _ in range(9):
        _, _, _, trunc, info = env.step(actions(env, g), probabilities(env, g))
        if info["final_observations"] is not None:
            last = info["final_observations"]
            finals.append((last, last["neighbour_actions"].clone()))
    assert len(finals) == 3
    for last, want in finals:
        assert torch.equal(last["neighbour_actions"], want)


def test_memory_nobody_holds_is_reused_and_the_pool_stays_bounded():
    env = gibbs_env()
    env.reset()
    g = torch.Generator().manual_seed(2)
    pointers = []
    obs = None
    for _ in range(10):  # the usual loop: the previous observation is bound while step runs
        obs, *_ = env.step(actions(env, g))
        pointers.append(obs["neighbour_actions"].data_ptr())
    assert len(set(pointers)) == 2  # two buffers, alternating
    assert pointers[2:] == pointers[:-2]
    assert len(env._actions_buffers._pool) <= env._actions_buffers.size
    del obs
    gc.collect()
    pointers = [env.step(actions(env, g))[0]["neighbour_actions"].data_ptr() for _ in range(5)]
    assert len(set(pointers)) == 1  # results dropped at once: one buffer does


def test_reused_memory_holds_the_same_values_as_a_fresh_gather():
    # twin environments: one reuses its buffers, the other never can (every observation kept)
    a, b = gibbs_env(), gibbs_env()
    a.reset(), b.reset()
    g = torch.Generator().manual_seed(3)
    kept = []
    for _ in range(6):
        act, probs = actions(a, g), probabilities(a, g)
        got, *_ = a.step(act, probs)
        want, *_ = b.step(act, probs)
        kept.append(want)
        for key in want:
            assert torch.equal(got[key], want[key]), key
        del got
    assert len({o["neighbour_actions"].data_ptr() for o in kept}) == len(kept)


def test_buffers_match_shape_dtype_and_device_and_never_hand_out_held_memory():
    pool = _Buffers(size=2)
    like = torch.zeros(1)
    x = pool.take((4, 3), like)
    assert x.shape == (4, 3) and x.dtype == torch.float32
    held = x.view(12)  # a caller's view
    y = pool.take((4, 3), like)
    assert y.data_ptr() != x.data_ptr()
    del held
    z = pool.take((4, 3), like)
    assert z.data_ptr() in (x.data_ptr(), y.data_ptr())
    w = pool.take((4, 3), torch.zeros(1, dtype=torch.float64))
    assert w.dtype == torch.float64 and w.data_ptr() not in (x.data_ptr(), y.data_ptr())
    assert pool.take((2, 3), like).shape == (2, 3)
    assert len(pool._pool) <= 2


def test_a_numpy_array_of_the_observation_is_not_overwritten_by_later_steps():
    env = gibbs_env(n_envs=2)
    env.reset()
    g = torch.Generator().manual_seed(5)
    obs, *_ = env.step(actions(env, g), probabilities(env, g))
    arr = obs["neighbour_actions"].numpy()
    copy = np.array(arr)
    del obs
    for _ in range(5):
        env.step(actions(env, g), probabilities(env, g))
    np.testing.assert_array_equal(arr, copy)


@pytest.mark.parametrize("size", [1, 2, 3])
def test_the_pool_never_holds_more_than_its_size(size):
    pool = _Buffers(size=size)
    like = torch.zeros(1)
    held = [pool.take((4, 3), like).view(12) for _ in range(6)]  # all held: a new one each time
    assert len({h.data_ptr() for h in held}) == 6
    assert len(pool._pool) == size


@pytest.mark.parametrize("compiled", [True, False], ids=["kernel", "torch"])
def test_every_pooled_output_of_a_kept_observation_keeps_its_values(compiled):
    """The compiled path pools the neighbour offsets and indices and the one-hot table too: kept
    observations keep every value, and dropped ones are reused without changing later ones."""
    env = gibbs_env()
    env.world.compiled = compiled
    twin = gibbs_env()  # the torch path, never reusing: the values each step must have
    twin.world.compiled = False
    for e in (env, twin):
        e.reset()
    g = torch.Generator().manual_seed(1)
    kept = []
    for t in range(10):
        a = actions(env, g)
        obs, *_ = env.step(a)  # one-hot actions: the pooled table is A_j next step
        want, *_ = twin.step(a)
        for key in want:
            torch.testing.assert_close(obs[key], want[key], rtol=0, atol=1e-4, msg=key)
        if t % 2 == 0:
            kept.append(({k: obs[k] for k in ("neighbours", "neighbour_index")}, want))
        for name in ("positions", "velocities", "target_pos", "target_vel"):
            setattr(twin.world, name, getattr(env.world, name).clone())
        del obs
    assert any(bool(w["neighbour_mask"].any()) for _, w in kept)
    for held, want in kept:
        torch.testing.assert_close(held["neighbours"], want["neighbours"], rtol=0, atol=1e-4)
        assert torch.equal(held["neighbour_index"], want["neighbour_index"])
