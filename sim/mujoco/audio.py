"""Impact sound: modal synthesis driven by the physics' contact impulses, plus a microphone.

An impact of impulse J (N s) at time t excites the struck body's modes: a sum of damped
sinusoids a_k exp(-d_k (t - t0)) sin(2 pi f_k (t - t0)), with f_k = ratio_k * f0,
f0 = freq_scale / 0.08 m * (0.08 m / size)^0.2,
and d_k growing with frequency, shaped by the material's contact time (a raised-cosine force
pulse: soft contacts are long and dull). The microphone adds room noise (pink-ish, fixed level),
its own white noise, a seeded gain jitter and clips to [-1, 1]. Output: float32 waveform at
`SAMPLE_RATE` Hz, full scale 1.0.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import fftconvolve, lfilter

from sim.mujoco.objects import MODE_RATIOS, ObjectSpec

SAMPLE_RATE = 16000
IR_SECONDS = 1.5
ROOM_NOISE = 0.001          # rms of the room noise (full scale)
MIC_NOISE = 0.0005
GAIN = 4.0                  # full scale per (N s) of impulse at unit loudness
REF_SIZE = 0.08             # m
SIZE_EXPONENT = 0.2
BELL_FREQS = (3100.0, 5400.0, 7300.0)
BELL_DECAY = 60.0


def modal_ir(freqs, decays, amps, contact_time: float, seconds: float = IR_SECONDS) -> np.ndarray:
    """Impulse response of a set of modes, low-passed by a contact pulse of `contact_time` s."""
    t = np.arange(int(seconds * SAMPLE_RATE)) / SAMPLE_RATE
    ir = np.zeros_like(t)
    for f, d, a in zip(freqs, decays, amps, strict=True):
        if f < 0.45 * SAMPLE_RATE:
            ir += a * np.exp(-d * t) * np.sin(2 * np.pi * f * t)
    width = max(int(round(contact_time * SAMPLE_RATE)), 1)
    pulse = np.hanning(width + 2)[1:-1]
    pulse /= pulse.sum()
    return fftconvolve(ir, pulse)[: t.size]


def object_ir(spec: ObjectSpec, rng: np.random.Generator | None = None) -> np.ndarray:
    """The object's modal impulse response. With `rng`, the strike varies: where and how the
    object is struck and held shifts the modes by ~2 % and reweights them (x0.5..1.5)."""
    mat = spec.material
    radius_scale = 1.0 if rng is None else float(np.exp(rng.normal(0.0, 0.02)))
    # Pitch falls with size, but more weakly than 1/size: wall thickness grows with size.
    size = spec.size * radius_scale
    f0 = mat.freq_scale / REF_SIZE * (REF_SIZE / size) ** SIZE_EXPONENT
    ratios = np.asarray(MODE_RATIOS[spec.shape])
    freqs = f0 * ratios
    decays = mat.decay * ratios ** 0.7
    amps = mat.loudness / (1.0 + np.arange(ratios.size))
    if rng is not None:
        amps = amps * rng.uniform(0.5, 1.5, size=amps.size)
    return modal_ir(freqs, decays, amps, mat.contact_time)


def bell_ir() -> np.ndarray:
    return modal_ir(BELL_FREQS, (BELL_DECAY, 1.3 * BELL_DECAY, 1.7 * BELL_DECAY),
                    (0.6, 0.35, 0.2), 1e-4)


def impulse_train(times: np.ndarray, impulses: np.ndarray, n_samples: int) -> np.ndarray:
    """Deltas of height `impulses` (N s) at `times` (s), sample-accurate, summed."""
    out = np.zeros(n_samples)
    idx = np.round(np.asarray(times) * SAMPLE_RATE).astype(np.int64)
    keep = (idx >= 0) & (idx < n_samples)
    np.add.at(out, idx[keep], np.asarray(impulses)[keep])
    return out


def render(sources, n_samples: int, rng: np.random.Generator,
           distance: float = 0.4) -> np.ndarray:
    """Mix (impulse train, impulse response) pairs at the microphone; returns float32."""
    y = np.zeros(n_samples)
    for train, ir in sources:
        if np.any(train):
            y += fftconvolve(train, ir)[:n_samples]
    y *= GAIN * rng.uniform(0.9, 1.1) * (0.4 / distance)
    white = rng.standard_normal(n_samples)
    pink = lfilter([0.049922, -0.095993, 0.050612, -0.004408],
                   [1.0, -2.494956, 2.017265, -0.522190], white)
    pink *= ROOM_NOISE / (np.std(pink) + 1e-12)
    y += pink + MIC_NOISE * rng.standard_normal(n_samples)
    return np.clip(y, -1.0, 1.0).astype(np.float32)
