"""uavtrack: UAV maneuvering-target tracking and obstacle avoidance with deep RL."""

from importlib.metadata import PackageNotFoundError, version

from uavtrack.config import WorldConfig, load_world_config, world_config
from uavtrack.env import ENV_IDS, UAVTrackingEnv, UAVTrackingVectorEnv, register_envs
from uavtrack.errors import ConfigError, UavtrackError

try:
    __version__ = version("uavtrack")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+dev"

register_envs()

__all__ = ["ENV_IDS", "ConfigError", "UAVTrackingEnv", "UAVTrackingVectorEnv", "UavtrackError",
           "WorldConfig", "__version__", "load_world_config", "world_config"]
