"""Adam for K agents stacked in one flat parameter block, each with its own rate and step count."""

from __future__ import annotations

import functools

import numpy as np
import torch
from torch import Tensor

_LARGEST_SUBNORMAL = float(np.nextafter(np.finfo(np.float32).smallest_normal, 0, dtype=np.float32))


@functools.lru_cache(maxsize=4)
def _adam_table(beta1: float, beta2: float, eps: float, size: int = 1 << 15) -> np.ndarray:
    """Adam's per-step scalars by step count t, as rows (float64).

    Row t >= 1: [1 - b1, 1 - b2, eps sqrt(bc2), -sqrt(bc2) / bc1], bc_i = 1 - b_i^t; row 0 (no
    step) is [0, 0, eps, 0], an exact no-op. Beyond ``size`` the rows no longer change in float32.
    """
    t = np.arange(size, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        bc1, bc2 = 1.0 - beta1**t, 1.0 - beta2**t
        table = np.stack(
            [np.full(size, 1.0 - beta1), np.full(size, 1.0 - beta2), eps * np.sqrt(bc2),
             -np.sqrt(bc2) / bc1],
            axis=1,
        )
    table[0] = [0.0, 0.0, eps, 0.0]
    saturated = np.array([1.0 - beta1, 1.0 - beta2, eps, -1.0], dtype=np.float32)
    assert np.array_equal(table[-1].astype(np.float32), saturated), "Adam table too short"
    return table


class BatchedAdam:
    """Adam on a flat (M, P) parameter tensor: one learning rate and one step count per member.

    torch.optim.Adam cannot do this: its lr and step count belong to a parameter group, shared by
    all K agents stacked in one tensor, and it cannot leave some rows untouched. Here a member
    outside the mask keeps its parameters, moments and step count bit for bit (its update
    weights are exact zeros). Arithmetic: PyTorch's Adam (betas (0.9, 0.999), eps 1e-8, no
    weight decay, no amsgrad), with the bias corrections folded into two per-member scalars:
    p -= lr sqrt(bc2)/bc1 * m / (sqrt(v) + eps sqrt(bc2)), equal to torch's
    p -= lr/bc1 * m / (sqrt(v)/sqrt(bc2) + eps) up to rounding.

    Subnormal moments are set to zero after every step (as flush-to-zero hardware would). The
    moments of a unit whose gradient is exactly zero (a dead ReLU) decay geometrically into the
    subnormal range, where x86 arithmetic takes a microcode assist per element, ~6x slower per
    op: a fifth of the critic's moments sat there at the end of the curriculum. A subnormal
    m moves a weight by less than 1e-28 (lr <= 1), far below a float32 ulp of any weight, so
    the weights do not change: trained weights were bit for bit the same with and without the
    flush (tests/agents/test_learner.py, and the shipped curriculum retrained).
    """

    def __init__(
        self,
        params: Tensor,
        lr: np.ndarray,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.params = params
        self.lr = np.broadcast_to(np.asarray(lr, dtype=np.float64), (params.shape[0],)).copy()
        self.beta1, self.beta2 = betas
        self.eps = eps
        # m and v in one (2, M, P) block and g, g^2 in another, so that one lerp updates both
        # moments and one op flushes both. ``grad`` is where a backward pass may write the
        # gradient directly (EnsembleMLP.use_grad_buffer), sparing step() a copy.
        self._moments = torch.zeros((2, *params.shape), device=params.device)
        self.exp_avg, self.exp_avg_sq = self._moments.unbind(0)
        self._work = torch.empty_like(self._moments)
        self.grad = self._work[0]
        m = params.shape[0]
        self.steps = np.zeros(m, dtype=np.int64)
        # Per-step scalars: a (4, T, 1) table lookup times (4, M, 1) constants (lr on the step
        # size) written into one (4, M, 1) buffer that the torch coefficients view (and copy,
        # off the CPU), so a step costs a few numpy calls and no tensor creation.
        self._table = np.ascontiguousarray(_adam_table(self.beta1, self.beta2, eps).T[..., None])
        self._scale = np.ones((4, m, 1))
        self._scale[3, :, 0] = self.lr
        self._row = np.zeros(m, dtype=np.int64)
        self._coef = np.zeros((4, m, 1), dtype=np.float32)
        self._coef_cpu = torch.from_numpy(self._coef)
        on_cpu = params.device.type == "cpu"
        self._coef_dev = self._coef_cpu if on_cpu else self._coef_cpu.to(params.device)
        self._weights = self._coef_dev[:2]  # (2, M, 1): the lerp weights of m and v
        self._eps, self._step = self._coef_dev[2], self._coef_dev[3]

    def step(self, grad: Tensor, mask: np.ndarray) -> None:
        """Apply one Adam step to the members in ``mask`` (M,) using ``grad`` (M, P) (best
        ``self.grad`` itself, filled in place)."""
        self.steps += mask
        np.minimum(self.steps, self._table.shape[1] - 1, out=self._row)
        self._row *= mask  # row 0: no update
        np.multiply(self._table[:, self._row], self._scale, out=self._coef)
        if self._coef_dev is not self._coef_cpu:
            self._coef_dev.copy_(self._coef_cpu)
        work = self._work
        if grad is not self.grad:
            self.grad.copy_(grad)
        torch.mul(work[0], work[0], out=work[1])
        # m <- m + (1 - b1)(g - m), v <- v + (1 - b2)(g^2 - v): exact no-ops where the weight is 0.
        self._moments.lerp_(work, self._weights)
        torch.ops.aten.hardshrink.out(self._moments, _LARGEST_SUBNORMAL, out=self._moments)
        # sqrt(v + 1e-32), not sqrt(v): torch's CPU sqrt is ~20x slower on exact zeros (v of
        # dead units); 1e-32 vanishes in v or in eps sqrt(bc2) ~ 1e-8, so the step is unchanged.
        tmp = work[1]  # g^2 is spent: scratch for the elementwise chain
        torch.add(self.exp_avg_sq, 1e-32, out=tmp).sqrt_().add_(self._eps)
        self.params.addcmul_(torch.div(self.exp_avg, tmp, out=tmp), self._step)
