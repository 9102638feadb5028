"""``LoopLogger``: contract messages -> rerun entities. The live viewer and ``saguri replay
--to-rrd`` both log through it, so a converted run shows exactly the live views.

Timelines: ``step`` (the step within its episode, from the header: 0 at each episode's
start), ``episode``, ``run_step`` (a run-wide count of agent steps: one per new (episode, step)
pair, the blueprint's default) and ``sim_time`` (the summed duration of the actions so far).
Entities:
    camera/<action>/view<i>           Image (at most one per ``image_period_s`` per entity)
    sensors/<action>/waveform         LineStrips2D of the audio; .../spectrogram Image
    sensors/<action>/<trace>          LineStrips2D of haptic/joint traces (one strip per channel)
    features/<modality>               BarChart of the bag of features
    belief/posterior                  BarChart of P(category | observations), each belief
    belief/category/<k>               Scalars: P(category k), its series named by the category
    belief/named                      TextDocument: the posterior by category name, sorted
    belief/map_probability, belief/entropy      Scalars
    planner/gain/<action>             Scalars [IG, IG - 2 se, IG + 2 se] (error band)
    planner/gains                     BarChart of IG per candidate (in ``planner/candidates`` order)
    planner/remaining                 Scalars [value, -2 se, +2 se]: expected remaining divergence
    log/decisions, log/episodes       TextLog
    episode/boundary                  Scalars: 1 at a start, 0 at an end
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from shared.agentconfig import category_names as _named
from shared.contract import messages as m

BAND = ["value", "-2 se", "+2 se"]
MAX_TRACE_POINTS = 2000


def category_names(n: int, given: list[str]) -> list[str]:
    """The names of ``n`` posterior entries: the message's, else generic ones."""
    return list(given) if len(given) == n else _named({}, n - 1)


def _band(g: m.Gain) -> list[float]:
    return [g.value, g.value - 2 * g.stderr, g.value + 2 * g.stderr]


def spectrogram(audio: np.ndarray, n_fft: int = 256) -> np.ndarray:
    """Log-magnitude STFT as a (freq, time) uint8 image (low frequencies at the bottom)."""
    x = np.asarray(audio, np.float64).ravel()
    if x.size < n_fft:
        x = np.pad(x, (0, n_fft - x.size))
    hop = n_fft // 2
    n = 1 + (x.size - n_fft) // hop
    frames = np.lib.stride_tricks.sliding_window_view(x, n_fft)[::hop][:n] * np.hanning(n_fft)
    mag = 20 * np.log10(np.abs(np.fft.rfft(frames, axis=1)).T + 1e-9)
    lo, hi = np.percentile(mag, 5), mag.max()
    img = np.clip((mag - lo) / max(hi - lo, 1e-9), 0, 1)[::-1]
    return (img * 255).astype(np.uint8)


