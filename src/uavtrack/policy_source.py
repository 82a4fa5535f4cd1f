"""What a policy argument names, and the policy it gives: moved to
:mod:`uavtrack.policies.source`; its names, with the path and world helpers of
:mod:`uavtrack.policies.saved`, as before."""

from uavtrack.policies.saved import (
    TRAINING_ONLY_WORLD_FIELDS,
    SavedPolicy,
    curriculum_final_stage,
    policy_task,
    policy_world,
    resolve_policy_path,
    tested_world_fields,
)
from uavtrack.policies.source import (
    EXTERNAL_SUFFIXES,
    ActorCardPolicy,
    OnnxPolicy,
    SB3Policy,
    load_any_policy,
    torch_available,
)

__all__ = ["EXTERNAL_SUFFIXES", "TRAINING_ONLY_WORLD_FIELDS", "ActorCardPolicy", "OnnxPolicy",
           "SB3Policy", "SavedPolicy", "curriculum_final_stage", "load_any_policy",
           "policy_task", "policy_world", "resolve_policy_path", "tested_world_fields",
           "torch_available"]
