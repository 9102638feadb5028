"""Compile the numba kernels a service uses before it declares itself ready, so the first real
belief or decision does not pay the compilation (seconds) inside an episode."""

from __future__ import annotations

import numpy as np

from shared.model.planner import recognize_step


def warm_up(params, gains: bool = False) -> None:
    """Run one tiny recognition (and, with ``gains``, information gains for one and for
    several candidates: the two take different kernels) on ``params``."""
    p = params
    bag = np.ones(p.phi[0].shape[1], np.int64)
    belief = recognize_step(p, {p.modalities[0]: bag}, 0, 0, 8)
    if not gains:
        return
    from shared.model.infogain import information_gains

    information_gains(belief, p, p.modalities[1:2] or p.modalities[:1], 0)
    if len(p.modalities) > 2:
        information_gains(belief, p, p.modalities[1:], 0)
