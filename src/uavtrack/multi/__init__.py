"""Teams of UAVs tracking several targets: PettingZoo and batched NumPy envs on the world core,
the assignment + pursuit baseline, and team evaluation (docs/model.md §12)."""

from uavtrack.multi.parallel_env import TeamParallelEnv, parallel_env
from uavtrack.multi.vector_env import TeamVectorEnv

__all__ = ["TeamParallelEnv", "TeamVectorEnv", "parallel_env"]
