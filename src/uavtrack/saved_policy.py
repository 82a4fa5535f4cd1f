"""Where a saved policy lies and the world it flies in: moved to :mod:`uavtrack.policies.saved`;
its names, as before."""

from uavtrack.policies.saved import (
    TRAINING_ONLY_WORLD_FIELDS,
    SavedPolicy,
    curriculum_final_stage,
    policy_task,
    policy_world,
    resolve_policy_path,
    tested_world_fields,
)

__all__ = ["TRAINING_ONLY_WORLD_FIELDS", "SavedPolicy", "curriculum_final_stage", "policy_task",
           "policy_world", "resolve_policy_path", "tested_world_fields"]
