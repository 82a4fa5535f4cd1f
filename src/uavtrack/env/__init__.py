"""The tracking world: kinematics, targets, obstacles, sensors, reward, Gymnasium environments."""

from uavtrack.env.tracking_env import UAVTrackingEnv
from uavtrack.env.vector_env import UAVTrackingVectorEnv

ENV_IDS = {
    "cv": "uavtrack/CV-v0",
    "maneuver": "uavtrack/Maneuver-v0",
    "obstacles": "uavtrack/ManeuverObstacles-v0",
}

__all__ = ["ENV_IDS", "UAVTrackingEnv", "UAVTrackingVectorEnv", "register_envs"]


def register_envs() -> None:
    """Register the three task ids with Gymnasium (done on ``import uavtrack``)."""
    import gymnasium as gym

    for task, env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="uavtrack.env.tracking_env:UAVTrackingEnv",
            vector_entry_point="uavtrack.env.vector_env:UAVTrackingVectorEnv",
            max_episode_steps=400,
            kwargs={"task": task},
        )
