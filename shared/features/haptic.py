"""Haptic descriptors of a grasp trace.

Input: `finger_pos` (T, 2) float m (pad distance of each finger from the hand axis) and
`finger_force` (T, 2) float N (pad touch forces), T >= 2.
Descriptors: one per sample at which both pads touch (force >= 0.5 N on each), 2 dims: the
point (squeeze, force) on the object's force-indentation curve. Squeeze (m) is the contact
aperture minus the aperture, the contact aperture being the widest aperture at which both pads
touch: it is >= 0 and grows with the force by the object's compliance (2 F / k for a contact
stiffness k per pad). Force is the mean pad force (N). The aperture itself (the object's width
at the grasp, which vision sees too) is not a dimension: the words describe how the object
gives under the fingers, not its size. Samples before both pads touch describe the approach,
the same for every object, and are left out; a trace in which the pads never both touch raises
FeatureError (the grasp held nothing).
"""

from __future__ import annotations

import numpy as np

from shared.features.checks import array
from shared.features.errors import FeatureError

CONTACT_N = 0.5
DIM = 2


def descriptors(data) -> np.ndarray:
    """(n, 2) float64 descriptors, n = samples with both pads in contact (>= 1)."""
    pos = array(data, "finger_pos", 2, "f", "haptic")
    force = array(data, "finger_force", 2, "f", "haptic")
    if pos.shape != force.shape or pos.shape[1] != 2:
        raise FeatureError(f"haptic: finger_pos {pos.shape} and finger_force {force.shape} "
                           "must both be (T, 2)")
    if pos.shape[0] < 2:
        raise FeatureError(f"haptic: trace of {pos.shape[0]} sample(s), need >= 2")
    touching = force.min(axis=1) >= CONTACT_N
    if not touching.any():
        raise FeatureError(f"haptic: the pads never both touch (force >= {CONTACT_N} N on each "
                           f"in none of {pos.shape[0]} samples): the grasp held nothing")
    aperture = pos[touching].sum(axis=1)
    squeeze = aperture.max() - aperture
    return np.column_stack([squeeze, force[touching].mean(axis=1)])
