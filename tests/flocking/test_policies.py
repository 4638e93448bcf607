"""flocking.policies: shapes on real observations, masking and permutation invariances,
independent parameters against a loop oracle, the centralised critic, log-probabilities against
torch.distributions, gradients, checkpoints, errors."""

from __future__ import annotations

import io
import json

import pytest
import torch
from torch.distributions import Categorical, Normal

from flocking.config import FlockingConfig
from flocking.env import FlockingEnv
from flocking.policies import (
    AgentLinear,
    AttentionPolicy,
    MLPPolicy,
    gibbs_obs_scale,
    policy_from_config,
    simple_obs_scale,
)

torch.set_num_threads(1)

# Robots spawned close together so that the Gibbs observation has neighbours.
CFG = FlockingConfig(
    n_agents=4,
    n_obstacles=3,
    agent_spawn_x=(-7.5, -6.5),
    agent_spawn_y=(-1.0, 1.0),
    obstacle_spawn_x=(-6.4, -5.5),
    obstacle_spawn_y=(-1.0, 1.0),
)
GIBBS_KEYS = ("ego", "neighbours", "neighbour_mask", "neighbour_actions", "lidar")


def _reset(env: FlockingEnv, seed: int = 0):
    out = env.reset(seed=seed)
    return out[0] if isinstance(out, tuple) else out  # (obs, info) Gymnasium form


def simple_obs(cfg: FlockingConfig = CFG, n_envs: int = 3, seed: int = 0) -> torch.Tensor:
    return _reset(FlockingEnv(cfg, n_envs=n_envs, seed=seed), seed)


def gibbs_obs(cfg: FlockingConfig = CFG, n_envs: int = 3, seed: int = 0, steps: int = 2) -> dict:
    """A Gibbs observation after a few random steps (non-uniform A_j, some neighbours)."""
    env = FlockingEnv(cfg, n_envs=n_envs, reward="gibbs", seed=seed)
    obs = _reset(env, seed)
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        logits = torch.randn(n_envs, cfg.n_agents, env.n_actions, generator=g)
        probs = logits.softmax(-1)
        obs = env.step(probs.argmax(-1), action_distributions=probs)[0]
    return obs


def mlp_policies(**kw):
    for std in ("state", "param"):
        for critic in ("local", "central"):
            torch.manual_seed(0)
            yield MLPPolicy.for_config(CFG, std=std, critic=critic, **kw)


def attention_policies(**kw):
    for attention in ("report", "ego"):
        for critic in ("local", "central"):
            for share in (False, True):
                torch.manual_seed(0)
                yield AttentionPolicy.for_config(
                    CFG, attention=attention, critic=critic, share_trunk=share, **kw
                )


def all_policies(**kw):
    return [(p, simple_obs()) for p in mlp_policies(**kw)] + [
        (p, gibbs_obs()) for p in attention_policies(**kw)
    ]


def perturbed_robot(obs, i: int):
    """obs with robot i's own observation changed (a different, valid observation)."""
    if isinstance(obs, torch.Tensor):
        out = obs.clone()
        out[:, i] += 0.5
        return out
    out = {k: v.clone() for k, v in obs.items()}
    out["ego"][:, i, :4] += 0.5
    out["lidar"][:, i] *= 0.5
    return out


# ----------------------------------------------------------------------------- shapes
def test_mlp_shapes_on_a_real_observation_and_env_step():
    env = FlockingEnv(CFG, n_envs=3, seed=0)
    obs = _reset(env)
    for policy in mlp_policies():
        out = policy(obs)
        assert out.action.shape == (3, 4, 2) and out.action.dtype == torch.float32
        for t in (out.log_prob, out.entropy, out.value):
            assert t.shape == (3, 4) and torch.isfinite(t).all()
        assert out.env_kwargs == {}
        assert policy.get_value(obs).shape == (3, 4)
        mean, std = policy.distribution_params(obs)
        assert mean.shape == std.shape == (3, 4, 2) and (std > 0).all()
        env.step(out.action, **out.env_kwargs)


