"""Interacting-multiple-model (IMM) tracker of a ground target, batched over N worlds.

The target is tracked in world coordinates with the state ``[x, y, vx, vy]`` (m, m/s). The IMM
runs M = 3 linear Kalman filters side by side, one per motion model, and mixes them through a
Markov chain on the model index (Blom & Bar-Shalom, 1988):

| model | index | transition over one step dt | process noise |
|---|---|---|---|
| constant velocity (CV) | 0 | straight line | ``accel_noise`` |
| coordinated turn, +omega | 1 | exact arc at ``turn_rate`` (left) | ``turn_accel_noise`` |
| coordinated turn, -omega | 2 | exact arc at ``-turn_rate`` (right) | ``turn_accel_noise`` |

Process noise is discrete white-noise acceleration per axis: ``Q = s^2 G G^T`` with
``G = [dt^2/2, dt]`` (s the acceleration std in m/s^2). The Markov matrix keeps a model with
``stay_probability`` per step and moves to each other model with ``(1 - p) / (M - 1)``.

Measurements are range and bearing taken from the UAV's noisy (GNSS) position;
:func:`polar_to_cartesian` turns them into a Cartesian position ``z`` with covariance ``R``, so
every model's update is a linear Kalman update with ``H = [I 0]`` and the whole IMM is exact
linear algebra. A missed detection (a NaN row of ``z``) only predicts: the estimate coasts on the
mixed models, the covariance grows and the model probabilities follow the Markov chain.

State of an :class:`IMMTracker` (float64, leading axis the N worlds):

| array | shape | meaning |
|---|---|---|
| ``x`` | (N, 4) | combined estimate ``[x, y, vx, vy]`` |
| ``P`` | (N, 4, 4) | combined covariance (model spread included) |
| ``mu`` | (N, M) | model probabilities, rows sum to 1 |
| ``model_x`` | (N, M, 4) | model-conditioned estimates |
| ``model_P`` | (N, M, 4, 4) | model-conditioned covariances |

Parameters (constructor keywords):

| parameter | default | meaning |
|---|---|---|
| ``dt`` | (required) | step, s (the world's is 0.1 s) |
| ``turn_rate`` | 0.25 rad/s | turn rate of the two CT models |
| ``accel_noise`` | 0.5 m/s^2 | acceleration std of the CV model |
| ``turn_accel_noise`` | 1.0 m/s^2 | acceleration std of the CT models |
| ``stay_probability`` | 0.98 | probability of keeping the model for one step |
| ``init_speed_std`` | 20 m/s | per-axis velocity std at reset (velocity 0) |

How the defaults were chosen (``python tests/estimation/test_imm.py tune``, a coordinate search on
the validation seeds 9000-9003 of ``tests/estimation/test_imm.py``, disjoint from its test seeds):
200 worlds x 400 steps of the world's random target (CV/CT segments of 2-8 s, turn rates uniform in
+-0.3 rad/s, 20 m/s) at ranges 20-150 m, range noise 3 m, bearing noise 2 deg, GNSS white
noise 1.5 m, 20 % missed detections in bursts of mean length 5 (raw measurement, the last one
held while missed: RMSE 7.68 m); score = position RMSE from 2 s on, and the same without misses
with its mean position NEES (2 if consistent):

| turn rate | CV / CT noise | stay | RMSE, misses | RMSE, none | NEES |
|---|---|---|---|---|---|
| 0.15 | 0.5 / 1.0 | 0.95 | 2.51 | 1.92 | 2.45 |
| 0.2 | 0.5 / 1.0 | 0.95 | 2.34 | 1.77 | 1.81 |
| 0.25 | 0.5 / 1.0 | 0.9 | 2.39 | 1.81 | 1.73 |
| 0.25 | 0.5 / 1.0 | 0.95 | 2.34 | 1.77 | 1.66 |
| **0.25** | **0.5 / 1.0** | **0.98** | **2.26** | **1.69** | **1.72** |
| 0.25 | 0.5 / 1.0 | 0.99 | 2.30 | 1.70 | 1.92 |
| 0.25 | 0.25 / 0.5 | 0.98 | 2.26 | 1.68 | 1.78 |
| 0.25 | 1.0 / 2.0 | 0.98 | 2.29 | 1.73 | 1.66 |
| 0.3 | 0.5 / 1.0 | 0.98 | 2.32 | 1.74 | 1.72 |

(In a first, wider grid turn rate 0.1 gave 2.8-3.9 m and NEES 2.8-10; stay 0.8 gives
2.5-3.0 m.) The process noise matters
little (2.256 m at 0.25 / 0.5 against 2.264 m at the default 0.5 / 1.0); the default takes the
larger one because it degrades less off the design point: on agile targets (turn rates in
+-0.6 rad/s) it gives 4.20 m and NEES 6.8 against 4.51 m and 9.0. For such targets raise
``turn_rate`` with the world's ``target_omega_max`` (about 0.8 of it): at 0.5 rad/s the agile
tracks give 2.85 m and NEES 1.93. ``init_speed_std`` (20 m/s, about the target speed) only
shapes the first second or two and was not tuned.

Not modelled: a slowly drifting GNSS bias (it shifts ``z`` and so the estimate; relative to the
UAV's own observed position it cancels), and the small bias of the polar-to-Cartesian
conversion (about ``r sigma_b^2 / 2``: 0.09 m at 150 m and 2 deg). Everything is deterministic.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

_LOG_2PI = float(np.log(2.0 * np.pi))
_TWO_LOG_2PI = 2.0 * _LOG_2PI
_EYE2 = np.eye(2)
_EYE4 = np.eye(4)
STATE_KEYS = ("model_x", "model_P", "mu", "x", "P")
MODEL_NAMES = ("cv", "ct+", "ct-")


def polar_to_cartesian(
    uav_position: np.ndarray,
    uav_heading: np.ndarray,
    distance: np.ndarray,
    bearing: np.ndarray,
    distance_std: float | np.ndarray,
    bearing_std: float | np.ndarray,
    gnss_std: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Target position measurement in world coordinates and its covariance, for N worlds.

    ``z = p_hat + r [cos(h + beta), sin(h + beta)]`` from the UAV's observed position ``p_hat``
    (N, 2), its heading ``h`` (N,), the measured range ``r`` (N,) and bearing ``beta`` (N,,
    relative to the heading). ``R = J diag(sigma_r^2, sigma_b^2) J^T + sigma_gnss^2 I`` with
    ``J`` the Jacobian of the polar-to-Cartesian map at the measured ``r, h + beta``. The stds
    are scalars or (N,) arrays (m, rad, m). A NaN range or bearing (missed detection) gives a
    NaN row of ``z`` and NaN ``R``. Returns ``z`` (N, 2) and ``R`` (N, 2, 2).
    """
    p = np.asarray(uav_position, dtype=np.float64)
    r = np.asarray(distance, dtype=np.float64)
    theta = np.asarray(uav_heading, dtype=np.float64) + np.asarray(bearing, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    east, north = p[..., 0] + r * c, p[..., 1] + r * s
    z = np.empty((*np.broadcast_shapes(east.shape, north.shape), 2),
                 dtype=np.result_type(east, north))  # np.stack(axis=-1), without its overhead
    z[..., 0], z[..., 1] = east, north
    var_r = np.square(np.asarray(distance_std, dtype=np.float64))
    var_t = np.square(r * np.asarray(bearing_std, dtype=np.float64))  # cross-range variance
    var_g = np.square(np.asarray(gnss_std, dtype=np.float64))
    R = np.empty((*z.shape[:-1], 2, 2))
    # J = [[c, -r s], [s, r c]]: the radial and the cross-range direction.
    R[..., 0, 0] = var_r * c * c + var_t * s * s + var_g
    R[..., 1, 1] = var_r * s * s + var_t * c * c + var_g
    R[..., 0, 1] = R[..., 1, 0] = (var_r - var_t) * c * s
    return z, R


def transition_matrix(dt: float, turn_rate: float = 0.0) -> np.ndarray:
    """State transition (4, 4) of ``[x, y, vx, vy]`` over ``dt``: the exact coordinated turn at
    ``turn_rate`` (rad/s, positive turns left), the constant-velocity model where it is 0."""
    w = float(turn_rate)
    if abs(w) < 1e-12:
        return np.array([[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt],
                         [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    s, c = np.sin(w * dt), np.cos(w * dt)
    return np.array([[1.0, 0.0, s / w, -(1.0 - c) / w],
                     [0.0, 1.0, (1.0 - c) / w, s / w],
                     [0.0, 0.0, c, -s],
                     [0.0, 0.0, s, c]])


def process_noise(dt: float, accel_std: float) -> np.ndarray:
    """Discrete white-noise acceleration (4, 4): per axis ``accel_std^2 G G^T``,
    ``G = [dt^2/2, dt]``."""
    q = float(accel_std) ** 2
    a, b, d = dt**4 / 4.0, dt**3 / 2.0, dt**2
    return q * np.array([[a, 0.0, b, 0.0], [0.0, a, 0.0, b],
                         [b, 0.0, d, 0.0], [0.0, b, 0.0, d]])


def markov_matrix(num_models: int, stay_probability: float) -> np.ndarray:
    """Model transition matrix (M, M): row i = P(next model | model i)."""
    off = (1.0 - stay_probability) / (num_models - 1)
    pi = np.full((num_models, num_models), off)
    np.fill_diagonal(pi, stay_probability)
    return pi


class IMMTracker:
    """IMM filter (CV, CT +omega, CT -omega) of N targets; see the module docstring.

    ``reset(worlds, z, R)`` starts the given worlds at a first measurement; ``step(z, R)``
    predicts all worlds one ``dt`` and updates those whose row of ``z`` is finite. The loops
    run over the M models and the state dims only; the worlds are one NumPy axis, and world i of
    a batch evolves exactly as a tracker of that world alone.

    Fixed after construction: ``F`` and ``Q`` (M, 4, 4), the models' transitions and process
    noises in the order of ``MODEL_NAMES``; ``transition`` (M, M), the Markov matrix; ``mu0``
    (M,), the model probabilities at reset (uniform).
    """

    def __init__(
        self,
        num_worlds: int,
        dt: float,
        turn_rate: float = 0.25,
        accel_noise: float = 0.5,
        turn_accel_noise: float = 1.0,
        stay_probability: float = 0.98,
        init_speed_std: float = 20.0,
    ) -> None:
        if num_worlds < 1:
            raise ValueError(f"num_worlds must be >= 1, got {num_worlds}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        if not turn_rate > 0:
            raise ValueError(f"turn_rate must be > 0, got {turn_rate}")
        if accel_noise < 0 or turn_accel_noise < 0:
            raise ValueError("accel_noise and turn_accel_noise must be >= 0")
        if not 0.0 < stay_probability < 1.0:
            raise ValueError(f"stay_probability must lie in (0, 1), got {stay_probability}")
        if not init_speed_std > 0:
            raise ValueError(f"init_speed_std must be > 0, got {init_speed_std}")
        self.n = int(num_worlds)
        self.dt = float(dt)
        self.turn_rate = float(turn_rate)
        self.init_speed_std = float(init_speed_std)
        rates = (0.0, self.turn_rate, -self.turn_rate)
        noises = (accel_noise, turn_accel_noise, turn_accel_noise)
        self.num_models = m = len(rates)
        self.F = np.stack([transition_matrix(self.dt, w) for w in rates])  # (M, 4, 4)
        self.FT = np.ascontiguousarray(self.F.transpose(0, 2, 1))
        self.Q = np.stack([process_noise(self.dt, s) for s in noises])  # (M, 4, 4)
        self.transition = markov_matrix(m, stay_probability)  # (M, M)
        self.mu0 = np.full(m, 1.0 / m)
        self._mx = np.zeros((self.n, m, 4))
        self._mP = np.broadcast_to(np.eye(4), (self.n, m, 4, 4)).copy()
        self._mu = np.broadcast_to(self.mu0, (self.n, m)).copy()
        self._x = np.zeros((self.n, 4))
        self._P = np.broadcast_to(np.eye(4), (self.n, 4, 4)).copy()
        self._eyes = np.empty((0, 4, 4))  # I of I - K H, made at the first step

    # ---------------------------------------------------------------- views
    @property
    def x(self) -> np.ndarray:
        """Combined estimate (N, 4) ``[x, y, vx, vy]`` (a copy)."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:
        """Combined covariance (N, 4, 4) (a copy)."""
        return self._P.copy()

    @property
    def mu(self) -> np.ndarray:
        """Model probabilities (N, M), in the order of ``MODEL_NAMES`` (a copy)."""
        return self._mu.copy()

    @property
    def model_x(self) -> np.ndarray:
        """Model-conditioned estimates (N, M, 4) (a copy)."""
        return self._mx.copy()

    @property
    def model_P(self) -> np.ndarray:
        """Model-conditioned covariances (N, M, 4, 4) (a copy)."""
        return self._mP.copy()

    # ---------------------------------------------------------------- reset / step
    def reset(self, worlds: np.ndarray, z: np.ndarray, R: np.ndarray) -> None:
        """Start ``worlds`` (int indices, or a boolean mask of length N) at the position
        measurements ``z`` (len, 2) with covariances ``R`` (len, 2, 2): position ``z``, velocity
        0 with per-axis std ``init_speed_std``, every model alike, uniform model probabilities.
        ``z`` and ``R`` must be finite (a world with no measurement yet waits, or is reset at a
        broad prior)."""
        idx = np.arange(self.n)[np.asarray(worlds)]
        z = np.asarray(z, dtype=np.float64).reshape(len(idx), 2)
        R = np.asarray(R, dtype=np.float64).reshape(len(idx), 2, 2)
        if not (np.isfinite(z).all() and np.isfinite(R).all()):
            raise ValueError("reset needs finite measurements z and covariances R")
        x0 = np.zeros((len(idx), 4))
        x0[:, :2] = z
        P0 = np.zeros((len(idx), 4, 4))
        P0[:, :2, :2] = R
        P0[:, 2, 2] = P0[:, 3, 3] = self.init_speed_std**2
        self._mx[idx] = x0[:, None]
        self._mP[idx] = P0[:, None]
        self._mu[idx] = self.mu0
        self._x[idx] = x0
        self._P[idx] = P0

    def step(self, z: np.ndarray, R: np.ndarray) -> None:
        """Advance every world by ``dt``: mix, predict each model, then update the worlds whose
        row of ``z`` (N, 2) is finite with covariance ``R`` (N, 2, 2). A NaN row (missed
        detection) only predicts; its ``R`` is ignored."""
        z = np.asarray(z, dtype=np.float64).reshape(self.n, 2)
        R = np.asarray(R, dtype=np.float64).reshape(self.n, 2, 2)
        # ufunc reductions called directly: ndarray.all/max/sum are these same reductions
        # behind a Python wrapper that costs more than the work at small N.
        seen = np.logical_and.reduce(np.isfinite(z), axis=1)
        count = int(np.count_nonzero(seen))
        every = count == self.n
        if not np.logical_and.reduce(np.isfinite(R if every else R[seen]), axis=None):
            raise ValueError("step needs a finite R wherever z is finite")
        cbar = self._mix_and_predict()
        if count == 0:  # every detection missed: L_j = 1 for every model, exp(0) = 1 exactly
            self._mu = cbar / np.add.reduce(cbar, axis=1, keepdims=True)
            self._combine()
            return
        # z enters only elementwise, so it needs no copy where every row is seen; R goes to
        # np.matmul and keeps the array np.where makes (the same layout as always).
        loglik = self._update(z if every else np.where(seen[:, None], z, 0.0),
                              np.where(seen[:, None, None], R, _EYE2), seen, every)
        # Mode probabilities: c_j L_j / sum; a missed detection has L_j = 1 for every model.
        if not every:
            loglik = np.where(seen[:, None], loglik, 0.0)
        weights = cbar * np.exp(loglik - np.maximum.reduce(loglik, axis=1, keepdims=True))
        self._mu = weights / np.add.reduce(weights, axis=1, keepdims=True)
        self._combine()

    # ---------------------------------------------------------------- checkpoints
    def state(self) -> dict[str, np.ndarray]:
        """Copies of every array that defines the tracker (keys ``STATE_KEYS``)."""
        return {"model_x": self._mx.copy(), "model_P": self._mP.copy(), "mu": self._mu.copy(),
                "x": self._x.copy(), "P": self._P.copy()}

    def load_state(self, state: Mapping[str, np.ndarray]) -> None:
        """Restore a :meth:`state` of a tracker with the same N and M (parameters are not part
        of the state; construct the tracker with the same ones)."""
        shapes = {"model_x": self._mx.shape, "model_P": self._mP.shape, "mu": self._mu.shape,
                  "x": self._x.shape, "P": self._P.shape}
        arrays = {}
        for key, shape in shapes.items():
            if key not in state:
                raise KeyError(f"tracker state lacks {key!r}")
            arr = np.array(state[key], dtype=np.float64)
            if arr.shape != shape:
                raise ValueError(f"tracker state {key!r} has shape {arr.shape}, expected {shape}")
            arrays[key] = arr
        self._mx, self._mP, self._mu = arrays["model_x"], arrays["model_P"], arrays["mu"]
        self._x, self._P = arrays["x"], arrays["P"]

    # ---------------------------------------------------------------- internals
    # Speed at small N comes from few NumPy calls: the loops over model pairs of the original
    # step (uavtrack.estimation.imm_reference, the readable specification) become one
    # operation on an (N, M_from, M_to, ...) array, and only the sums over the source model
    # stay loops, run in the original order from a zero start so that every float is the same
    # (tests/estimation/test_imm_fast.py). The np.matmul calls are kept exactly as they were:
    # NumPy hands each 4x4 product to BLAS, whose FMA kernels round differently from an explicit
    # sum.
    def _mix_and_predict(self) -> np.ndarray:
        """IMM interaction then each model's prediction; returns the predicted mode
        probabilities ``cbar`` (N, M)."""
        m, mu, pi = self.num_models, self._mu, self.transition
        mx, mP = self._mx, self._mP
        joint = mu[:, :, None] * pi  # pi_ij mu_i, (N, M_i, M_j)
        cbar = _sum_over_axis1(joint, m)  # sum_i pi_ij mu_i
        w = joint / cbar[:, None, :]  # omega_ij = pi_ij mu_i / cbar_j
        mixed_x = _sum_over_axis1(w[..., None] * mx[:, :, None, :], m)  # (N, M_j, 4)
        d = mx[:, :, None, :] - mixed_x[:, None]  # x_i - mixed x_j, (N, M_i, M_j, 4)
        spread = d[..., :, None] * d[..., None, :]
        spread += mP[:, :, None]
        spread *= w[..., None, None]
        mixed_P = _sum_over_axis1(spread, m)  # (N, M_j, 4, 4)
        self._mx = np.matmul(self.F, mixed_x[..., None])[..., 0]
        self._mP = np.matmul(np.matmul(self.F, mixed_P), self.FT) + self.Q
        return cbar

    def _update(self, z: np.ndarray, R: np.ndarray, seen: np.ndarray,
                every: bool = False) -> np.ndarray:
        """Kalman update (H = [I 0], Joseph form) of every model where ``seen`` (``every``:
        all of them); returns the log-likelihoods (N, M) of the innovations."""
        x, P = self._mx, self._mP
        y = z[:, None, :] - x[:, :, :2]  # (N, M, 2)
        S = P[:, :, :2, :2] + R[:, None]
        flat = S.reshape(*S.shape[:2], 4)  # [a, b, c, d] of S = [[a, b], [c, d]]
        a, b, c, d = flat[..., 0], flat[..., 1], flat[..., 2], flat[..., 3]
        det = a * d - b * c
        # S^-1 = [[d, -b], [-c, a]] / det, written into one contiguous array (np.matmul
        # below must see the same memory layout as before).
        S_inv = np.empty_like(S)
        adj = S_inv.reshape(flat.shape)
        adj[..., ::3] = flat[..., ::-3]  # d, a
        np.negative(flat[..., 1:3], out=adj[..., 1:3])  # -b, -c
        S_inv /= det[..., None, None]
        # y^T S^-1 y = y0 (s00 y0 + s01 y1) + y1 (s10 y0 + s11 y1), term by term as before.
        s_y = S_inv[..., 0] * y[..., 0, None]
        s_y += S_inv[..., 1] * y[..., 1, None]
        terms = y * s_y
        maha = terms[..., 0] + terms[..., 1]
        loglik = -0.5 * (maha + np.log(det) + _TWO_LOG_2PI)
        K = np.matmul(P[..., :, :2], S_inv)  # (N, M, 4, 2)
        x_new = x + np.matmul(K, y[..., None])[..., 0]
        I_KH = self._identities(P.shape).copy()
        I_KH[..., :, :2] -= K
        P_new = (np.matmul(np.matmul(I_KH, P), I_KH.swapaxes(-1, -2))
                 + np.matmul(np.matmul(K, R[:, None]), K.swapaxes(-1, -2)))
        if every:
            self._mx, self._mP = x_new, P_new
        else:
            self._mx = np.where(seen[:, None, None], x_new, x)
            self._mP = np.where(seen[:, None, None, None], P_new, P)
        return loglik

    def _identities(self, shape: tuple[int, ...]) -> np.ndarray:
        """A C-contiguous array of 4x4 identities of ``shape`` (N, M, 4, 4), kept (read only)
        for the next step."""
        if self._eyes.shape != shape:
            self._eyes = np.broadcast_to(_EYE4, shape).copy()
            self._eyes.flags.writeable = False
        return self._eyes

    def _combine(self) -> None:
        """Combined estimate and covariance from the models and their probabilities."""
        m, mu, mx = self.num_models, self._mu, self._mx
        x = _sum_over_axis1(mu[:, :, None] * mx, m)
        d = mx - x[:, None]
        spread = d[..., :, None] * d[..., None, :]
        spread += self._mP
        spread *= mu[:, :, None, None]
        self._x, self._P = x, _sum_over_axis1(spread, m)


def _sum_over_axis1(terms: np.ndarray, m: int) -> np.ndarray:
    """``0 + terms[:, 0] + ... + terms[:, m-1]`` elementwise, in that order: the sums of the
    original loops (a zero-initialised accumulator, so -0.0 terms give +0.0 as they did), not
    ``np.sum``, whose pairwise summation may add in another order."""
    total = terms[:, 0] + 0.0  # a new C-contiguous array
    for i in range(1, m):
        total += terms[:, i]
    return total
