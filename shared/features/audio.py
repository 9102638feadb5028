"""Audio descriptors: MFCC-like frames (log mel spectrum, DCT) plus frame log energy.

Input `audio`: (n_samples,) float waveform (full scale 1.0), `sample_rate`: () int Hz.
Frames of 25 ms every 10 ms, Hann window; 26 mel bands from 50 Hz to 0.45 * sample rate;
descriptor (14 dims): 13 cepstral coefficients and the natural log of the frame's mean power.
"""

from __future__ import annotations

import numpy as np
from scipy.fft import dct, rfft

from shared.features.checks import array
from shared.features.errors import FeatureError

N_MEL = 26
N_CEP = 13
DIM = N_CEP + 1
FLOOR = 1e-10
_FILTERS: dict[tuple[int, int], np.ndarray] = {}


def _mel(f):
    return 2595.0 * np.log10(1.0 + np.asarray(f) / 700.0)


def _filterbank(sr: int, n_fft: int) -> np.ndarray:
    key = (sr, n_fft)
    if key not in _FILTERS:
        edges_mel = np.linspace(_mel(50.0), _mel(0.45 * sr), N_MEL + 2)
        edges = 700.0 * (10 ** (edges_mel / 2595.0) - 1.0)
        freqs = np.fft.rfftfreq(n_fft, 1.0 / sr)
        lo, mid, hi = edges[:-2, None], edges[1:-1, None], edges[2:, None]
        up = (freqs - lo) / (mid - lo)
        down = (hi - freqs) / (hi - mid)
        _FILTERS[key] = np.maximum(0.0, np.minimum(up, down))
    return _FILTERS[key]


def descriptors(data) -> np.ndarray:
    """(n_frames, 14) float64 descriptors."""
    x = array(data, "audio", 1, "f", "audio")
    sr_arr = array({"sample_rate": np.atleast_1d(data.get("sample_rate", []))}, "sample_rate",
                   1, "iu", "audio")
    if sr_arr.size != 1 or int(sr_arr[0]) < 1000:
        raise FeatureError(f"audio: 'sample_rate' must be one integer >= 1000 Hz, got {sr_arr}")
    sr = int(sr_arr[0])
    frame, hop = int(0.025 * sr), int(0.010 * sr)
    if x.size < frame:
        raise FeatureError(f"audio: {x.size} samples, need at least one {frame}-sample frame")
    n = 1 + (x.size - frame) // hop
    idx = np.arange(frame)[None, :] + hop * np.arange(n)[:, None]
    frames = x.astype(np.float64)[idx] * np.hanning(frame)
    n_fft = 1 << (frame - 1).bit_length()
    power = np.abs(rfft(frames, n_fft, axis=1)) ** 2 / frame
    mel = power @ _filterbank(sr, n_fft).T
    cep = dct(np.log(mel + FLOOR), type=2, norm="ortho", axis=1)[:, :N_CEP]
    energy = np.log(np.mean(frames ** 2, axis=1) + FLOOR)
    return np.column_stack([cep, energy])
