"""Vision descriptors: colour and gradient-orientation histograms on overlapping patches.

Input `images`: (n_views, H, W, 3) uint8 RGB, H and W multiples of the cell (4 px), >= 8 px.
Patches are 8x8 px with a 4 px stride ((H/4 - 1) * (W/4 - 1) per view; 225 for 64x64).
Descriptor (11 dims): mean R, G, B in [0, 1], and an 8-bin histogram of gradient orientation
weighted by gradient magnitude (grey levels in [0, 1] per pixel, averaged over the patch).
"""

from __future__ import annotations

import numpy as np

from shared.features.checks import array
from shared.features.errors import FeatureError

CELL = 4
N_ORIENT = 8
DIM = 3 + N_ORIENT


def _patch_sums(x: np.ndarray) -> np.ndarray:
    """(V, H, W, C) -> (V, H/4 - 1, W/4 - 1, C): sums over 8x8 patches at stride 4."""
    v, h, w, c = x.shape
    cells = x.reshape(v, h // CELL, CELL, w // CELL, CELL, c).sum(axis=(2, 4))
    return cells[:, :-1, :-1] + cells[:, 1:, :-1] + cells[:, :-1, 1:] + cells[:, 1:, 1:]


def descriptors(data) -> np.ndarray:
    """(n_patches, 11) float64 descriptors of all views."""
    img = array(data, "images", 4, "u", "vision")
    if img.dtype != np.uint8:
        raise FeatureError(f"vision: 'images' has dtype {img.dtype}, expected uint8")
    v, h, w, c = img.shape
    if c != 3:
        raise FeatureError(f"vision: 'images' has {c} channels, expected 3 (RGB)")
    if h < 2 * CELL or w < 2 * CELL or h % CELL or w % CELL:
        raise FeatureError(f"vision: image size {h}x{w} must be multiples of {CELL}, >= 8")
    rgb = img.astype(np.float64) / 255.0
    grey = rgb.mean(axis=3)
    gy, gx = np.gradient(grey, axis=(1, 2))
    mag = np.hypot(gx, gy)
    b = (np.floor((np.arctan2(gy, gx) + np.pi) / (2 * np.pi) * N_ORIENT).astype(np.int64)
         % N_ORIENT)
    hist = np.zeros((v, h, w, N_ORIENT))
    np.put_along_axis(hist, b[..., None], mag[..., None], axis=3)
    area = float((2 * CELL) ** 2)
    feats = np.concatenate([_patch_sums(rgb), _patch_sums(hist)], axis=3) / area
    return feats.reshape(-1, DIM)