def test_attention_shapes_on_a_real_observation_and_env_step():
    env = FlockingEnv(CFG, n_envs=3, reward="gibbs", seed=0)
    obs = _reset(env)
    for policy in attention_policies():
        out = policy(obs)
        assert out.action.shape == (3, 4) and out.action.dtype == torch.long
        assert ((out.action >= 0) & (out.action < CFG.n_gibbs_actions)).all()
        for t in (out.log_prob, out.entropy, out.value):
            assert t.shape == (3, 4) and torch.isfinite(t).all()
        probs = out.env_kwargs["action_distributions"]
        assert probs.shape == (3, 4, CFG.n_gibbs_actions) and not probs.requires_grad
        assert torch.allclose(probs.sum(-1), torch.ones(3, 4))
        assert policy.logits(obs).shape == (3, 4, CFG.n_gibbs_actions)
        obs = env.step(out.action, **out.env_kwargs)[0]
        # the env passes our distributions on as the neighbours' A_j
        idx, mask = obs["neighbour_index"], obs["neighbour_mask"]
        if mask.any():
            e, i, k = mask.nonzero()[0]
            assert torch.allclose(obs["neighbour_actions"][e, i, k], probs[e, idx[e, i, k]])


def test_real_gibbs_observation_has_neighbours_and_padding():
    obs = gibbs_obs()
    mask = obs["neighbour_mask"]
    assert mask.any() and not mask.all()  # the tests below exercise both


@pytest.mark.parametrize("n", [3, 7])
def test_one_shared_policy_drives_any_flock_size(n):
    torch.manual_seed(0)
    mlp, attn = MLPPolicy.for_config(CFG), AttentionPolicy.for_config(CFG, critic="central")
    cfg = FlockingConfig(
        n_agents=n, n_obstacles=3, agent_spawn_x=(-7.5, -6.0), agent_spawn_y=(-1.5, 1.5)
    )
    out = mlp(simple_obs(cfg, n_envs=2))
    assert out.action.shape == (2, n, 2) and out.value.shape == (2, n)
    out = attn(gibbs_obs(cfg, n_envs=2))
    assert out.action.shape == (2, n) and torch.isfinite(out.value).all()


# ----------------------------------------------------------------------------- attention structure
def padded_with_garbage(obs: dict, extra: int, seed: int = 0) -> dict:
    """extra padded slots (mask False) full of garbage, and garbage in the existing padded slots."""
    g = torch.Generator().manual_seed(seed)
    B, N, K, _ = obs["neighbours"].shape
    A = obs["neighbour_actions"].shape[-1]
    out = dict(obs)
    pad = ~obs["neighbour_mask"]
    nb = torch.where(
        pad.unsqueeze(-1), 50 * torch.randn(B, N, K, 4, generator=g), obs["neighbours"]
    )
    acts = torch.where(
        pad.unsqueeze(-1), torch.rand(B, N, K, A, generator=g), obs["neighbour_actions"]
    )
    out["neighbours"] = torch.cat((nb, 50 * torch.randn(B, N, extra, 4, generator=g)), 2)
    out["neighbour_actions"] = torch.cat((acts, torch.rand(B, N, extra, A, generator=g)), 2)
    out["neighbour_mask"] = torch.cat(
        (obs["neighbour_mask"], torch.zeros(B, N, extra, dtype=torch.bool)), 2
    )
    out["neighbour_index"] = torch.cat(
        (obs["neighbour_index"], torch.full((B, N, extra), -1, dtype=torch.long)), 2
    )
    return out


def test_padded_neighbour_slots_change_nothing():
    obs = gibbs_obs()
    big = padded_with_garbage(obs, extra=5)
    for policy in attention_policies():
        assert torch.allclose(policy.logits(obs), policy.logits(big), atol=1e-6)
        assert torch.allclose(policy.get_value(obs), policy.get_value(big), atol=1e-6)


def test_neighbour_order_changes_nothing():
    obs = gibbs_obs()
    K = obs["neighbours"].shape[2]
    perm = torch.randperm(K, generator=torch.Generator().manual_seed(1))
    shuffled = {
        k: (v[:, :, perm] if v.dim() >= 3 and k != "ego" and k != "lidar" else v)
        for k, v in obs.items()
    }
    for policy in attention_policies():
        assert torch.allclose(policy.logits(obs), policy.logits(shuffled), atol=1e-6)
        assert torch.allclose(policy.get_value(obs), policy.get_value(shuffled), atol=1e-6)


