"""Values, dtypes and messages of rl.policies that surviving mutants changed (issue 15)."""

import re

import numpy as np
import pytest
import torch

from rl.policies import GaussianPolicy, SoftmaxPolicy, ValueFunction, one_hot


def exactly(message):
    return "^" + re.escape(message) + "$"


def test_softmax_policy_dtypes_and_messages():
    assert one_hot(np.array([0, 2]), 3).dtype == torch.float32
    p = SoftmaxPolicy.tabular(3, 2, logits=[[0, 1], [2, 3], [4, 5]])  # ints are read as floats
    assert p.table().dtype == np.float64
    np.testing.assert_array_equal(p.table(), [[0, 1], [2, 3], [4, 5]])
    assert [n for n, _ in p.named_parameters()] == ["h.0.weight"]  # no bias: a pure table
    obs = one_hot([0, 1], 3)
    probs = p.probs(obs)
    np.testing.assert_allclose(probs.sum(-1).detach(), [1.0, 1.0], rtol=1e-6)
    mask = torch.tensor([[True, False], [False, True]])
    np.testing.assert_array_equal(p.distribution(obs, mask).probs.detach(), [[1, 0], [0, 1]])
    np.testing.assert_array_equal(p.log_prob(obs, torch.tensor([0, 1])).dtype, torch.float32)
    for call, message in [
        (lambda: p.set_table(np.zeros((2, 2))), "logits must have shape (3, 2), got (2, 2)"),
        (lambda: p.set_table([[np.nan, 0]] * 3), "logits contain NaN or infinite entries"),
        (lambda: p.log_prob(obs[:1], [np.nan]), "action contains NaN or infinite entries"),
        (lambda: p.log_prob(obs[:1], [0.5]), "actions of a SoftmaxPolicy must be integers"),
        (
            lambda: p.log_prob(obs[:1], [1], mask=torch.tensor([[True, False]])),
            "action outside the mask (probability zero)",
        ),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            call()
    # actions given as a list or as a tensor are the same
    a = p.log_prob(obs, [0, 1])
    b = p.log_prob(obs, torch.tensor([0, 1]))
    torch.testing.assert_close(a, b)


def test_gaussian_policy_initial_std_checks_and_sampling():
    for std in ("softplus", "exp"):
        g = GaussianPolicy(2, 1, hidden=(), std=std)  # init_std 1.0 by default, at obs 0
        torch.testing.assert_close(g.mean_std(torch.zeros(2))[1], torch.ones(1))
    GaussianPolicy(2, 1, min_std=0.0)  # min_std = 0 is allowed
    for kwargs, message in [
        ({"init_std": 1e-4}, "need init_std > min_std >= 0, got 0.0001, 0.0001"),
        ({"std": "x"}, "std must be 'softplus' or 'exp', got 'x'"),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            GaussianPolicy(2, 1, **kwargs)
    with pytest.raises(ValueError, match=exactly("obs_dim must be a positive integer, got 0")):
        GaussianPolicy(0, 1)
    with pytest.raises(ValueError, match=exactly("action_dim must be a positive integer, got 0")):
        GaussianPolicy(2, 0)
    with pytest.raises(
        ValueError, match=exactly("table() needs the tabular case (hidden=(), bias=False)")
    ):
        GaussianPolicy(2, 1, hidden=(), bias=True).table()
    g = GaussianPolicy(3, 2, hidden=(), bias=False)
    assert g.table().dtype == np.float64 and g.table().shape == (3, 4)
    with pytest.raises(ValueError, match=exactly("action contains NaN or infinite entries")):
        g.log_prob(torch.zeros(1, 3), [[np.nan, 0.0]])
    # a = mu + sigma * eps with eps from the given generator; log_prob of one observation
    g = GaussianPolicy(3, 2, hidden=(4,))
    obs = torch.tensor([0.5, -1.0, 2.0])
    a, logp = g.act(obs, generator=torch.Generator().manual_seed(3))
    mu, sigma = g.mean_std(obs)
    eps = torch.randn(mu.shape, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(a, (mu + sigma * eps).detach())
    torch.testing.assert_close(logp, g.log_prob(obs, a))
    assert logp.shape == ()
    torch.testing.assert_close(g.log_prob(obs, a.numpy()), g.log_prob(obs, a.double()))


def test_value_function_has_a_bias_by_default():
    names = [n for n, _ in ValueFunction(2, hidden=()).named_parameters()]
    assert names == ["v.0.weight", "v.0.bias"]


def test_value_function_table_messages_and_one_observation():
    V = ValueFunction.tabular(3, values=[1, 2, 3])  # ints read as floats
    torch.testing.assert_close(V(one_hot([0, 2], 3)), torch.tensor([1.0, 3.0]))
    torch.testing.assert_close(V(one_hot(1, 3)), torch.tensor(2.0))  # unbatched: a scalar
    assert [n for n, _ in V.named_parameters()] == ["v.0.weight"]
    for values, message in [
        ([1.0, 2.0], "values must have shape (3,), got (2,)"),
        ([1.0, np.inf, 0.0], "values contain NaN or infinite entries"),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            ValueFunction.tabular(3, values=values)
    with pytest.raises(ValueError, match=exactly("obs_dim must be a positive integer, got 0")):
        ValueFunction(0)
    p = SoftmaxPolicy.tabular(2, 2)
    with pytest.raises(
        ValueError, match=exactly("mask must allow at least one action in every state")
    ):
        p.probs(one_hot([0], 2), mask=torch.tensor([[False, False]]))


def test_network_construction_inputs_and_masks():
    from rl.policies import mlp

    assert mlp(2, 3, (4,))[0].bias is not None  # biases by default
    assert all(m.bias is not None for m in SoftmaxPolicy(2, 2).h if hasattr(m, "bias"))
    SoftmaxPolicy(2, 2, hidden=(1,))  # a hidden layer of one unit is allowed
    for call, message in [
        (lambda: SoftmaxPolicy(2.5, 2), "obs_dim must be a positive integer, got 2.5"),
        (lambda: SoftmaxPolicy(2, 0), "n_actions must be a positive integer, got 0"),
        (lambda: mlp(0, 1, ()), "in_dim must be a positive integer, got 0"),
        (lambda: mlp(2, 0, ()), "out_dim must be a positive integer, got 0"),
        (
            lambda: SoftmaxPolicy(3, 2, hidden=(), bias=True).table(),
            "table() needs the tabular case (hidden=(), bias=False)",
        ),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            call()
    p = SoftmaxPolicy.tabular(2, 2, logits=[[0.0, 1.0], [2.0, 0.0]])
    # observations as a list, a float64 array or tensor, one-hot indices of any integer type
    want = p.probs(one_hot([0, 1], 2))
    for obs in ([[1, 0], [0, 1]], np.eye(2), torch.eye(2, dtype=torch.float64)):
        torch.testing.assert_close(p.probs(obs), want)
    torch.testing.assert_close(p.probs(one_hot(np.array([0, 1], dtype=np.int32), 2)), want)
    torch.testing.assert_close(p.probs([1.0, 0.0]), want[0])  # one observation
    with pytest.raises(ValueError, match=exactly("observation contains NaN or infinite entries")):
        p.probs([np.nan, 0.0])
    with pytest.raises(ValueError, match=re.escape("observation must be an array of numbers (")):
        p.probs("ab")
    # masks: any integer 0/1 array, checked row by row and for shape
    obs = one_hot([0, 1], 2)
    masked = p.probs(obs, mask=np.array([[1, 0], [0, 1]]))
    torch.testing.assert_close(masked, torch.eye(2))
    with pytest.raises(ValueError, match="^mask must allow at least one action in every state$"):
        p.probs(obs, mask=torch.tensor([[True, False], [False, False]]))
    with pytest.raises(ValueError, match=exactly("mask must have shape (2, 2), got (3,)")):
        p.probs(obs, mask=torch.ones(3, dtype=torch.bool))
    # integer actions of any dtype
    torch.testing.assert_close(
        p.log_prob(obs, torch.tensor([0, 1], dtype=torch.int32)), p.log_prob(obs, [0, 1])
    )


def test_gaussian_actions_keep_float32_and_batches():
    g = GaussianPolicy(3, 2, hidden=(4,))
    obs = torch.randn(5, 3, generator=torch.Generator().manual_seed(0))
    a, logp = g.act(obs, generator=torch.Generator().manual_seed(1))
    assert logp.shape == (5,)
    lp = g.log_prob(obs, a.numpy().astype(np.float64))
    assert lp.dtype == torch.float32
    torch.testing.assert_close(lp, logp)
    grad_action = a.clone().requires_grad_(True)  # a tensor that needs grad is used as it is
    assert g.log_prob(obs, grad_action).shape == (5,)
