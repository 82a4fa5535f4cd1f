"""The filter's kernels (``SafetyFilter(..., kernel=)``): ``"numpy"``, the one-world fast path
of :mod:`uavtrack.safety.one_world` (the default), or ``"numba"``, the same step compiled
(:mod:`uavtrack.safety.kernel_numba`, the ``fast`` extra): :class:`CompiledStep`, with the same
outputs and state bit for bit, and its state (:class:`_Packed`)."""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from uavtrack.errors import ConfigError
from uavtrack.safety.model import Airframe, backup_table
from uavtrack.safety.one_world import _math_trig_is_numpy, _solve

if TYPE_CHECKING:
    from uavtrack.safety.config import SafetyConfig
    from uavtrack.safety.filter import SafetyFilter

__all__ = ["KERNELS", "CompiledStep", "check_kernel"]

# The solve's gufunc takes out= (the public np.linalg.solve of a NumPy that moved it: not)
_solve_into: Any = _solve if isinstance(_solve, np.ufunc) else None

KERNELS = ("numpy", "numba")
"""The kernels of a filter's one-world step; the first is the default."""


def check_kernel(kernel: object, where: str = "kernel") -> str:
    """``kernel`` if it names one of :data:`KERNELS`, else a one-line ConfigError."""
    if not isinstance(kernel, str) or kernel not in KERNELS:
        raise ConfigError(f"{where} must be one of {', '.join(map(repr, KERNELS))}, "
                          f"got {kernel!r}")
    return kernel


class _Packed:
    """The compiled step's state: the single world's state arrays are views of one float64
    array (``f``), the step count one of an int64 array (``ints``), so that the kernel
    changes them in place and a read needs nothing written back but the outputs."""

    __slots__ = ("f", "ints", "seen", "lhs", "rhs", "theta", "t0", "t1", "psi0", "chosen",
                 "outputs_at", "written")

    def __init__(self, f: np.ndarray, ints: np.ndarray, seen: np.ndarray, k: Any) -> None:
        self.f, self.ints, self.seen = f, ints, seen
        self.lhs = f[k.F_LHS:k.F_LHS + 16].reshape(4, 4)
        self.rhs = f[k.F_LHS_RHS:k.F_LHS_RHS + 4].reshape(4, 1)
        # The solve's and the arctan2's outputs, views made once (no array a step)
        self.theta = f[k.F_THETA:k.F_THETA + 4].reshape(4, 1)
        self.t0, self.t1 = f[k.F_THETA:k.F_THETA + 1], f[k.F_THETA + 1:k.F_THETA + 2]
        self.psi0 = f[k.F_PSI0:k.F_PSI0 + 1]
        self.chosen = f[k.F_CHOSEN:k.F_CHOSEN + 2]
        self.outputs_at = k.F_CHANGE, k.F_CLEARANCE
        self.written = True

    def write_back(self, d: dict[str, Any]) -> None:
        """The outputs of the last step into new arrays (once a step), as the NumPy path."""
        if not self.written:
            change, clearance = (float(self.f[i]) for i in self.outputs_at)
            d["_arr_active"] = np.array([change > 0.0])
            d["_arr_change"] = np.array([change])
            d["_arr_clearance"] = np.array([clearance])
            self.written = True


