"""The IMM step as first written: the readable reference of :meth:`IMMTracker.step`.

:class:`~uavtrack.estimation.imm.IMMTracker` computes the same floats with fewer, larger NumPy
operations (bit for bit: tests/estimation/test_imm_fast.py); this class keeps the original loops
over the models, one small operation per model pair, as the specification it is checked against and
the baseline of benchmarks/imm_step.py. Not used by the package itself.
"""

from __future__ import annotations

import numpy as np

from uavtrack.estimation.imm import _LOG_2PI, IMMTracker


class ReferenceIMMTracker(IMMTracker):
    """:class:`IMMTracker` with the original step (same constructor, state and results)."""

    def step(self, z: np.ndarray, R: np.ndarray) -> None:
        z = np.asarray(z, dtype=np.float64).reshape(self.n, 2)
        R = np.asarray(R, dtype=np.float64).reshape(self.n, 2, 2)
        seen = np.asarray(np.isfinite(z).all(axis=1))
        if not np.isfinite(R[seen]).all():
            raise ValueError("step needs a finite R wherever z is finite")
        cbar = self._mix_and_predict()
        loglik = self._update(np.where(seen[:, None], z, 0.0),
                              np.where(seen[:, None, None], R, np.eye(2)), seen)
        # Mode probabilities: c_j L_j / sum; a missed detection has L_j = 1 for every model.
        loglik = np.where(seen[:, None], loglik, 0.0)
        weights = cbar * np.exp(loglik - loglik.max(axis=1, keepdims=True))
        self._mu = weights / weights.sum(axis=1, keepdims=True)
        self._combine()

    def _mix_and_predict(self) -> np.ndarray:
        m, mu, pi = self.num_models, self._mu, self.transition
        cbar = np.zeros_like(mu)
        for j in range(m):
            for i in range(m):
                cbar[:, j] += pi[i, j] * mu[:, i]
        mixed_x = np.zeros_like(self._mx)
        mixed_P = np.zeros_like(self._mP)
        for j in range(m):
            w = [pi[i, j] * mu[:, i] / cbar[:, j] for i in range(m)]  # omega_ij, (N,)
            for i in range(m):
                mixed_x[:, j] += w[i][:, None] * self._mx[:, i]
            for i in range(m):
                d = self._mx[:, i] - mixed_x[:, j]
                mixed_P[:, j] += w[i][:, None, None] * (d[:, :, None] * d[:, None, :]
                                                        + self._mP[:, i])
        self._mx = np.matmul(self.F, mixed_x[..., None])[..., 0]
        self._mP = np.matmul(np.matmul(self.F, mixed_P), self.FT) + self.Q
        return cbar

    def _update(self, z: np.ndarray, R: np.ndarray, seen: np.ndarray,
                every: bool = False) -> np.ndarray:  # every: the new step's hint, unused
        x, P = self._mx, self._mP
        y = z[:, None, :] - x[:, :, :2]  # (N, M, 2)
        S = P[:, :, :2, :2] + R[:, None]
        a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
        det = a * d - b * c
        S_inv = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2) / det[..., None, None]
        maha = (y[..., 0] * (S_inv[..., 0, 0] * y[..., 0] + S_inv[..., 0, 1] * y[..., 1])
                + y[..., 1] * (S_inv[..., 1, 0] * y[..., 0] + S_inv[..., 1, 1] * y[..., 1]))
        loglik = -0.5 * (maha + np.log(det) + 2.0 * _LOG_2PI)
        K = np.matmul(P[..., :, :2], S_inv)  # (N, M, 4, 2)
        x_new = x + np.matmul(K, y[..., None])[..., 0]
        I_KH = np.broadcast_to(np.eye(4), P.shape).copy()
        I_KH[..., :, :2] -= K
        P_new = (np.matmul(np.matmul(I_KH, P), I_KH.swapaxes(-1, -2))
                 + np.matmul(np.matmul(K, R[:, None]), K.swapaxes(-1, -2)))
        self._mx = np.where(seen[:, None, None], x_new, x)
        self._mP = np.where(seen[:, None, None, None], P_new, P)
        return loglik

    def _combine(self) -> None:
        mu = self._mu
        x = np.zeros((self.n, 4))
        for j in range(self.num_models):
            x += mu[:, j, None] * self._mx[:, j]
        P = np.zeros((self.n, 4, 4))
        for j in range(self.num_models):
            d = self._mx[:, j] - x
            P += mu[:, j, None, None] * (d[:, :, None] * d[:, None, :] + self._mP[:, j])
        self._x, self._P = x, P
