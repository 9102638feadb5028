"""Compile ahead: load (or compile into numba's on-disk cache) every kernel a live decision
runs, so that no belief or decision pays the compilation (seconds) inside an episode.
``saguri train`` calls it once the model is saved (a fresh checkout's cache is then filled
before any service starts); the inference and planner services call it before they declare
their liveliness token, so that ready means ready to decide."""

from __future__ import annotations

import numpy as np

from shared.model.planner import recognize_step


def warm_up(params, gains: bool = False) -> None:
    """Run one tiny recognition on ``params`` and, with ``gains``, every information-gain
    kernel variant (``infogain.compile_ahead``: distinct and repeated particles, one modality
    and a joint set, small and large codebooks)."""
    p = params
    bag = np.ones(p.phi[0].shape[1], np.int64)
    recognize_step(p, {p.modalities[0]: bag}, 0, 0, 8)
    if gains:
        from shared.model.infogain import compile_ahead

        compile_ahead()
