"""The autopilot that flies PyFlyt's fixed-wing on the 2D world's commands (docs/model.md §9).

The policy of the 2D world commands an acceleration a and a yaw rate omega. This autopilot turns
them into the fixed-wing's control-surface deflections and throttle at the flight controller's
rate, holding a commanded altitude (the 2D world's "the autopilot holds height" made real):

- **speed**: the reference airspeed integrates the acceleration command as the 2D model does,
  v_ref <- clip(v_ref + a dt, v_min, v_max); throttle = trim + PI(v_ref - v); an airbrake,
  where the airframe has one (off by default), opens in proportion to v - v_ref past a
  dead band.
- **turn**: a coordinated turn at rate omega needs the bank angle atan(v omega / g) (left turn,
  omega > 0, banks left); it is capped at ``bank_max``, so the largest turn rate flown is
  g tan(bank_max) / v; ailerons = PD on the bank angle, the rudder cancels sideslip.
- **altitude**: climb-rate reference clip(k_h (h_ref - h), +-vz_max); pitch reference =
  PI(climb-rate error) (its integral finds the extra pitch a banked turn needs); elevator =
  PD on pitch.

Pure NumPy on one airframe state; :mod:`uavtrack.env.flight3d` calls :meth:`Autopilot.control`
once per control step. The gains were tuned on PyFlyt 0.29's ``fixedwing`` model (2.35 kg,
18 N of thrust, 1.6 m span); tests/env/test_flight3d.py checks how well the commands are followed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G = 9.81


@dataclass(frozen=True)
class AutopilotGains:
    """Gains and limits of :class:`Autopilot` (angles in radians, rates in rad/s)."""

    throttle_trim: float = 0.45
    speed_kp: float = 0.15
    speed_ki: float = 0.05
    brake_kp: float = 1.0
    """Airbrake (where the airframe has one) per m/s of airspeed above the reference ..."""
    brake_deadband: float = 0.5
    """... beyond this much [m/s]."""
    bank_max: float = math.radians(75.0)
    bank_kp: float = 2.0
    bank_kd: float = 0.3
    sideslip_k: float = 0.3
    alt_k: float = 0.5
    vz_max: float = 4.0
    climb_kp: float = 0.06
    climb_ki: float = 0.03
    pitch_max: float = math.radians(20.0)
    pitch_kp: float = 3.0
    pitch_kd: float = 0.5


class Autopilot:
    """Speed, turn-rate and altitude hold of one fixed-wing (state as PyFlyt's ``drone.state``:
    rows body rates [p, q, r], Euler angles [roll, pitch, yaw], body velocity [u, v, w], ground
    position [x, y, z]; pitch > 0 is nose down, roll > 0 is right wing down)."""

    def __init__(self, control_period: float, gains: AutopilotGains | None = None) -> None:
        self.dt = control_period
        self.gains = gains or AutopilotGains()
        self.reset()

    def reset(self) -> None:
        self.speed_integral = 0.0
        self.climb_integral = 0.0
        self.brake = 0.0
        """Airbrake deflection in [0, 1] of the last :meth:`control` (used where fitted)."""

    def control(self, rates: np.ndarray, euler: np.ndarray, air_velocity: np.ndarray,
                climb_rate: float, altitude: float, speed_ref: float, yaw_rate_ref: float,
                altitude_ref: float) -> np.ndarray:
        """Deflections [left aileron, right aileron, elevator, rudder, main wing, throttle]
        (PyFlyt's fixed-wing flight mode -1) for one control step.

        ``rates`` body rates [p, q, r], ``euler`` [roll, pitch, yaw] (pitch > 0: nose down,
        roll > 0: right wing down), ``air_velocity`` the velocity relative to the air in the
        body frame [forward, left, up], ``climb_rate`` the vertical speed [m/s].
        """
        g, dt = self.gains, self.dt
        p, q = float(rates[0]), float(rates[1])
        roll, pitch = float(euler[0]), float(euler[1])
        airspeed = max(float(air_velocity[0]), 1.0)

        speed_error = speed_ref - airspeed
        throttle = g.throttle_trim + g.speed_kp * speed_error + self.speed_integral
        if 0.0 < throttle < 1.0:  # no wind-up while the motor saturates
            self.speed_integral += g.speed_ki * speed_error * dt
        throttle = min(max(throttle, 0.0), 1.0)
        self.brake = min(max(g.brake_kp * (-speed_error - g.brake_deadband), 0.0), 1.0)

        # The bank of a coordinated turn alone: feeding back the yaw-rate error as well
        # (an integral) overshot the steep turns by 8-10% and helped nothing else (measured).
        bank_ref = _clip(math.atan(airspeed * yaw_rate_ref / G), g.bank_max)
        bank, bank_rate = -roll, -p  # bank > 0: left wing down, turning left
        aileron = -(g.bank_kp * (bank_ref - bank) - g.bank_kd * bank_rate)
        rudder = -g.sideslip_k * float(air_velocity[1])

        climb_error = _clip(g.alt_k * (altitude_ref - altitude), g.vz_max) - climb_rate
        self.climb_integral = _clip(self.climb_integral + g.climb_ki * climb_error * dt,
                                    g.pitch_max)
        nose_up_ref = _clip(g.climb_kp * climb_error + self.climb_integral, g.pitch_max)
        nose_up, nose_up_rate = -pitch, -q
        elevator = -(g.pitch_kp * (nose_up_ref - nose_up) - g.pitch_kd * nose_up_rate)

        aileron, elevator, rudder = _clip(aileron, 1.0), _clip(elevator, 1.0), _clip(rudder, 1.0)
        return np.array([aileron, -aileron, elevator, rudder, 0.0, throttle])


def _clip(value: float, bound: float) -> float:
    return min(max(value, -bound), bound)
