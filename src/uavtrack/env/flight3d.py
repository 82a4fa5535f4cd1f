"""Gymnasium environment: the tracking task flown by a fixed-wing in a flight simulator (PyFlyt).

Everything that is not flight comes from the 2D world (:class:`TrackingWorld`): the target's
motion, the episode's draws and their seeds, obstacle placement, reward, observation and info.
:class:`FlightWorld` implements the hooks :class:`TrackingWorld` declares where the UAV meets
the world (``fly``, ``range_and_collision``, ``airframe_response``): PyFlyt's fixed-wing, flown
by :class:`~uavtrack.env.autopilot.Autopilot`, instead of the point kinematics, and pybullet ray
casts and contacts against vertical cylinders instead of the 2D geometry; with
``altitude_observation``, its ``observation_extras`` append two values. It needs the
``flight`` extra (``pip install 'uavtrack[flight]'``); docs/model.md §9 has the model.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import sys
from collections.abc import Iterator
from itertools import repeat
from typing import Any

import numpy as np

from uavtrack.config import TASKS, WorldConfig
from uavtrack.env.autopilot import Autopilot
from uavtrack.env.dynamics import HEADING, SPEED, X, Y, wrap_angle
from uavtrack.env.flight_config import FlightConfig
from uavtrack.env.render import draw_world, figure_to_rgb, show_human
from uavtrack.env.tracking_env import UAVTrackingEnv
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import UsageError
from uavtrack.observation_layout import ObservationField

FLIGHT_HINT = ("needs the flight extra: pip install 'uavtrack[flight]' (PyFlyt 0.29 pins "
               "numpy < 2: install it in a virtual environment of its own, as `make "
               "test-flight` does in .venv-flight)")


def require_flight(what: str = "the 3D environment") -> None:
    """A one-line UsageError naming what to install when PyFlyt or pybullet is missing."""
    try:
        with _quiet():  # pybullet prints its build time on import
            import pybullet  # noqa: F401
            import PyFlyt.core  # noqa: F401
    except ImportError as e:
        raise UsageError(f"{what} {FLIGHT_HINT} ({e})") from None


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence stdout and stderr, the C library's too: pybullet and PyFlyt print banners and
    cursor codes on import and on every new simulation, which would garble a progress bar or
    a table. (An exception still propagates with its message.)"""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            with contextlib.redirect_stdout(null):
                yield
    finally:
        _flush_c_stdout()  # what the C library buffered goes to /dev/null, not after us
        for fd, copy in enumerate(saved, start=1):
            os.dup2(copy, fd)
            os.close(copy)


def _flush_c_stdout() -> None:
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


RAY_GROUP = 4
"""pybullet collision-filter bit of the obstacles: the range sensors' rays see only them."""