class CompiledStep:
    """``step(obs, action)``: :meth:`~uavtrack.safety.one_world.OneWorldPath._step_one` of
    ``shield`` through the numba kernel; ``shield._one`` holds its :class:`_Packed` state."""

    def __init__(self, shield: SafetyFilter) -> None:
        try:
            from uavtrack.safety import kernel_numba
        except ImportError:
            raise ConfigError("the safety filter's kernel 'numba' needs numba: pip install "
                              "'uavtrack[fast]' (or use kernel 'numpy')") from None
        self.shield = shield
        self._bind(kernel_numba)
        _check_agrees(kernel_numba)
        self.consts, self.int_consts = _constants(shield, kernel_numba)
        self.pairs = interleaved_table(shield.airframe, shield.config)

    def _bind(self, kernel_numba: Any) -> None:
        self.k, self._start, self._finish = kernel_numba, kernel_numba.start, kernel_numba.finish

    def __getstate__(self) -> dict[str, Any]:
        """Without the kernel's module (bound again when loaded: a filter pickles, copies)."""
        return {name: v for name, v in self.__dict__.items()
                if name not in ("k", "_start", "_finish")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        from uavtrack.safety import kernel_numba

        self.__dict__.update(state)
        self._bind(kernel_numba)

    def step(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        d = self.shield.__dict__
        one = d["_one"]  # not the NumPy kernel's _One: one of these
        if one is None:
            one = d["_one"] = self._pack(d)
        if self._start(obs, action, one.f, one.ints, self.consts):  # the wind fit: its solve
            if _solve_into is not None:
                _solve_into(one.lhs, one.rhs, out=one.theta)
            else:
                one.theta[...] = _solve(one.lhs, one.rhs)
            np.arctan2(one.t1, one.t0, out=one.psi0)
            if one.psi0[0] != one.psi0[0]:  # a NaN in theta: np.linalg.solve says if singular
                one.theta[...] = np.linalg.solve(one.lhs, one.rhs)
                np.arctan2(one.t1, one.t0, out=one.psi0)
        self._finish(one.f, one.ints, one.seen, self.pairs, self.consts)
        one.written = False
        return one.chosen.copy()

    def _pack(self, d: dict[str, Any]) -> _Packed:
        """The filter's (single-world) state arrays copied into a :class:`_Packed` and made
        views of it."""
        k, ints = self.k, self.int_consts.copy()
        f = np.zeros(int(ints[k.I_MEMORY_AT]) + d["_arr_memory"].size)
        layout = {"pose": k.F_POSE, "actuator": k.F_ACT, "air": k.F_AIR, "normal": k.F_NORMAL,
                  "rhs": k.F_RHS, "past_position": k.F_PAST_POSITION, "past_air": k.F_PAST_AIR,
                  "wind": k.F_WIND, "side": k.F_SIDE, "queue": int(ints[k.I_QUEUE]),
                  "memory": int(ints[k.I_MEMORY_AT])}
        for name, at in layout.items():
            old = d["_arr_" + name]
            view = f[at:at + old.size].reshape(old.shape)
            view[...] = old
            d["_arr_" + name] = view
        ints[k.I_STEPS] = d["_arr_steps"][0]
        d["_arr_steps"] = ints[k.I_STEPS:k.I_STEPS + 1]
        d["_arr_seen"] = seen = np.array(d["_arr_seen"], dtype=bool, order="C")
        return _Packed(f, ints, seen, k)


@functools.lru_cache(maxsize=8)
def interleaved_table(a: Airframe, c: SafetyConfig) -> np.ndarray:
    """:func:`~uavtrack.safety.model.backup_table`'s times and distances flattened and
    interleaved, cell by cell (float32: when, table, when, ...): the two lookups of a point
    read one cache line where the batched path reads two (the tables do not fit a cache)."""
    tables = backup_table(a, c)
    pairs = np.stack([tables.when.reshape(-1), tables.table.reshape(-1)], 1).reshape(-1)
    pairs.flags.writeable = False
    return pairs


def _check_agrees(k: Any) -> None:
    """The kernel's cos, sin and hypot must be NumPy's (as the NumPy path's ``_cos``) on a
    sample, else it cannot give the NumPy path's bits: a one-line ConfigError."""
    x = np.concatenate([np.linspace(-40.0, 40.0, 1601), np.linspace(-1e-3, 1e-3, 101),
                        np.arange(-64, 65) * (math.pi / 8)])
    y = np.roll(x, 7)
    got = k.agrees(x, y)
    if not (_math_trig_is_numpy() and (got[0] == np.cos(x)).all()
            and (got[1] == np.sin(x)).all() and (got[2] == np.hypot(x, y)).all()):
        raise ConfigError("the safety filter's kernel 'numba': this machine's compiled cos, "
                          "sin or hypot round differently from NumPy's; use kernel 'numpy'")


def _constants(shield: SafetyFilter, k: Any) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's float64 constants and its int64 array's constants (state slots 0)."""
    a, c = shield.airframe, shield.config
    b, delay = len(shield.angles), a.delay_steps
    scalars = {k.C_DT: a.dt, k.C_V_MIN: a.v_min, k.C_V_MAX: a.v_max, k.C_A_MAX: a.a_max,
               k.C_OMEGA_MAX: a.omega_max, k.C_BRAKE: a.brake, k.C_ALPHA: shield._alpha,
               k.C_KEEP: shield._keep, k.C_HIT_BELOW: shield._hit_below,
               k.C_RANGE: a.sensor_range, k.C_POSITION_SCALE: a.position_scale,
               k.C_RADIUS: c.assumed_radius, k.C_MARGIN: c.margin, k.C_CAP: shield.cap,
               k.C_CAP32: shield._cap32, k.C_LOW_X: shield._low_x, k.C_LOW_Y: shield._low_y,
               k.C_RES: c.resolution, k.C_RATE0: shield._rate0,
               k.C_RATE_STEP: shield._rate_step,
               k.C_MAX_SPEED: math.nan if c.max_speed is None else c.max_speed,
               k.C_SPAN: a.v_max - a.v_min, k.C_MID: 0.5 * (a.v_max + a.v_min),
               k.C_PER_CELL: _exact_reciprocal(c.resolution)}
    lists = {k.I_ANGLES: shield.angles.tolist(),
             k.I_TABS: [float(t) for t, _ in shield.backups],
             k.I_SIGNS: [s for _, s in shield.backups], k.I_TURNS: shield._backup_turn_list,
             k.I_LAM_AT: shield._lam_list, k.I_BOXES: np.ravel(shield._boxes).tolist()}
    consts = [scalars[i] for i in range(len(scalars))]
    values = {k.I_BEAMS_AT: a.beams_at, k.I_B: b, k.I_MEMORY: c.memory, k.I_DELAY: delay,
              k.I_NX: shield._shape2[0], k.I_NY: shield._shape2[1],
              k.I_SPEEDS: len(shield.speeds), k.I_RATES: len(shield.rates),
              k.I_K: len(shield.backups), k.I_LAMS: len(shield._lam_list),
              k.I_GOVERNOR: c.max_speed is not None, k.I_WIND: c.wind_window > 0,
              k.I_QUEUE: k.F_BEAMS + b, k.I_MEMORY_AT: k.F_BEAMS + b + 2 * delay}
    for i, listed in lists.items():
        values[i] = len(consts)
        consts += listed
    ints = np.zeros(k.I_BOXES + 1, dtype=np.int64)
    for i, value in values.items():
        ints[i] = value
    return np.array(consts, dtype=np.float64), ints


def _exact_reciprocal(x: float) -> float:
    """1 / ``x`` where ``x`` is a power of two (then ``v * (1 / x)`` is ``v / x`` bit for
    bit), else 0."""
    mantissa, _ = math.frexp(x)
    return 1.0 / x if mantissa == 0.5 else 0.0
