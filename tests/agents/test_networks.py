"""Ensemble MLPs: equal to plain torch modules per agent, PyTorch init, hand-written backward."""

from __future__ import annotations

import math

import pytest
import safetensors.torch
import torch
from _nets import as_sequential
from torch import nn

from uavtrack.agents.networks import EnsembleMLP, actor_sizes, critic_sizes, num_params

ACTOR = actor_sizes(12, 2, (64, 64))
CRITIC = critic_sizes(12, 2, (64, 64))


def _gens(seeds):
    return [torch.Generator().manual_seed(s) for s in seeds]


def test_sizes_match_spec():
    assert ACTOR == (12, 64, 64, 2) and CRITIC == (14, 64, 64, 1)
    assert num_params(ACTOR) == 12 * 64 + 64 + 64 * 64 + 64 + 64 * 2 + 2


@pytest.mark.parametrize(("sizes", "output", "copies"), [
    (ACTOR, "tanh", 1), (CRITIC, "identity", 1), (CRITIC, "identity", 2), ((5, 7, 3), "tanh", 1),
])
def test_forward_equals_sequential_per_agent(sizes, output, copies):
    net = EnsembleMLP.init(sizes, _gens([3, 1, 4]), copies=copies, output=output)
    x = torch.randn(3, 16, sizes[0], generator=torch.Generator().manual_seed(0))
    y = net(x)
    assert y.shape == ((3, 16, sizes[-1]) if copies == 1 else (3, copies, 16, sizes[-1]))
    for k in range(3):
        for j in range(copies):
            ref = as_sequential(net, k * copies + j)(x[k])
            got = y[k] if copies == 1 else y[k, j]
            torch.testing.assert_close(got, ref, atol=1e-6, rtol=0)
            torch.testing.assert_close(net(x, copy=j)[k], ref, atol=1e-6, rtol=0)


def test_init_is_pytorch_linear_default():
    # nn.Linear layers built in sequence from the global generator seeded s draw exactly what
    # the ensemble draws from torch.Generator().manual_seed(s).
    torch.manual_seed(11)
    lins = [nn.Linear(i, o) for i, o in zip(ACTOR[:-1], ACTOR[1:], strict=True)]
    net = EnsembleMLP.init(ACTOR, _gens([11]), output="tanh")
    for i, lin in enumerate(lins):
        torch.testing.assert_close(net.weights[2 * i][0], lin.weight.detach().T, atol=0, rtol=0)
        torch.testing.assert_close(net.weights[2 * i + 1][0, 0], lin.bias.detach(), atol=0, rtol=0)
        bound = 1 / math.sqrt(lin.in_features)
        assert net.weights[2 * i].abs().max() <= bound


def test_init_per_agent_independent_of_k():
    big = EnsembleMLP.init(CRITIC, _gens([5, 6, 7, 8]), copies=2)
    alone = EnsembleMLP.init(CRITIC, _gens([7]), copies=2)
    assert torch.equal(big.flat[4:6], alone.flat)
    assert torch.equal(big.agent(2).flat, alone.flat)
    assert not torch.equal(big.flat[0], big.flat[1])  # twin copies differ


