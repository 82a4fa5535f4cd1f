"""Target estimation: the IMM tracker and the range/bearing-to-Cartesian measurement model."""

from uavtrack.estimation.imm import (
    MODEL_NAMES,
    STATE_KEYS,
    IMMTracker,
    markov_matrix,
    polar_to_cartesian,
    process_noise,
    transition_matrix,
)

__all__ = [
    "MODEL_NAMES",
    "STATE_KEYS",
    "IMMTracker",
    "markov_matrix",
    "polar_to_cartesian",
    "process_noise",
    "transition_matrix",
]