class FlightWorld(TrackingWorld):
    """N tracking worlds whose UAVs fly in pybullet, one simulation (Aviary) each.

    The UAV state rows stay [x, y, heading, speed] (heading: yaw; speed: forward airspeed),
    so observation, reward and info are the 2D world's; altitude, vertical speed and attitude
    [roll, pitch, yaw] are kept beside them. A world whose episode has terminated (collision,
    crash or loss) stays where it ended until its next reset: its physics is not run.
    """

    def __init__(self, cfg: WorldConfig, num_worlds: int, flight: FlightConfig | None = None
                 ) -> None:
        require_flight()
        self.flight = flight or FlightConfig()  # before super(): observation_extras reads it
        self.substeps = self.flight.substeps(cfg.dt)
        # brake_max and collision_margin stand in for this airframe's drag braking and wing span
        # in 2D; here the airframe brakes and touches as it does, so a policy trained with them
        # flies the same 3D world as any other.
        super().__init__(dataclasses.replace(cfg, brake_max=0.0, collision_margin=0.0),
                         num_worlds)
        n = num_worlds
        self.aviaries: list[Any] = [None] * n
        self.pilots = [Autopilot(1.0 / self.flight.control_hz, self.flight.gains)
                       for _ in range(n)]
        self.obstacle_ids: list[set[int]] = [set() for _ in range(n)]
        self.speed_ref = np.zeros(n)
        self.altitude = np.zeros(n)
        self.vertical_speed = np.zeros(n)
        self.attitude = np.zeros((n, 3))
        self.response = np.zeros((n, 2))  # the airframe's acceleration and yaw rate last step
        self.air_wind = np.zeros((n, 3))  # the wind each simulation blows this step
        self.contact = np.zeros(n, dtype=bool)  # touched an obstacle since the reset
        self.crashed = np.zeros(n, dtype=bool)  # touched the ground

    # ------------------------------------------------------------------ reset
    def reset_world(self, i: int, rng: np.random.Generator, sense: bool = True) -> None:
        """The 2D world's episode draws from ``rng`` unchanged, then the simulation of world
        ``i`` is rebuilt around them; its motor noise comes from a child of ``rng`` (spawning
        draws nothing, so the 2D draws of the next episode are unchanged too)."""
        super().reset_world(i, rng, sense=False)
        self.response[i] = 0.0
        self._build_scene(i, rng.spawn(1)[0])
        if sense:
            self._sense(np.array([i]), new_episode=True)

    def _build_scene(self, i: int, noise_rng: np.random.Generator) -> None:
        import pybullet as p

        f = self.flight
        x, y, heading, speed = self.uav[i]
        start, orn = np.array([[x, y, f.altitude]]), np.array([[0.0, 0.0, heading]])
        options: dict[str, Any] = {
            "starting_velocity": speed * np.array([math.cos(heading), math.sin(heading), 0.0]),
            "control_hz": f.control_hz}
        drone_type = "fixedwing"
        if f.airbrake_cda > 0:
            drone_type, options["airbrake_cda"] = "braked_fixedwing", f.airbrake_cda
        with _quiet():
            av = self.aviaries[i]
            if av is None:
                from PyFlyt.core import Aviary

                av = self.aviaries[i] = Aviary(
                    start_pos=start, start_orn=orn, drone_type=drone_type,
                    drone_type_mappings={"braked_fixedwing": _braked_fixedwing()},
                    drone_options=options, np_random=noise_rng)
            else:  # reuse the simulation: Aviary.reset rebuilds it from these
                av.start_pos, av.start_orn, av.np_random = start, orn, noise_rng
                av.drone_options = repeat(options)
                av.reset()
        av.set_mode(-1)  # our autopilot sets every surface and the throttle
        self.obstacle_ids[i] = set()
        for cx, cy, r in self.obstacles[i]:
            shape = av.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=f.obstacle_height)
            look = av.createVisualShape(p.GEOM_CYLINDER, radius=r, length=f.obstacle_height,
                                        rgbaColor=[0.8, 0.2, 0.2, 1.0])
            body = av.createMultiBody(baseMass=0, baseCollisionShapeIndex=shape,
                                      baseVisualShapeIndex=look,
                                      basePosition=[cx, cy, f.obstacle_height / 2])
            # Bit RAY_GROUP marks the cylinders for the range sensors' rays (which else hit
            # the airframe's own wings in a bank); bit 1 keeps them colliding with it.
            av.setCollisionFilterGroupMask(body, -1, 1 | RAY_GROUP, -1)
            self.obstacle_ids[i].add(body)
        av.register_all_new_bodies()  # PyFlyt's contact table must know the cylinders
        self.air_wind[i] = 0.0
        if self.cfg.upper("wind_speed") > 0 or self.gusty:
            av.register_wind_field_function(
                lambda t, pos, i=i: np.tile(self.air_wind[i], (len(pos), 1)))
        self.pilots[i].reset()
        self.speed_ref[i] = speed
        self.altitude[i], self.vertical_speed[i] = f.altitude, 0.0
        self.attitude[i] = (0.0, 0.0, heading)
        self.contact[i] = self.crashed[i] = False

    # ------------------------------------------------------------------- step
    def fly(self, accel: np.ndarray, yaw_rate: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """Each live world: the speed reference integrates ``accel`` (as the 2D model's speed);
        then ``substeps`` control steps of the autopilot, each one PyFlyt step (2 physics
        steps at 240 Hz), in ``wind``; contacts with a cylinder or the ground are recorded."""
        cfg, f = self.cfg, self.flight
        uav = self.uav.copy()
        for i in np.flatnonzero(~(self.collided | self.lost)).tolist():
            av, drone, pilot = self.aviaries[i], self.aviaries[i].drones[0], self.pilots[i]
            airspeed = uav[i, SPEED]
            self.speed_ref[i] = min(max(self.speed_ref[i] + accel[i] * cfg.dt, cfg.v_min,
                                        airspeed - f.speed_lag),
                                    cfg.v_max, airspeed + f.speed_lead)
            self.air_wind[i, :2] = wind[i]
            for _ in range(self.substeps):
                rates, euler, air, climb, z = self._airframe(i)
                drone.setpoint = pilot.control(rates, euler, air, climb, z, self.speed_ref[i],
                                               float(yaw_rate[i]), f.altitude)
                drone.brake = pilot.brake  # read by the braked airframe only
                av.step()
                touching = av.contact_array[drone.Id]  # PyFlyt clears it every step
                if touching.any():
                    bodies = set(np.flatnonzero(touching).tolist())
                    self.contact[i] |= bool(bodies & self.obstacle_ids[i])
                    self.crashed[i] |= av.planeId in bodies
            rates, euler, air, climb, z = self._airframe(i)
            uav[i] = (drone.state[3, 0], drone.state[3, 1], euler[2], air[0])
            self.altitude[i], self.vertical_speed[i], self.attitude[i] = z, climb, euler
            # what an IMU-aided navigation filter reads: the change of airspeed and heading
            self.response[i] = ((uav[i, SPEED] - airspeed) / cfg.dt,
                                wrap_angle(uav[i, HEADING] - self.uav[i, HEADING]) / cfg.dt)
        return uav

    def airframe_response(self) -> np.ndarray:
        """The change of airspeed and heading over the last step (an IMU-aided filter's)."""
        return self.response

    def _airframe(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """Body rates, Euler angles, velocity relative to the air in the body frame, climb
        rate and altitude of world ``i``'s airframe, from PyFlyt's state (ground-relative)."""
        rates, euler, body_velocity, position = self.aviaries[i].drones[0].state
        roll, pitch = float(euler[0]), float(euler[1])
        u, v, w = body_velocity.tolist()
        # The world's z row of R = Rz(yaw) Ry(pitch) Rx(roll) (pybullet's Euler angles), on
        # the body velocity; scalar math, as this runs 12 times a step.
        cos_pitch = math.cos(pitch)
        climb = (-math.sin(pitch) * u + cos_pitch * math.sin(roll) * v
                 + cos_pitch * math.cos(roll) * w)
        air = body_velocity
        if self.air_wind[i].any():
            air = body_velocity - _body_to_world(euler).T @ self.air_wind[i]
        return rates, euler, air, climb, float(position[2])

    def range_and_collision(self, idx: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal ray casts at the beam angles from the airframe's centre, seeing only the
        cylinders (not the airframe's wings, nor the ground); a beam that hits none reads L_s;
        every beam reads 0 in contact with one, as inside a 2D disc. Collided: touched a
        cylinder or the ground since the reset."""
        rows = np.arange(self.n)[idx]
        readings = np.full((len(rows), len(self.angles)), self.cfg.sensor_range)
        for k, i in enumerate(rows.tolist()):
            if not self.obstacle_ids[i]:
                continue
            if self.contact[i]:
                readings[k] = 0.0
                continue
            x, y, heading = self.uav[i, X], self.uav[i, Y], self.uav[i, HEADING]
            beam = heading + self.angles
            start = np.column_stack([np.full_like(beam, x), np.full_like(beam, y),
                                     np.full_like(beam, self.altitude[i])])
            end = start + self.cfg.sensor_range * np.column_stack(
                [np.cos(beam), np.sin(beam), np.zeros_like(beam)])
            hits = self.aviaries[i].rayTestBatch(start.tolist(), end.tolist(),
                                                 collisionFilterMask=RAY_GROUP)
            for b, hit in enumerate(hits):
                if hit[0] in self.obstacle_ids[i]:
                    readings[k, b] = hit[2] * self.cfg.sensor_range
        return readings, self.contact[rows] | self.crashed[rows]

    # ------------------------------------------------------ observation, info
    def observation_extras(self) -> tuple[ObservationField, ...]:
        """``altitude_observation``: the altitude error and the vertical speed, clipped."""
        if not self.flight.altitude_observation:
            return ()
        return (ObservationField("altitude_error", "altitude minus the held altitude",
                                 "/ altitude_scale, clipped to +-1", (1.0,)),
                ObservationField("vertical_speed", "vertical speed",
                                 "/ vz_scale, clipped to +-1", (1.0,)))

    def observe_extras(self, obs: np.ndarray) -> None:
        if self.flight.altitude_observation:
            f, layout = self.flight, self.layout
            error = (self.altitude - f.altitude) / f.altitude_scale
            obs[:, layout["altitude_error"].offset] = error
            obs[:, layout["vertical_speed"].offset] = self.vertical_speed / f.vz_scale

    def info(self) -> dict[str, np.ndarray]:
        """The 2D world's info, plus ``altitude`` [m], ``vertical_speed`` [m/s], ``attitude``
        ([roll, pitch, yaw], rad) and ``crashed`` (touched the ground; also ``collided``)."""
        info = super().info()
        info.update(altitude=self.altitude.copy(), vertical_speed=self.vertical_speed.copy(),
                    attitude=self.attitude.copy(), crashed=self.crashed.copy())
        return info

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Nothing: the flight's state lives in pybullet and PyFlyt. A 3D training run resumed
        from a checkpoint starts the episodes it was in again (Trainer.restore)."""
        return {}

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if arrays:
            raise UsageError("a 3D world cannot take a 2D world's state")

    def close(self) -> None:
        for av in self.aviaries:
            if av is not None:
                av.disconnect()
        self.aviaries = [None] * self.n


@functools.cache
def _braked_fixedwing() -> type:
    """PyFlyt's fixed-wing with an airbrake: a drag body on the main wing (PyFlyt's own
    ``BoringBodies``, which sees the air-relative velocity, wind included) whose drag along
    the body's forward axis scales with ``brake`` in [0, 1]."""
    from PyFlyt.core.abstractions.boring_bodies import BoringBodies
    from PyFlyt.core.drones import Fixedwing

    class BrakedFixedwing(Fixedwing):
        def __init__(self, *args: Any, airbrake_cda: float, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.brake = 0.0
            self.airbrake = BoringBodies(
                p=self.p, physics_period=self.physics_period, np_random=self.np_random,
                uav_id=self.Id, body_ids=np.array([5]),  # link 5: the main wing
                drag_coefs=np.array([[1.0, 0.0, 0.0]]),
                normal_areas=np.array([[airbrake_cda, 0.0, 0.0]]))
            self.full_drag = self.airbrake.drag_consts.copy()

        def update_state(self) -> None:
            super().update_state()
            orientation = self.p.getBasePositionAndOrientation(self.Id)[1]
            rotation = np.array(self.p.getMatrixFromQuaternion(orientation)).reshape(3, 3).T
            self.airbrake.state_update(rotation)

        def update_physics(self) -> None:
            super().update_physics()
            if self.brake > 0.0:
                self.airbrake.drag_consts = self.brake * self.full_drag
                self.airbrake.physics_update()

    return BrakedFixedwing


def _body_to_world(euler: np.ndarray) -> np.ndarray:
    """Rotation matrix of pybullet's Euler angles [roll, pitch, yaw]: R = Rz(yaw) Ry(pitch)
    Rx(roll), body vectors to the world frame."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(euler), np.sin(euler)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


_DOC = r"""The tracking task of the 2D world flown by PyFlyt's fixed-wing in pybullet.

    ## Description
    The same task as `uavtrack/ManeuverObstacles-v0` (and, without obstacles,
    `uavtrack/Maneuver-v0`): the same target motion, draws, obstacle layout, reward,
    observation, info and episode end for the same seed, but the UAV is PyFlyt's fixed-wing
    (2.35 kg, 1.6 m span, 18 N of thrust; 6-DOF rigid body with lifting-surface aerodynamics
    at 240 Hz) flown by an autopilot that holds the altitude ({f.altitude:g} m). The
    obstacles are vertical cylinders ({f.obstacle_height:g} m tall), the range sensors
    pybullet ray casts, and a collision a contact with a cylinder or the ground.

    | id                         | 2D task   | obstacles |
    |----------------------------|-----------|-----------|
    | `uavtrack/Flight3D-v0`         | obstacles | {n_obstacles}         |
    | `uavtrack/Flight3DManeuver-v0` | maneuver  | 0         |

    ## Action space
    `Box(-1, 1, (2,), float32)`, as in 2D: acceleration u_0 a_max, yaw rate u_1 omega_max.
    The autopilot (docs/model.md §9, `env/autopilot.py`) integrates the acceleration into a
    speed reference (kept from {f.speed_lag:g} m/s below to {f.speed_lead:g} m/s above the
    airspeed: the airframe slows by its drag alone) that the throttle follows, and banks
    into the coordinated turn of the commanded yaw rate, up to {bank:g} deg of bank, while it
    holds the altitude.

    ## Observation space
    The 2D world's (`observation` mode, {obs_dim} values for "paper"), the speed being the forward
    airspeed and the heading the yaw ("estimated-imu": its last two values the airframe's
    change of airspeed and heading over the step); `altitude_observation=True` appends the
    altitude error / {f.altitude_scale:g} m and the vertical speed / {f.vz_scale:g} m/s, each
    clipped to +-1.

    ## Rewards, starting state, episode end
    As in 2D (docs/model.md §1.4, §3.3, §3.4); the UAV starts level at its 2D start, at the
    held altitude. Terminated also when the airframe touches the ground.

    ## Info
    The 2D world's keys, plus `altitude`, `vertical_speed`, `attitude` ([roll, pitch, yaw])
    and `crashed` (touched the ground; `collided` too).

    ## Arguments
    `task` ("obstacles" or "maneuver"), `config`, `render_mode` ("rgb_array": a top-down view
    beside a 3D view; "human"), `altitude`, `altitude_observation`, `airbrake_cda` (an
    airbrake's drag area, m^2; 0, none, by default), and any WorldConfig field as a keyword.
    Gusts and mean wind blow through PyFlyt's wind-field hook; the other disturbances of
    docs/model.md §8 act on the measurements as in 2D (`actuator_lag` and `actuator_delay` on
    the commands, on top of the airframe's own response).
    """


def _doc() -> str:
    f = FlightConfig()
    return _DOC.format(f=f, bank=math.degrees(f.gains.bank_max), obs_dim=WorldConfig().obs_dim,
                       n_obstacles=TASKS["obstacles"]["num_obstacles"])


class Flight3DEnv(UAVTrackingEnv):
    __doc__ = _doc()

    def __init__(
        self,
        task: str | None = "obstacles",
        config: WorldConfig | None = None,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        altitude: float = FlightConfig.altitude,
        altitude_observation: bool = False,
        airbrake_cda: float = FlightConfig.airbrake_cda,
        **overrides: Any,
    ) -> None:
        require_flight("uavtrack/Flight3D-v0")
        self.flight = FlightConfig(altitude=altitude, altitude_observation=altitude_observation,
                                   airbrake_cda=airbrake_cda)
        self._altitudes: list[float] = []
        super().__init__(task, config, render_mode, max_episode_steps, **overrides)

    def _make_world(self, config: WorldConfig) -> TrackingWorld:
        return FlightWorld(config, 1, self.flight)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        self._altitudes = []
        obs, info = super().reset(seed=seed, options=options)
        self._altitudes.append(info["altitude"])
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        out = super().step(action)
        self._altitudes.append(out[4]["altitude"])
        return out

    def _info(self) -> dict[str, Any]:
        info = super()._info()
        for key in ("altitude", "vertical_speed"):
            info[key] = float(info[key])
        info["crashed"] = bool(info["crashed"])
        return info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return super().render()  # Gymnasium's warning
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        world = self.world
        assert isinstance(world, FlightWorld)
        fig = Figure(figsize=(11.0, 5.5), dpi=80)
        FigureCanvasAgg(fig)
        top = fig.add_subplot(1, 2, 1)
        uav, target = np.array(self._uav_track), np.array(self._target_track)
        draw_world(top, uav, target, world.obstacles[0], world.angles, world.readings[0],
                   self.config.eligible_distance)
        top.set_title(f"step {int(world.steps[0])}  D = {world.distance[0]:.1f} m")
        _draw_3d(fig.add_subplot(1, 2, 2, projection="3d"), uav, np.array(self._altitudes),
                 target, world.obstacles[0], self.flight.altitude)
        if self.render_mode == "rgb_array":
            return figure_to_rgb(fig)
        show_human(fig, self._window)
        return None

    def close(self) -> None:
        super().close()
        world = self.world
        assert isinstance(world, FlightWorld)
        world.close()


def _draw_3d(ax: Any, uav: np.ndarray, altitude: np.ndarray, target: np.ndarray,
             obstacles: np.ndarray, held: float, label: str = "UAV") -> None:
    """The flown track in 3D above the target's ground track, the cylinders up to twice the
    held altitude."""
    angle = np.linspace(0.0, 2.0 * np.pi, 24)
    for cx, cy, r in obstacles:
        xs, ys = cx + r * np.cos(angle), cy + r * np.sin(angle)
        ax.plot_surface(np.stack([xs, xs]), np.stack([ys, ys]),
                        np.stack([np.zeros_like(xs), np.full_like(xs, 2 * held)]),
                        color="tab:red", alpha=0.3, linewidth=0)
    ax.plot(target[:, 0], target[:, 1], np.zeros(len(target)), color="tab:orange", label="target")
    ax.plot(uav[:, 0], uav[:, 1], altitude, color="tab:blue", label=label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("altitude [m]")
    ax.set_zlim(0.0, 2 * held)
    ax.legend(loc="upper left")
