"""Haptic descriptors of a grasp trace.

Input: `finger_pos` (T, 2) float m (pad distance of each finger from the hand axis) and
`finger_force` (T, 2) float N (pad touch forces), T >= 2.
Descriptor per sample (3 dims): aperture (m), squeeze since first contact (aperture at the first
sample with mean force >= 0.5 N minus current aperture, m; 0 before contact), mean force (N).
"""

from __future__ import annotations

import numpy as np

from shared.features.checks import array
from shared.features.errors import FeatureError

CONTACT_N = 0.5
DIM = 3


def descriptors(data) -> np.ndarray:
    """(T, 3) float64 descriptors."""
    pos = array(data, "finger_pos", 2, "f", "haptic")
    force = array(data, "finger_force", 2, "f", "haptic")
    if pos.shape != force.shape or pos.shape[1] != 2:
        raise FeatureError(f"haptic: finger_pos {pos.shape} and finger_force {force.shape} "
                           "must both be (T, 2)")
    if pos.shape[0] < 2:
        raise FeatureError(f"haptic: trace of {pos.shape[0]} sample(s), need >= 2")
    aperture = pos.sum(axis=1)
    f = force.mean(axis=1)
    touching = np.flatnonzero(f >= CONTACT_N)
    squeeze = np.zeros_like(aperture)
    if touching.size:
        first = touching[0]
        squeeze[first:] = aperture[first] - aperture[first:]
    return np.column_stack([aperture, squeeze, f])