def test_neighbours_matter_and_a_lonely_robot_gets_a_zero_attention_output():
    obs = gibbs_obs()
    lonely = dict(obs)
    lonely["neighbour_mask"] = torch.zeros_like(obs["neighbour_mask"])
    for policy in attention_policies():
        out = policy(lonely)
        for t in (out.log_prob, out.entropy, out.value, out.env_kwargs["action_distributions"]):
            assert torch.isfinite(t).all()
        trunk = policy.actor_trunk
        feats = trunk(*policy._check(lonely))
        assert (
            torch.equal(feats[..., : trunk.d], torch.zeros_like(feats[..., : trunk.d]))
            or (
                trunk.attention == "ego"  # ego: att = W_out·0 = the output bias (zero at init)
                and torch.allclose(
                    feats[..., : trunk.d], trunk.out.bias.expand_as(feats[..., : trunk.d])
                )
            )
        )
        # the neighbours do change the logits of robots that have some
        has = obs["neighbour_mask"].any(-1)
        diff = (policy.logits(obs) - policy.logits(lonely)).abs().amax(-1)
        assert (diff[has] > 0).all() and (diff[~has] == 0).all()
        # and so does A_j: the keys are the neighbours' previous action distributions
        flipped = dict(obs)
        flipped["neighbour_actions"] = obs["neighbour_actions"].flip(-1)
        assert not torch.allclose(policy.logits(obs), policy.logits(flipped))


def test_report_attention_weights_by_hand():
    """w_j = softmax_j(q_j·k_j/√d) over the real neighbours, att = Σ_j w_j v_j, one robot."""
    torch.manual_seed(0)
    policy = AttentionPolicy.for_config(CFG, embed_dim=16)
    obs = gibbs_obs()
    me, o, a, mask, packed = policy._check(obs)
    trunk = policy.actor_trunk
    with torch.no_grad():  # non-zero biases, so that they are checked too
        for p in trunk.parameters():
            p.add_(0.1 * torch.randn_like(p))
    feats = trunk(me, o, a, mask, packed)
    for e, i in mask.any(-1).nonzero()[:3]:
        js = mask[e, i].nonzero().squeeze(-1)
        q = torch.relu(o[e, i, js] @ trunk.embed_q.weight.T + trunk.embed_q.bias)
        v = torch.relu(o[e, i, js] @ trunk.embed_v.weight.T + trunk.embed_v.bias)
        k = torch.relu(a[e, i, js] @ trunk.embed_k.weight.T + trunk.embed_k.bias)
        w = torch.softmax((q * k).sum(-1) / 4.0, 0)
        att = (w.unsqueeze(-1) * v).sum(0)
        assert torch.allclose(feats[e, i, :16], att, atol=1e-6)
        e_i = torch.relu(me[e, i] @ trunk.embed_self.weight.T + trunk.embed_self.bias)
        assert torch.allclose(feats[e, i, 16:], e_i, atol=1e-6)


@pytest.mark.parametrize("attention", ["report", "ego"])
def test_packed_and_dense_attention_agree(attention):
    """The shared policy embeds only the real slots; the dense (masked) path gives the same."""
    torch.manual_seed(0)
    policy = AttentionPolicy.for_config(
        CFG, attention=attention, critic="central", share_trunk=False
    )
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.1 * torch.randn_like(p))
    for obs in (gibbs_obs(), padded_with_garbage(gibbs_obs(seed=1), extra=2)):
        torch.manual_seed(0)
        packed = policy(obs)
        grads = torch.autograd.grad(packed.log_prob.sum() + packed.value.sum(), policy.parameters())
        for trunk in (policy.actor_trunk, policy.critic_trunk):
            trunk.packed = False
        torch.manual_seed(0)
        dense = policy(obs)
        grads_dense = torch.autograd.grad(
            dense.log_prob.sum() + dense.value.sum(), policy.parameters()
        )
        for trunk in (policy.actor_trunk, policy.critic_trunk):
            trunk.packed = True
        for x, y in zip(packed[:4], dense[:4], strict=True):
            assert torch.allclose(x, y, atol=1e-6)
        for x, y in zip(grads, grads_dense, strict=True):
            assert torch.allclose(x, y, atol=1e-5)


# ----------------------------------------------------------------------------- independent params
def test_agent_linear_matches_a_loop_of_linears():
    torch.manual_seed(0)
    layer = AgentLinear(5, 3, n_agents=4)
    x = torch.randn(2, 4, 6, 5)
    loop = torch.stack([x[:, n] @ layer.weight[n].T + layer.bias[n] for n in range(4)], 1)
    assert torch.allclose(layer(x), loop, atol=1e-6)


