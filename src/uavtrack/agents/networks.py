"""Ensemble MLPs: K independent networks evaluated with one batched matmul per layer.

Layer i of the ensemble holds a weight of shape (M, in, out) and a bias of shape (M, 1, out), M
members, and computes ``torch.baddbmm(bias, x, weight)`` on x of shape (M, B, in). The weight is
stored as (in, out), the transpose of ``nn.Linear.weight``.

Storage: all parameters live in one flat (M, P) tensor ``flat`` and every layer tensor is a view
of it, so the optimiser and the soft target update are a handful of ops on one tensor, with
per-member learning rates and masks broadcast as (M, 1) columns. Several ensembles may view one
larger storage (the learner keeps a network and its target in one (2M, P) block, so that both are
evaluated in a single pass).

Gradients: ``backward`` is written out by hand (three lines per layer) instead of using
autograd. These networks are tiny, so the learner's speed is set by the number of tensor ops and
by autograd's per-node bookkeeping, not by arithmetic; the explicit backward returns the
gradient in the flat (M, P) layout and skips what is not needed (weight gradients of a frozen
critic, input gradients of the first layer). ``tests/agents/test_networks.py`` checks it against
autograd. The tensors never require grad, so no autograd graph is ever built.

``copies`` > 1 gives each agent several networks of the same shape (TD3's twin critics): member
m = k * copies + j is copy j of agent k, so an agent's members are contiguous.

Thin products (``thin_matmul``): a product with at most ``THIN_COLUMNS`` output columns (the
critic's 64 -> 1 and the actor's 64 -> 2 output layers, their weight gradients, the gradient to
the action) costs torch.bmm ~6 us per member on CPU, whatever its size: MKL's gemm packs the
(B, 64) operand for a single column. NumPy's matmul (OpenBLAS, gemv for one column) does the same
product in ~0.5-2 us. ``thin_matmul="numpy"`` (LearnerConfig.thin_matmul, CPU tensors only)
sends these products there: other float rounding than the default "torch", so an opt-in; an
agent still computes the same numbers in a group of any size as alone (NumPy applies the same
kernel to every member).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Literal, overload

import numpy as np
import torch
from torch import Tensor, nn

OUTPUTS = ("tanh", "identity")
THIN_MATMULS = ("torch", "numpy")
THIN_COLUMNS = 4
"""Products with at most this many output columns are "thin" (see ``thin_matmul``)."""


def check_shapes(
    expected: Mapping[str, tuple[int, ...]], given: Mapping[str, Tensor | np.ndarray], what: str
) -> None:
    """Raise ValueError naming the first missing, unexpected or mis-shaped tensor."""
    missing = [n for n in expected if n not in given]
    if missing:
        raise ValueError(f"{what}: missing tensor(s) {missing}")
    unexpected = [n for n in given if n not in expected]
    if unexpected:
        raise ValueError(f"{what}: unexpected tensor(s) {unexpected}")
    for name, shape in expected.items():
        got = tuple(given[name].shape)
        if got != tuple(shape):
            raise ValueError(f"{what}: tensor {name!r} has shape {got}, expected {tuple(shape)}")


def layer_layout(sizes: Sequence[int]) -> list[tuple[str, tuple[int, ...], int, int]]:
    """(name, per-member shape, start, stop) of every tensor in a flat parameter row."""
    layout: list[tuple[str, tuple[int, ...], int, int]] = []
    start = 0
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        for name, shape in ((f"l{i}.weight", (n_in, n_out)), (f"l{i}.bias", (1, n_out))):
            layout.append((name, shape, start, start + math.prod(shape)))
            start += math.prod(shape)
    return layout


def num_params(sizes: Sequence[int]) -> int:
    """Parameters of one member with layer sizes ``sizes``."""
    return layer_layout(sizes)[-1][3]


class EnsembleMLP:
    """K agents x ``copies`` MLPs with layer sizes ``sizes`` (e.g. (12, 64, 64, 2)).

    ReLU between layers; ``output`` is "tanh" (actor) or "identity" (critic). Use
    ``EnsembleMLP.init`` for PyTorch's default ``nn.Linear`` initialisation; the plain
    constructor gives zeros, or views ``flat`` (an (M, P) tensor) when given.
    The networks never build an autograd graph (see the module docstring).
    """

    def __init__(
        self,
        sizes: Sequence[int],
        num_agents: int,
        *,
        copies: int = 1,
        output: str = "identity",
        device: str | torch.device = "cpu",
        flat: Tensor | None = None,
        thin_matmul: str = "torch",
    ) -> None:
        sizes = tuple(int(s) for s in sizes)
        if len(sizes) < 2 or min(sizes) < 1:
            raise ValueError(f"sizes must be >= 2 positive ints, got {sizes}")
        if num_agents < 1 or copies < 1:
            raise ValueError(f"num_agents and copies must be >= 1, got {num_agents}, {copies}")
        if output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, got {output!r}")
        self.sizes = sizes
        self.num_agents = num_agents
        self.copies = copies
        self.num_members = num_agents * copies
        self.output = output
        self.layout = layer_layout(sizes)
        self.num_params = self.layout[-1][3]
        shape = (self.num_members, self.num_params)
        if flat is None:
            flat = torch.zeros(shape, device=device)
        elif tuple(flat.shape) != shape:
            raise ValueError(f"flat must have shape {shape}, got {tuple(flat.shape)}")
        self.flat = flat
        self.device = flat.device
        self.thin_matmul = "torch"
        self.set_thin_matmul(thin_matmul)
        self.weights = self.views(flat)
        # backward's weight-gradient buffer: given by use_grad_buffer, else made on first use
        self._grad: Tensor | None = None
        self._grad_views: list[Tensor] | None = None
        # What forward/backward use, per selection: all members (None) or copy j of every agent
        # (strided views over the members; TD3's Q1 is copy 0).
        self._sets: dict[int | None, tuple[list[Tensor], list[Tensor], bool]] = {
            None: self._weight_set(self.weights)}
        if copies > 1:
            for j in range(copies):
                self._sets[j] = self._weight_set([w[j::copies] for w in self.weights])
        else:
            self._sets[0] = self._sets[None]

    def set_thin_matmul(self, mode: str) -> None:
        """How thin products run: "torch" (torch.bmm, the default) or "numpy" (NumPy's matmul,
        faster, other rounding; the module docstring). "numpy" needs a CPU ensemble."""
        if mode not in THIN_MATMULS:
            raise ValueError(f"thin_matmul must be one of {THIN_MATMULS}, got {mode!r}")
        if mode == "numpy" and self.device.type != "cpu":
            raise ValueError(f"thin_matmul 'numpy' needs CPU tensors, not {self.device}")
        self.thin_matmul = mode
        self._np = mode == "numpy"

    # --- construction -------------------------------------------------------------------
    @classmethod
    def init(
        cls,
        sizes: Sequence[int],
        generators: Sequence[torch.Generator],
        *,
        copies: int = 1,
        output: str = "identity",
        device: str | torch.device = "cpu",
        flat: Tensor | None = None,
    ) -> EnsembleMLP:
        """PyTorch ``nn.Linear`` default init, one CPU ``torch.Generator`` per agent.

        W, b ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (kaiming-uniform with a = sqrt(5)); agent k draws
        its copies in order, layer by layer, W then b, from generator k only, exactly as
        ``nn.Linear`` layers built in sequence draw from the global generator. So agent k's
        weights depend on its generator only, never on K or the device.
        """
        net = cls(sizes, len(generators), copies=copies, output=output, device=device, flat=flat)
        rows = []
        for gen in generators:
            for _ in range(copies):
                row = []
                for n_in, n_out in zip(net.sizes[:-1], net.sizes[1:], strict=True):
                    w = torch.empty(n_out, n_in)
                    nn.init.kaiming_uniform_(w, a=math.sqrt(5), generator=gen)
                    b = torch.empty(n_out)
                    bound = 1.0 / math.sqrt(n_in)
                    nn.init.uniform_(b, -bound, bound, generator=gen)
                    row += [w.T.reshape(-1), b]
                rows.append(torch.cat(row))
        net.flat.copy_(torch.stack(rows))
        return net

    def _like(self, num_agents: int) -> EnsembleMLP:
        return EnsembleMLP(
            self.sizes, num_agents, copies=self.copies, output=self.output, device=self.device,
            thin_matmul=self.thin_matmul,
        )

    def agent(self, k: int) -> EnsembleMLP:
        """Agent k on its own, as a K=1 ensemble (a copy)."""
        if not 0 <= k < self.num_agents:
            raise IndexError(f"agent {k} out of range for {self.num_agents} agents")
        net = self._like(1)
        net.flat.copy_(self.flat[k * self.copies : (k + 1) * self.copies])
        return net

    @staticmethod
    def stack(nets: Sequence[EnsembleMLP]) -> EnsembleMLP:
        """Concatenate ensembles of equal shape along the agent dimension (a copy)."""
        if not nets:
            raise ValueError("stack needs at least one ensemble")
        first = nets[0]
        for i, n in enumerate(nets):
            if (n.sizes, n.copies, n.output) != (first.sizes, first.copies, first.output):
                raise ValueError(
                    f"cannot stack ensemble {i} (sizes {n.sizes}, copies {n.copies}, "
                    f"output {n.output}) with ensemble 0 (sizes {first.sizes}, "
                    f"copies {first.copies}, output {first.output})"
                )
        net = first._like(sum(n.num_agents for n in nets))
        net.flat.copy_(torch.cat([n.flat.to(first.device) for n in nets]))
        return net

    def use_grad_buffer(self, buf: Tensor) -> None:
        """Have ``backward`` write weight gradients into ``buf`` (M, P), e.g. an optimiser's."""
        if tuple(buf.shape) != tuple(self.flat.shape) or buf.device != self.device:
            raise ValueError(f"gradient buffer must be a {tuple(self.flat.shape)} tensor on "
                             f"{self.device}, got {tuple(buf.shape)} on {buf.device}")
        self._grad, self._grad_views = buf, self.views(buf)

    # --- evaluation -----------------------------------------------------------------------
    @staticmethod
    def _weight_set(ws: list[Tensor]) -> tuple[list[Tensor], list[Tensor], bool]:
        """(layer tensors, transposed weights for backward, single member?), all views."""
        return ws, [w.transpose(1, 2) for w in ws[0::2]], ws[0].shape[0] == 1

    def forward(self, x: Tensor, *, copy: int | None = None) -> Tensor:
        """Apply the ensemble to x of shape (K, B, in).

        Returns (K, B, out) when copies == 1 or ``copy`` picks one copy of every agent, else
        (K, copies, B, out).
        """
        return self.forward_keep(x, copy=copy)[0]

    __call__ = forward

    def forward_keep(self, x: Tensor, *, copy: int | None = None) -> tuple[Tensor, list[Tensor]]:
        """``forward`` that also returns the input of every layer, for ``backward``.

        The kept inputs are per member: (M, B, in_i), or (K, B, in_i) with ``copy``.
        """
        ws, _, single = self._sets[copy]
        if copy is None and self.copies > 1:
            x = x.repeat_interleave(self.copies, dim=0)
        inputs = []
        n_layers = len(ws) // 2
        for i in range(n_layers):
            inputs.append(x)
            x = _baddbmm(ws[2 * i + 1], x, ws[2 * i], single, self._np)
            if i < n_layers - 1:
                x = x.relu_()
        if self.output == "tanh":
            x = x.tanh_()
        if self.copies > 1 and copy is None:
            return x.view(self.num_agents, self.copies, *x.shape[1:]), inputs
        return x, inputs

    def _weight_grad_views(self) -> list[Tensor]:
        if self._grad_views is None:
            self.use_grad_buffer(torch.empty_like(self.flat))
        assert self._grad_views is not None
        return self._grad_views

    @overload
    def backward(self, inputs: Sequence[Tensor], out: Tensor, grad_out: Tensor, *,
                 weight_grad: Literal[True] = ..., copy: int | None = ...,
                 input_cols: slice | None = ...) -> tuple[Tensor, Tensor | None]: ...

    @overload
    def backward(self, inputs: Sequence[Tensor], out: Tensor, grad_out: Tensor, *,
                 weight_grad: Literal[False], copy: int | None = ...,
                 input_cols: slice) -> tuple[None, Tensor]: ...

    def backward(
        self,
        inputs: Sequence[Tensor],
        out: Tensor,
        grad_out: Tensor,
        *,
        weight_grad: bool = True,
        copy: int | None = None,
        input_cols: slice | None = None,
    ) -> tuple[Tensor | None, Tensor | None]:
        """Backpropagate ``grad_out`` = dL/d(out) through the layers seen in ``forward_keep``.

        inputs, out: what ``forward_keep`` returned; grad_out has the shape of out.
        Returns (dL/d(weights) as an (M, P) tensor in the ``flat`` layout, or None without
        ``weight_grad``; dL/d(x[..., input_cols]), or None without ``input_cols``). The weight
        gradient lives in a buffer of the ensemble that the next ``backward`` overwrites: clone
        it to keep it.
        """
        if weight_grad and copy is not None and self.copies > 1:
            raise ValueError("weight gradients need all copies (copy=None)")
        ws, wts, single = self._sets[copy]
        if out.dim() != 3:
            out = out.reshape(-1, *out.shape[-2:])  # (K, copies, B, o) -> (M, B, o)
            grad_out = grad_out.reshape(out.shape)
        dz = grad_out
        if self.output == "tanh":
            dz = torch.ops.aten.tanh_backward(dz, out)
        grads = self._weight_grad_views() if weight_grad else []
        d_input = None
        for i in reversed(range(len(ws) // 2)):
            h = inputs[i]
            if weight_grad:  # written straight into the flat layout
                torch.sum(dz, dim=1, keepdim=True, out=grads[2 * i + 1])
                _bmm(h.transpose(1, 2), dz, single, out=grads[2 * i], np_thin=self._np)
            if i > 0:
                # relu'(z) = [h > 0] with h = relu(z), this layer's input.
                dz = torch.ops.aten.threshold_backward(_bmm(dz, wts[i], single), h, 0)
            elif input_cols is not None:
                d_input = _bmm(dz, wts[0][:, :, input_cols], single, np_thin=self._np)
        return (self._grad if weight_grad else None), d_input

    # --- naming, checkpoints --------------------------------------------------------------
    def views(self, buf: Tensor) -> list[Tensor]:
        """Layer tensors, shaped (M, *shape), as views of a flat (M, P) buffer."""
        m = buf.shape[0]
        return [buf[:, a:b].view(m, *shape) for _, shape, a, b in self.layout]

    def named_views(self, buf: Tensor | None = None) -> dict[str, Tensor]:
        """name -> view of ``buf`` (default: the weights), shaped (K, *shape).

        Names are "l0.weight", "l0.bias", ...; with copies > 1, "q0.l0.weight", "q1.l0.weight",
        ... (copy j of every agent).
        """
        buf = self.flat if buf is None else buf
        out = {}
        for name, shape, a, b in self.layout:
            v = buf[:, a:b].view(self.num_agents, self.copies, *shape)
            if self.copies == 1:
                out[name] = v[:, 0]
            else:
                out.update({f"q{j}.{name}": v[:, j] for j in range(self.copies)})
        return out

    def state_dict(self) -> dict[str, Tensor]:
        """name -> contiguous CPU copy (safetensors refuses views that share memory)."""
        return {n: v.cpu().clone().contiguous() for n, v in self.named_views().items()}

    def load_state_dict(self, state: Mapping[str, Tensor], what: str = "EnsembleMLP") -> None:
        """Copy weights in after checking names and shapes (ValueError on any mismatch)."""
        load_named(self.named_views(), state, what)


def _np_bmm(a: Tensor, b: Tensor, out: Tensor | None = None) -> Tensor:
    """a @ b by NumPy's matmul on the tensors' memory (CPU; the ``thin_matmul`` option)."""
    if out is None:
        out = torch.empty(a.shape[0], a.shape[1], b.shape[2])
    np.matmul(a.numpy(), b.numpy(), out=out.numpy())
    return out


def _bmm(a: Tensor, b: Tensor, single: bool, out: Tensor | None = None,
         np_thin: bool = False) -> Tensor:
    """torch.bmm(a, b), the same for one member as for that member in a batch (``_baddbmm``).

    A product over one shared column (the gradient through a critic's 1-unit output layer) is
    an outer product: one rounded multiply per element, exactly what the broadcast ``a * b``
    computes, at a fraction of bmm's cost. With ``np_thin``, a product of at most
    ``THIN_COLUMNS`` output columns runs in NumPy (``thin_matmul``).
    """
    if a.shape[-1] == 1:
        return torch.mul(a, b, out=out)
    if np_thin and b.shape[-1] <= THIN_COLUMNS:
        return _np_bmm(a, b, out)
    if b.shape[-1] == 1:  # one output column: never through out=, which changes the kernel too
        if single:
            prod = torch.bmm(a.expand(2, -1, -1), b.expand(2, -1, -1))[:1]
        else:
            prod = torch.bmm(a, b)
        return prod if out is None else out.copy_(prod)
    return torch.bmm(a, b, out=out)


def _baddbmm(bias: Tensor, x: Tensor, w: Tensor, single: bool, np_thin: bool = False) -> Tensor:
    """torch.baddbmm(bias, x, w), the same for one member as for that member in a batch.

    PyTorch sends a thin matmul of batch one (one output column, as the critic's output layer,
    or one input column) through another kernel (MKL gemv) than the batched one, with other
    rounding. Such a product of a lone member therefore runs as two identical ones (zero-copy
    expands), so that agent k's arithmetic is bit for bit the same whatever K is and an agent
    trained in a batch follows its solo trajectory exactly. All other shapes already agree
    (tests/agents/test_networks.py, tests/agents/test_learner.py). With ``np_thin``, a layer of at
    most ``THIN_COLUMNS`` outputs runs in NumPy, then adds the bias (``thin_matmul``).
    """
    if np_thin and w.shape[-1] <= THIN_COLUMNS:
        return _np_bmm(x, w).add_(bias)
    if single and 1 in w.shape[-2:]:
        two = (t.expand(2, -1, -1) for t in (bias, x, w))
        return torch.baddbmm(*two)[:1]
    return torch.baddbmm(bias, x, w)


def load_named(target: Mapping[str, Tensor], state: Mapping[str, Tensor], what: str) -> None:
    """Copy ``state`` into the views ``target`` after checking every name and shape."""
    check_shapes({n: tuple(v.shape) for n, v in target.items()}, state, what)
    for name, view in target.items():
        view.copy_(torch.as_tensor(state[name]).to(view.device, view.dtype))


def actor_sizes(obs_dim: int, act_dim: int, hidden: Sequence[int]) -> tuple[int, ...]:
    """Actor obs -> hidden... -> act (docs/model.md §4.1: 12-64-64-2)."""
    return (obs_dim, *hidden, act_dim)


def critic_sizes(obs_dim: int, act_dim: int, hidden: Sequence[int]) -> tuple[int, ...]:
    """Critic (obs, act) concatenated -> hidden... -> 1 (docs/model.md §4.1: 14-64-64-1)."""
    return (obs_dim + act_dim, *hidden, 1)
