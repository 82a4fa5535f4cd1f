"""The tracking world: kinematics, targets, obstacles, sensors, reward, Gymnasium environments."""

from uavtrack.env.tracking_env import UAVTrackingEnv
from uavtrack.env.vector_env import UAVTrackingVectorEnv

ENV_IDS = {
    "cv": "uavtrack/CV-v0",
    "maneuver": "uavtrack/Maneuver-v0",
    "obstacles": "uavtrack/ManeuverObstacles-v0",
}
# The final task under a shipped condition set (docs/model.md §8.3).
CONDITION_IDS = {"field": ("obstacles", "uavtrack/ManeuverObstaclesField-v0")}
# The 2D task flown in a flight simulator (env/flight3d.py; needs the flight extra).
FLIGHT_IDS = {"obstacles": "uavtrack/Flight3D-v0", "maneuver": "uavtrack/Flight3DManeuver-v0"}

__all__ = ["CONDITION_IDS", "ENV_IDS", "FLIGHT_IDS", "UAVTrackingEnv", "UAVTrackingVectorEnv",
           "register_envs"]


def register_envs() -> None:
    """Register the task ids with Gymnasium (done on ``import uavtrack``)."""
    import gymnasium as gym

    from uavtrack.config import conditions

    ids = [(env_id, {"task": task}) for task, env_id in ENV_IDS.items()]
    ids += [(env_id, {"task": task, **conditions(name)})
            for name, (task, env_id) in CONDITION_IDS.items()]
    for env_id, kwargs in ids:
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="uavtrack.env.tracking_env:UAVTrackingEnv",
            vector_entry_point="uavtrack.env.vector_env:UAVTrackingVectorEnv",
            max_episode_steps=400,
            kwargs=kwargs,
        )
    for task, env_id in FLIGHT_IDS.items():
        if env_id not in gym.registry:  # the module imports without PyFlyt
            gym.register(id=env_id, entry_point="uavtrack.env.flight3d:Flight3DEnv",
                         max_episode_steps=400, kwargs={"task": task})