@pytest.mark.parametrize("kind", ["mlp-state", "mlp-param", "report", "ego"])
def test_independent_parameters_equal_a_loop_over_separate_modules(kind):
    torch.manual_seed(0)
    if kind.startswith("mlp"):
        policy = MLPPolicy.for_config(CFG, std=kind[4:], shared=False)
        obs = simple_obs()
    else:
        policy = AttentionPolicy.for_config(CFG, attention=kind, shared=False)
        obs = gibbs_obs()
    assert policy.n_agents == CFG.n_agents
    with torch.no_grad():  # make the per-robot networks really different
        for p in policy.parameters():
            p.add_(0.1 * torch.randn_like(p))
    torch.manual_seed(1)
    out = policy(obs)
    for i in range(CFG.n_agents):
        one = policy.agent_policy(i)
        assert one.shared and sum(p.numel() for p in one.parameters()) * CFG.n_agents == sum(
            p.numel() for p in policy.parameters()
        )
        row = (
            obs[:, i : i + 1]
            if isinstance(obs, torch.Tensor)
            else {k: v[:, i : i + 1] for k, v in obs.items()}
        )
        ref = one(row, out.action[:, i : i + 1])
        for got, want in zip(out[1:4], ref[1:4], strict=True):
            assert torch.allclose(got[:, i : i + 1], want, atol=1e-6)
        if "action_distributions" in out.env_kwargs:
            assert torch.allclose(
                out.env_kwargs["action_distributions"][:, i : i + 1],
                ref.env_kwargs["action_distributions"],
                atol=1e-6,
            )
    # the robots' networks differ
    assert not torch.allclose(
        policy.agent_policy(0).state_dict()[next(iter(dict(policy.named_parameters())))],
        policy.agent_policy(1).state_dict()[next(iter(dict(policy.named_parameters())))],
    )


def test_independent_parameters_need_the_right_flock_size():
    policy = MLPPolicy.for_config(CFG, shared=False)
    with pytest.raises(ValueError, match="N = 4"):
        policy(torch.zeros(2, 5, 18))
    with pytest.raises(ValueError, match="needs n_agents"):
        MLPPolicy(shared=False)
    with pytest.raises(ValueError, match="shared=False"):
        MLPPolicy().agent_policy(0)


# ----------------------------------------------------------------------------- centralised critic
def test_central_critic_is_permutation_equivariant_and_sees_the_others():
    for policy, obs in all_policies():
        perm = torch.tensor([2, 0, 3, 1])
        if isinstance(obs, torch.Tensor):
            permuted = obs[:, perm]
        else:  # robots permuted; neighbour slots keep their relative states and A_j
            permuted = {k: v[:, perm] for k, v in obs.items()}
        v, vp = policy.get_value(obs), policy.get_value(permuted)
        assert torch.allclose(vp, v[:, perm], atol=1e-6)
        # changing robot 1's observation changes robot 0's value iff the critic is central
        changed = policy.get_value(perturbed_robot(obs, 1))
        if policy.critic_mode == "central":
            assert not torch.allclose(changed[:, 0], v[:, 0])
        else:
            assert torch.allclose(changed[:, 0], v[:, 0], atol=1e-7)
        # the actor stays decentralised either way
        if isinstance(obs, torch.Tensor):
            m0 = policy.distribution_params(obs)[0][:, 0]
            m1 = policy.distribution_params(perturbed_robot(obs, 1))[0][:, 0]
        else:
            m0 = policy.logits(obs)[:, 0]
            m1 = policy.logits(perturbed_robot(obs, 1))[:, 0]
        assert torch.allclose(m0, m1, atol=1e-7)


# ----------------------------------------------------------------------------- distributions
def test_log_probs_match_torch_distributions():
    for policy, obs in all_policies():
        torch.manual_seed(3)
        out = policy(obs)
        if isinstance(policy, MLPPolicy):
            mean, std = policy.distribution_params(obs)
            dist = Normal(mean, std)
            lp, ent = dist.log_prob(out.action).sum(-1), dist.entropy().sum(-1)
        else:
            dist = Categorical(logits=policy.logits(obs))
            lp, ent = dist.log_prob(out.action), dist.entropy()
        assert torch.allclose(out.log_prob, lp, atol=1e-5)
        assert torch.allclose(out.entropy, ent, atol=1e-5)
        again = policy(obs, out.action)  # evaluating the sampled action reproduces it
        assert torch.equal(again.action, out.action)
        assert torch.allclose(again.log_prob, out.log_prob, atol=1e-6)
        assert torch.allclose(again.value, out.value, atol=1e-6)