def _strips(y: np.ndarray, x: np.ndarray | None = None) -> list[np.ndarray]:
    """Traces (T,) or (T, k) -> k polylines in a 1000 x 200 box (y up)."""
    y = np.asarray(y, np.float64)
    y = y[:, None] if y.ndim == 1 else y.reshape(y.shape[0], -1)
    step = max(1, y.shape[0] // MAX_TRACE_POINTS)
    y = y[::step]
    t = np.arange(y.shape[0], dtype=np.float64) if x is None else np.asarray(x, float)[::step]
    span = t[-1] - t[0] if t.size > 1 and t[-1] > t[0] else 1.0
    xs = (t - t[0]) / span * 1000.0
    scale = np.max(np.abs(y)) or 1.0
    return [np.stack([xs, -y[:, j] / scale * 100.0], axis=1) for j in range(y.shape[1])]


class LoopLogger:
    def __init__(self, rec: rr.RecordingStream, image_period_s: float = 0.5):
        self.rec = rec
        self.image_period_ns = int(image_period_s * 1e9)
        self.run_step = -1
        self.sim_time = 0.0
        self._seen: set[tuple[int, int]] = set()
        self._last_image: dict[str, int] = {}
        self._series_named: set[str] = set()
        self.counts: dict[str, int] = {}  # entity -> rows logged (tests, stats)

    # -- helpers -----------------------------------------------------------------------------
    def _time(self, h: m.Header) -> None:
        if (h.episode, h.step) not in self._seen:
            self._seen.add((h.episode, h.step))
            self.run_step += 1
        self.rec.set_time("run_step", sequence=self.run_step)
        self.rec.set_time("step", sequence=h.step)
        self.rec.set_time("episode", sequence=h.episode)
        self.rec.set_time("sim_time", duration=self.sim_time)

    def _log(self, entity: str, data) -> None:
        self.rec.log(entity, data)
        self.counts[entity] = self.counts.get(entity, 0) + 1

    def _series(self, entity: str, values: list[float], names: list[str]) -> None:
        if entity not in self._series_named:
            self._series_named.add(entity)
            self.rec.log(entity, rr.SeriesLines(names=names), static=True)
        self._log(entity, rr.Scalars(values))

    # -- messages ----------------------------------------------------------------------------
    def log(self, msg: m.Message, t_ns: int = 0) -> None:
        """Log one message; ``t_ns`` is its receive time (for the image rate limit)."""
        handler = getattr(self, f"_on_{type(msg).__name__}", None)
        if handler is not None:
            handler(msg, t_ns)

    def _on_EpisodeEvent(self, ev: m.EpisodeEvent, t_ns: int) -> None:
        self._time(ev.header)
        level = "INFO"
        if ev.event == "start":
            text = (f"episode {ev.header.episode} start: {ev.object_id} (world {ev.world}, "
                    f"seed {ev.seed}, label {ev.label})")
        elif ev.event == "resume":
            text = f"episode {ev.header.episode} resumed at step {ev.header.step}"
        else:
            text = f"episode {ev.header.episode} end: {ev.object_id} ({ev.reason or 'done'})"
            if ev.abnormal:
                level, text = "WARN", f"{text}: ABNORMAL ({ev.abnormal})"
        self._log("log/episodes", rr.TextLog(text, level=level))
        if ev.event != "resume":
            self._log("episode/boundary", rr.Scalars([1.0 if ev.event == "start" else 0.0]))

    def _on_RawSensing(self, raw: m.RawSensing, t_ns: int) -> None:
        self.sim_time += raw.duration_s
        self._time(raw.header)
        base = f"sensors/{raw.action}"
        for name, a in raw.data.items():
            if name in ("images", "image") and a.dtype == np.uint8:
                views = a if name == "images" else a[None]
                for i, img in enumerate(views):
                    self._image(f"camera/{raw.action}/view{i}", img, t_ns)
            elif name == "audio" and a.size > 1:
                self._log(f"{base}/waveform", rr.LineStrips2D(_strips(a)))
                self._image(f"{base}/spectrogram", spectrogram(a), t_ns)
            elif name not in ("counts", "time") and a.ndim in (1, 2) and a.shape[0] > 1 \
                    and a.dtype.kind in "fiu":
                x = raw.data.get("time")
                x = x if x is not None and x.shape[:1] == a.shape[:1] else None
                self._log(f"{base}/{name}", rr.LineStrips2D(_strips(a, x)))

    def _image(self, entity: str, img: np.ndarray, t_ns: int) -> None:
        last = self._last_image.get(entity)
        if last is not None and t_ns - last < self.image_period_ns:
            self.counts["images_skipped"] = self.counts.get("images_skipped", 0) + 1
            return
        self._last_image[entity] = t_ns
        self._log(entity, rr.Image(img))

    def _on_Features(self, f: m.Features, t_ns: int) -> None:
        self._time(f.header)
        self._log(f"features/{f.modality}", rr.BarChart(f.counts))

    def _on_BeliefMsg(self, b: m.BeliefMsg, t_ns: int) -> None:
        self._time(b.header)
        p = b.belief.posterior
        names = category_names(p.shape[0], b.categories)
        self._log("belief/posterior", rr.BarChart(p))
        for k, (name, x) in enumerate(zip(names, p, strict=True)):
            self._series(f"belief/category/{k}", [float(x)], [name])
        order = np.argsort(-p, kind="stable")
        self._log("belief/named", rr.TextDocument(
            f"**episode {b.header.episode} step {b.header.step}** ({b.object_id or '?'}, "
            f"observed {', '.join(b.belief.observed) or 'nothing'})\n\n"
            "| category | P |\n|---|---|\n" + "\n".join(
                f"| {names[k]} | {p[k]:.3f} |" for k in order),
            media_type=rr.MediaType.MARKDOWN))
        self._log("belief/map_probability", rr.Scalars([float(p.max())]))
        nz = p[p > 0]
        self._log("belief/entropy", rr.Scalars([float(-(nz * np.log(nz)).sum())]))

    def _on_Decision(self, d: m.Decision, t_ns: int) -> None:
        self._time(d.header)
        for action, g in d.gains.items():
            self._series(f"planner/gain/{action}", _band(g), BAND)
        if d.gains:
            names = sorted(d.gains)
            self._log("planner/gains", rr.BarChart([d.gains[a].value for a in names]))
            self._log("planner/candidates", rr.TextDocument(", ".join(names)))
        self._series("planner/remaining", _band(d.remaining), BAND)
        table = ", ".join(f"{a} {g.value:.3f}±{g.stderr:.3f}" for a, g in
                          sorted(d.gains.items(), key=lambda kv: -kv[1].value))
        what = d.action if d.action is not None else f"STOP ({d.reason or 'stop'})"
        if d.category:
            what += f" (most probable: {d.category})"
        self._log("log/decisions", rr.TextLog(
            f"episode {d.header.episode} step {d.header.step}: {what} [{d.policy}] "
            f"IG {table or '-'}; remaining {d.remaining.value:.3f}±{d.remaining.stderr:.3f}; "
            f"{d.n_evals} evals, {d.compute_ms:.1f} ms", level="INFO"))