@pytest.mark.parametrize(("sizes", "output", "copies"), [
    (ACTOR, "tanh", 1), (CRITIC, "identity", 2),
])
def test_backward_matches_autograd(sizes, output, copies):
    net = EnsembleMLP.init(sizes, _gens([0, 1]), copies=copies, output=output)
    g = torch.Generator().manual_seed(1)
    x = torch.randn(2, 32, sizes[0], generator=g)
    target = torch.randn(2 * copies, 32, sizes[-1], generator=g)

    # Reference: autograd through the same maths on a leaf copy of the flat weights.
    flat = net.flat.clone().requires_grad_(True)
    xr = x.clone().requires_grad_(True)
    h = xr.repeat_interleave(copies, 0)
    ws = net.views(flat)
    for i in range(len(ws) // 2):
        h = torch.baddbmm(ws[2 * i + 1], h, ws[2 * i])
        h = torch.relu(h) if i < len(ws) // 2 - 1 else h
    h = torch.tanh(h) if output == "tanh" else h
    loss = ((h - target) ** 2).sum()
    d_flat, d_x = torch.autograd.grad(loss, [flat, xr])

    out, inputs = net.forward_keep(x)
    grad, d_in = net.backward(inputs, out, 2 * (out.reshape(target.shape) - target),
                              input_cols=slice(3, None))
    torch.testing.assert_close(grad, d_flat, atol=1e-5, rtol=1e-5)
    # With copies the input gradient is per member; autograd sums them over the copies.
    torch.testing.assert_close(d_in.view(2, copies, 32, -1).sum(1), d_x[..., 3:],
                               atol=1e-5, rtol=1e-5)


def test_backward_writes_into_a_given_grad_buffer():
    net = EnsembleMLP.init(ACTOR, _gens([0, 1]), output="tanh")
    x = torch.randn(2, 8, ACTOR[0])
    out, inputs = net.forward_keep(x)
    expected, _ = net.backward(inputs, out, torch.ones_like(out))
    expected = expected.clone()
    buf = torch.full_like(net.flat, float("nan"))
    net.use_grad_buffer(buf)
    grad, _ = net.backward(inputs, out, torch.ones_like(out))
    assert grad is buf and torch.equal(buf, expected)
    with pytest.raises(ValueError, match=r"must be a \(2, \d+\) tensor on cpu, got \(1, \d+\)"):
        net.use_grad_buffer(buf[:1])


def test_backward_single_copy_input_grad():
    net = EnsembleMLP.init(CRITIC, _gens([0, 1]), copies=2)
    x = torch.randn(2, 8, 14, requires_grad=True)
    out, inputs = net.forward_keep(x.detach(), copy=0)
    _, d_in = net.backward(inputs, out, torch.ones_like(out), weight_grad=False, copy=0,
                           input_cols=slice(12, None))
    # autograd reference on the copy-0 weights only
    ref = as_sequential(net, 0)(x[0]).sum() + as_sequential(net, 2)(x[1]).sum()
    (dx,) = torch.autograd.grad(ref, [x])
    torch.testing.assert_close(d_in, dx[..., 12:], atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="all copies"):
        net.backward(inputs, out, torch.ones_like(out), copy=0)


def test_agent_stack_round_trip():
    net = EnsembleMLP.init(CRITIC, _gens([1, 2, 3]), copies=2)
    parts = [net.agent(k) for k in range(3)]
    assert all(p.num_agents == 1 and p.flat.shape == (2, net.num_params) for p in parts)
    assert torch.equal(EnsembleMLP.stack(parts).flat, net.flat)
    with pytest.raises(ValueError, match="cannot stack"):
        EnsembleMLP.stack([net, EnsembleMLP.init(CRITIC, _gens([1]))])
    with pytest.raises(IndexError):
        net.agent(3)


def test_state_dict_safetensors_round_trip_and_shape_errors(tmp_path):
    net = EnsembleMLP.init(CRITIC, _gens([1, 2]), copies=2)
    state = net.state_dict()
    assert set(state) == {f"q{j}.l{i}.{p}" for j in range(2) for i in range(3)
                          for p in ("weight", "bias")}
    assert state["q1.l0.weight"].shape == (2, 14, 64)
    torch.testing.assert_close(state["q1.l0.weight"][1], net.weights[0][3], atol=0, rtol=0)
    safetensors.torch.save_file(state, tmp_path / "c.safetensors")
    other = EnsembleMLP(CRITIC, 2, copies=2)
    other.load_state_dict(safetensors.torch.load_file(tmp_path / "c.safetensors"))
    assert torch.equal(other.flat, net.flat)

    bad = dict(state, **{"q0.l1.weight": torch.zeros(2, 64, 32)})
    with pytest.raises(ValueError, match=r"'q0\.l1\.weight' has shape \(2, 64, 32\), "
                                         r"expected \(2, 64, 64\)"):
        other.load_state_dict(bad)
    with pytest.raises(ValueError, match="missing"):
        other.load_state_dict({k: v for k, v in state.items() if k != "q0.l2.bias"})
    with pytest.raises(ValueError, match="unexpected"):
        other.load_state_dict(dict(state, extra=torch.zeros(1)))


def test_products_equal_torch_bit_for_bit_alone_and_in_a_batch():
    # _bmm/_baddbmm choose kernels by shape; each must give torch.bmm's batched numbers exactly,
    # for a lone member as for the same member inside a batch (what keeps agents independent).
    from uavtrack.agents.networks import _baddbmm, _bmm

    g = torch.Generator().manual_seed(3)
    shapes = [((128, 1), (1, 64)), ((128, 64), (64, 1)), ((64, 128), (128, 1)),
              ((128, 64), (64, 64)), ((128, 14), (14, 64)), ((1, 12), (12, 64))]
    for (r, c), (_, o) in shapes:
        a, b = torch.randn(3, r, c, generator=g), torch.randn(3, c, o, generator=g)
        bias = torch.randn(3, 1, o, generator=g)
        batched = torch.bmm(a, b)
        assert torch.equal(_bmm(a, b, single=False), batched)
        assert torch.equal(_bmm(a[1:2], b[1:2], single=True), batched[1:2])
        out = torch.empty(1, r, o)
        assert torch.equal(_bmm(a[1:2], b[1:2], single=True, out=out), batched[1:2])
        added = torch.baddbmm(bias, a, b)
        assert torch.equal(_baddbmm(bias, a, b, single=False), added)
        assert torch.equal(_baddbmm(bias[1:2], a[1:2], b[1:2], single=True), added[1:2])