def test_sampling_uses_the_global_rng_and_the_initial_std():
    obs = simple_obs()
    for policy in mlp_policies():
        torch.manual_seed(5)
        a = policy(obs).action
        torch.manual_seed(5)
        assert torch.equal(policy(obs).action, a)
        std = policy.distribution_params(obs)[1]
        assert torch.allclose(std, torch.ones_like(std), atol=0.05)  # init_std = 1
    policy = AttentionPolicy.for_config(CFG)
    obs = gibbs_obs()
    torch.manual_seed(5)
    a = policy(obs).action
    torch.manual_seed(5)
    assert torch.equal(policy(obs).action, a)


def test_gradient_reaches_every_parameter():
    for policy, obs in all_policies() + [
        (MLPPolicy.for_config(CFG, shared=False, critic="central", std="param"), simple_obs()),
        (AttentionPolicy.for_config(CFG, shared=False, attention="ego"), gibbs_obs()),
    ]:
        out = policy(obs)
        again = policy(obs, out.action)
        loss = -again.log_prob.mean() - 0.01 * again.entropy.mean() + again.value.pow(2).mean()
        loss.backward()
        for name, p in policy.named_parameters():
            assert p.grad is not None and p.grad.abs().sum() > 0, name


# ----------------------------------------------------------------------------- checkpoints
def test_state_dict_and_config_round_trip():
    for policy, obs in all_policies() + [
        (MLPPolicy.for_config(CFG, shared=False, std="param"), simple_obs()),
        (AttentionPolicy.for_config(CFG, shared=False), gibbs_obs()),
    ]:
        cfg = policy.policy_config()
        assert json.loads(json.dumps(cfg)) == cfg
        buf = io.BytesIO()
        torch.save({"config": cfg, "state": policy.state_dict()}, buf)
        buf.seek(0)
        ckpt = torch.load(buf, weights_only=True)
        torch.manual_seed(9)  # a different init: the weights must come from the checkpoint
        rebuilt = policy_from_config(ckpt["config"])
        assert type(rebuilt) is type(policy) and rebuilt.policy_config() == cfg
        rebuilt.load_state_dict(ckpt["state"])
        torch.manual_seed(0)
        a = policy(obs)
        torch.manual_seed(0)
        b = rebuilt(obs)
        for x, y in zip(a[:4], b[:4], strict=True):
            assert torch.equal(x, y)


def test_scales_live_in_the_state_dict_and_configs_are_checked():
    policy = MLPPolicy.for_config(CFG)
    assert torch.equal(policy.state_dict()["obs_scale"], simple_obs_scale(CFG))
    attn = AttentionPolicy.for_config(CFG)
    assert {"ego_transform", "neighbour_scale", "lidar_scale"} <= set(attn.state_dict())
    with pytest.raises(ValueError, match="not MLPPolicy"):
        MLPPolicy.from_config(attn.policy_config())
    with pytest.raises(ValueError, match="class"):
        policy_from_config({"obs_dim": 18})
    other = MLPPolicy.for_config(CFG, hidden=(32,))
    with pytest.raises(RuntimeError):
        other.load_state_dict(policy.state_dict())


def test_observation_scales():
    s = simple_obs_scale(CFG)
    assert s.shape == (CFG.simple_observation_dim,)
    assert torch.allclose(s[:2], torch.tensor(1 / 7.5)) and torch.allclose(
        s[2:4], torch.tensor(1 / 1.2)
    )
    assert torch.allclose(s[4:6], torch.tensor(1 / 15)) and torch.allclose(s[6:], torch.tensor(5.0))
    g = gibbs_obs_scale(CFG)
    assert g["lidar"] == pytest.approx(5.0) and g["neighbour_position"] == pytest.approx(1.0)
    # the ego features are (p_c − p_i, v_c − v_i, v_i, p_i), scaled
    attn = AttentionPolicy.for_config(CFG)
    ego = torch.tensor([[[1.0, 2.0, 0.3, 0.4, 3.0, 5.0, 0.1, 0.0]]])
    feats = (ego @ attn.ego_transform)[0, 0]
    want = torch.tensor(
        [2 / 15, 3 / 15, -0.2 / 1.2, -0.4 / 1.2, 0.3 / 1.2, 0.4 / 1.2, 1 / 7.5, 2 / 7.5]
    )
    assert torch.allclose(feats, want, atol=1e-6)


