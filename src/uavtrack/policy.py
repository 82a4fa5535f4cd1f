"""Loading and exporting trained policies: moved to :mod:`uavtrack.policies.load` and
:mod:`uavtrack.policies.export`; their names, with the path and world helpers of
:mod:`uavtrack.policies.saved` and :class:`~uavtrack.onboard.NumpyActor`, as before."""

from uavtrack.onboard import NumpyActor
from uavtrack.policies.export import (
    EXPORT_FORMATS,
    ONNX_OPSET,
    ObsNormalizer,
    actor_layers,
    actor_sequential,
    export_actor,
    export_layers,
    policy_module,
)
from uavtrack.policies.load import LoadedPolicy, load_policy
from uavtrack.policies.saved import (
    TRAINING_ONLY_WORLD_FIELDS,
    curriculum_final_stage,
    policy_task,
    policy_world,
    resolve_policy_path,
    tested_world_fields,
)

__all__ = ["EXPORT_FORMATS", "ONNX_OPSET", "LoadedPolicy", "NumpyActor", "ObsNormalizer",
           "actor_layers", "actor_sequential", "curriculum_final_stage", "export_actor",
           "export_layers", "load_policy", "policy_module", "policy_task", "policy_world",
           "resolve_policy_path", "tested_world_fields", "TRAINING_ONLY_WORLD_FIELDS"]
