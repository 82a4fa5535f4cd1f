"""The four reward terms of docs/model.md §3.3, on batches of N worlds."""

from __future__ import annotations

from typing import cast

import numpy as np

from uavtrack.config import WorldConfig

TERMS = ("track", "course", "steady", "safety")


def reward_terms(
    distance: np.ndarray, prev_distance: np.ndarray, phi_rel: np.ndarray, accel: np.ndarray,
    readings: np.ndarray, collided: np.ndarray, cfg: WorldConfig,
) -> dict[str, np.ndarray]:
    """Unweighted terms, all taken after the step; ``accel`` is the applied (clipped) one.

    track:  lost_penalty if D > L_T; +1 if D <= D_e; else
            xi1 (D_prev - D) / (v_max dt) - xi2 (D - D_e) / (L_T - D_e)
    course: -|phi_rel| / pi
    steady: -|a| / a_max
    safety: collision_penalty on collision, else -max_n (1 - d_n / L_s)
    """
    closing = (prev_distance - distance) / (cfg.v_max * cfg.dt)
    shaping = cfg.xi1 * closing - cfg.xi2 * (distance - cfg.eligible_distance) / (
        cfg.detection_range - cfg.eligible_distance
    )
    track = np.where(
        distance > cfg.detection_range,
        cfg.lost_penalty,
        np.where(distance <= cfg.eligible_distance, 1.0, shaping),
    )
    proximity = (1.0 - readings / cfg.sensor_range).max(axis=1)
    return {
        "track": track,
        "course": -np.abs(phi_rel) / np.pi,
        "steady": -np.abs(accel) / cfg.a_max,
        "safety": np.where(collided, cfg.collision_penalty, -proximity),
    }


def total_reward(terms: dict[str, np.ndarray], cfg: WorldConfig) -> np.ndarray:
    """r = lambda_1 track + lambda_2 course + lambda_3 steady + lambda_4 safety."""
    # sum() is typed "T | Literal[0]" for a possibly empty iterable; there are always 4 terms.
    return cast(np.ndarray,
                sum(w * terms[name] for w, name in zip(cfg.reward_weights, TERMS, strict=True)))