# ----------------------------------------------------------------------------- errors
def test_bad_observations_are_refused():
    mlp, attn = MLPPolicy.for_config(CFG), AttentionPolicy.for_config(CFG)
    with pytest.raises(ValueError, match=r"\[B, N, 18\]"):
        mlp(torch.zeros(4, 18))
    with pytest.raises(ValueError, match="Tensor"):
        mlp(gibbs_obs())
    bad = simple_obs()
    bad[0, 1, 3] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        mlp(bad)
    with pytest.raises(ValueError, match="NaN"):
        mlp.get_value(bad)
    obs = gibbs_obs()
    with pytest.raises(ValueError, match=r"neighbours \[B, N, K, 4\]"):
        attn(simple_obs())
    with pytest.raises(ValueError, match="Gibbs dict"):
        attn({k: v for k, v in obs.items() if k != "lidar"})
    with pytest.raises(ValueError, match=r"neighbour_actions \[B, N, K, 38\]"):
        attn({**obs, "neighbour_actions": obs["neighbour_actions"][..., :5]})
    with pytest.raises(ValueError, match="bool"):
        attn({**obs, "neighbour_mask": obs["neighbour_mask"].float()})
    nan = {**obs, "neighbours": obs["neighbours"].clone()}
    nan["neighbours"][0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        attn(nan)
    with pytest.raises(ValueError, match="action must have shape"):
        attn(obs, torch.zeros(3, 4, 1, dtype=torch.long))
    with pytest.raises(ValueError, match="action must have shape"):
        mlp(simple_obs(), torch.zeros(3, 4))


def test_bad_arguments_are_refused():
    for kwargs, match in [
        ({"std": "fixed"}, "std"),
        ({"critic": "global"}, "critic"),
        ({"hidden": (0,)}, "hidden"),
        ({"obs_scale": [1.0] * 3}, "obs_scale"),
        ({"init_std": 0.0}, "init_std"),
    ]:
        with pytest.raises(ValueError, match=match):
            MLPPolicy(**kwargs)
    for kwargs, match in [
        ({"attention": "self"}, "attention"),
        ({"attention": "ego", "n_heads": 3}, "n_heads"),
        ({"obs_scale": {"speed": 1.0}}, "obs_scale"),
        ({"embed_dim": 0}, "embed_dim"),
    ]:
        with pytest.raises(ValueError, match=match):
            AttentionPolicy(**kwargs)


def test_sampled_actions_follow_the_policy():
    torch.manual_seed(0)
    policy = AttentionPolicy.for_config(CFG)
    with torch.no_grad():
        policy.actor_head[-1].weight.mul_(300)  # a peaked, non-uniform distribution
    obs = {k: v[:1, :1].expand(4000, 1, *v.shape[2:]) for k, v in gibbs_obs().items()}
    out = policy(obs)
    probs = out.env_kwargs["action_distributions"][0, 0]
    assert probs.max() > 0.05 and probs.min() < 0.01  # far from uniform (1/38)
    freq = torch.bincount(out.action.view(-1), minlength=CFG.n_gibbs_actions) / 4000
    assert (freq - probs).abs().max() < 0.03
    torch.manual_seed(0)
    mlp = MLPPolicy.for_config(CFG)
    x = simple_obs()[:1, :1].expand(4000, 1, -1)
    out = mlp(x)
    mean, std = mlp.distribution_params(x)
    assert torch.allclose(out.action.mean(0), mean[0], atol=0.1)
    assert torch.allclose(out.action.std(0), std[0], atol=0.1)


def test_mode_is_the_mean_and_the_argmax():
    from flocking.config import FlockingConfig as _C
    from flocking.env import FlockingEnv as _E
    from flocking.policies import AttentionPolicy as _A
    from flocking.policies import MLPPolicy as _M

    cfg = _C(n_agents=4, n_obstacles=3)
    torch.manual_seed(0)
    mlp = _M.for_config(cfg)
    obs, _ = _E(cfg, 2, seed=0).reset()
    a, kw = mlp.mode(obs)
    assert torch.equal(a, mlp.distribution_params(obs)[0]) and kw == {}
    attn = _A.for_config(cfg)
    env = _E(cfg, 2, reward="gibbs", seed=0)
    obs, _ = env.reset()
    a, kw = attn.mode(obs)
    probs = torch.softmax(attn.logits(obs), -1)
    assert torch.equal(a, probs.argmax(-1))
    assert torch.allclose(kw["action_distributions"], probs)
    env.step(a, **kw)  # a valid step
