"""The BP (back-propagation) compensator of the paper's section 4.2.

A small sigmoid network (p inputs, 2p + 1 hidden neurons by the
Hecht-Nielsen rule, one linear output; the default one input makes it
1-3-1) predicts ``x_compensated``, the PF's residual error, which is added
to the PF estimate and clipped to ``bound_mm``. ``InnovationGate`` decides
how much of it to apply: all of it while the PF's innovations look as on
the training frames, none when they do not.

The paper feeds it E_measured and E_predicted, errors against the true
deviation that nobody knows during a weld. Here every input is known at
frame k (see ``FEATURES`` and docs/estimation.md); training uses the ground
truth only for the target, truth - PF estimate.

Training (``bp_training``) runs in torch (seeded generator); inference at
1000 frames/s runs the same weights in numpy (a few microseconds instead of
a torch call's tens). A weights file is JSON: architecture, features, normalisation, the
weights, the training bags and the training/validation errors.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from numba import njit

from gap_tracking.errors import ConfigError, WeightsError

FORMAT = "gap_tracking.bp_compensator/1"


@dataclass(frozen=True)
class FilterView:
    """What the compensator may see at frame k (all known online), mm / mm/s."""

    pf_mean_mm: float
    pf_std_mm: float
    pf_rate_mm_s: float
    pf_prior_mm: float
    measured_mm: float  # NaN when the frame had no valid gap


class FeatureTracker:
    """Turns FilterViews into the network's input vector, keeping the history it needs.

    Feature names: those in ``FEATURES``, plus ``innovation_lagK`` (the
    innovation K valid frames ago) and ``innovation_meanK`` (mean of the last
    K innovations).
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.names = list(names)
        self._getters = [_feature(n) for n in self.names]
        depth = [int(m.group(2)) + (m.group(1) == "lag")
                 for m in map(_HISTORY_RE.fullmatch, self.names) if m]
        self._innovations: deque[float] = deque([0.0] * max(depth, default=1),
                                                maxlen=max(depth, default=1))

    def reset(self) -> None:
        """Forget the history (filter reset)."""
        self._innovations.extend([0.0] * (self._innovations.maxlen or 1))

    def __call__(self, view: FilterView) -> np.ndarray:
        """The feature vector of this frame, (p,) float64."""
        innovation = view.measured_mm - view.pf_prior_mm
        if math.isfinite(innovation):
            self._innovations.appendleft(innovation)
        return np.array([get(view, self._innovations) for get in self._getters])


_HISTORY_RE = re.compile(r"innovation_(lag|mean)(\d+)")


def _feature(name: str) -> Callable[[FilterView, deque[float]], float]:
    if name in FEATURES:
        return FEATURES[name]
    m = _HISTORY_RE.fullmatch(name)
    if m and m.group(1) == "lag" and int(m.group(2)) < 1000:
        k = int(m.group(2))
        return lambda v, hist: hist[k]
    if m and m.group(1) == "mean" and 0 < int(m.group(2)) <= 1000:
        k = int(m.group(2))
        return lambda v, hist: sum(itertools.islice(hist, k)) / k
    raise WeightsError(f"unknown compensator feature {name!r} (known: {', '.join(FEATURES)}, "
                       f"innovation_lagK, innovation_meanK)")


def _innovation(v: FilterView, hist: deque[float]) -> float:
    d = v.measured_mm - v.pf_prior_mm
    return d if math.isfinite(d) else 0.0


def _correction(v: FilterView, hist: deque[float]) -> float:
    return v.pf_mean_mm - v.pf_prior_mm


FEATURES: dict[str, Callable[[FilterView, deque[float]], float]] = {
    "innovation": _innovation,                        # measurement - PF prediction
    "pf_correction": _correction,                     # how far this step's update moved the PF
    "pf_rate": lambda v, h: v.pf_rate_mm_s,           # PF's seam rate estimate
    "pf_std": lambda v, h: v.pf_std_mm,               # PF spread
    "pf_estimate": lambda v, h: v.pf_mean_mm,         # the PF estimate itself
}


@njit(cache=True, nogil=True)
def _forward_one(x: np.ndarray, x_mean: np.ndarray, x_std: np.ndarray, w1: np.ndarray,
                 b1: np.ndarray, w2: np.ndarray, b2: float, y_std: float, odd: bool) -> float:
    """The network on one row, compiled: a per-frame call costs about a microsecond."""
    out = 0.0
    for k in range(2 if odd else 1):
        sign = 1.0 - 2.0 * k
        acc = b2
        for j in range(w1.shape[0]):
            net = b1[j]
            for i in range(x.size):
                net += w1[j, i] * (sign * x[i] - x_mean[i]) / x_std[i]
            acc += w2[j] / (1.0 + math.exp(-net))
        out += sign * acc
    return out * y_std * (0.5 if odd else 1.0)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


@dataclass
class BpCompensator:
    """A trained network and its normalisation; ``correction(x)`` gives mm."""

    features: list[str]
    w1: np.ndarray          # (hidden, p)
    b1: np.ndarray          # (hidden,)
    w2: np.ndarray          # (hidden,)
    b2: float
    x_mean: np.ndarray      # (p,)
    x_std: np.ndarray       # (p,)
    y_std_mm: float
    bound_mm: float = 0.05
    odd: bool = True
    record: dict[str, Any] = field(default_factory=dict)
    # The filter's innovations on the training frames (``SlowInnovation``): their slow
    # part's RMS (mm) over windows of ``gate_window_frames``; None: not recorded, no gate.
    innovation_reference_mm: float | None = None
    gate_window_frames: int = 32

    @property
    def hidden(self) -> int:
        """Number of hidden neurons."""
        return int(self.w1.shape[0])

    def _net(self, x: np.ndarray) -> np.ndarray:
        z = (x - self.x_mean) / self.x_std
        return (_sigmoid(z @ self.w1.T + self.b1) @ self.w2 + self.b2) * self.y_std_mm

    def correction_batch(self, x: np.ndarray) -> np.ndarray:
        """Corrections (M,) mm for feature rows (M, p), unclipped.

        With ``odd``, the output is (net(x) - net(-x)) / 2: mirroring the weld
        (gap on the other side of the beam) flips every feature and the
        correction, so what is learnt on one side holds on the other.
        """
        x = np.atleast_2d(x)
        return 0.5 * (self._net(x) - self._net(-x)) if self.odd else self._net(x)

    def correction(self, x: np.ndarray) -> float:
        """x_compensated (mm) for one feature vector (p,), clipped to +-bound_mm."""
        out = _forward_one(np.asarray(x, dtype=np.float64), self.x_mean, self.x_std, self.w1,
                           self.b1, self.w2, self.b2, self.y_std_mm, self.odd)
        return min(max(out, -self.bound_mm), self.bound_mm)

    # ------------------------------------------------------------- file format
    def save(self, path: str | Path) -> None:
        """Write the JSON weights file."""
        doc = {
            "format": FORMAT,
            "features": self.features,
            "architecture": {"inputs": len(self.features), "hidden": self.hidden,
                             "activation": "sigmoid", "output": "linear"},
            "normalisation": {"x_mean": self.x_mean.tolist(), "x_std": self.x_std.tolist(),
                              "y_std_mm": self.y_std_mm},
            "weights": {"w1": self.w1.tolist(), "b1": self.b1.tolist(),
                        "w2": self.w2.tolist(), "b2": self.b2},
            "bound_mm": self.bound_mm,
            "odd": self.odd,
            "record": self.record,
        }
        if self.innovation_reference_mm is not None:
            doc["gate"] = {"window_frames": self.gate_window_frames,
                           "innovation_slow_rms_mm": self.innovation_reference_mm}
        Path(path).write_text(json.dumps(doc, indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "BpCompensator":
        """Read a JSON weights file; WeightsError naming what is wrong."""
        path = Path(path)
        if not path.is_file():
            raise WeightsError(f"{path}: no such BP weights file")
        try:
            doc = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise WeightsError(f"{path}: BP weights file is not valid JSON ({exc})") from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise WeightsError(f"{path}: not a {FORMAT} weights file")
        try:
            features = list(doc["features"])
            FeatureTracker(features)
            w = doc["weights"]
            norm = doc["normalisation"]
            comp = cls(features=features,
                       w1=np.asarray(w["w1"], dtype=float), b1=np.asarray(w["b1"], dtype=float),
                       w2=np.asarray(w["w2"], dtype=float), b2=float(w["b2"]),
                       x_mean=np.asarray(norm["x_mean"], dtype=float),
                       x_std=np.asarray(norm["x_std"], dtype=float),
                       y_std_mm=float(norm["y_std_mm"]), bound_mm=float(doc["bound_mm"]),
                       odd=bool(doc.get("odd", False)),
                       record=dict(doc.get("record", {})))
            if "gate" in doc:
                comp.innovation_reference_mm = float(doc["gate"]["innovation_slow_rms_mm"])
                comp.gate_window_frames = int(doc["gate"]["window_frames"])
        except (KeyError, TypeError, ValueError) as exc:
            raise WeightsError(f"{path}: BP weights file is incomplete or malformed "
                               f"({type(exc).__name__}: {exc})") from None
        p, h = len(features), comp.hidden
        shapes_ok = (comp.w1.shape == (h, p) and comp.b1.shape == (h,) and comp.w2.shape == (h,)
                     and comp.x_mean.shape == (p,) and comp.x_std.shape == (p,))
        arrays = (comp.w1, comp.b1, comp.w2, comp.x_mean, comp.x_std)
        if not shapes_ok or not all(np.isfinite(a).all() for a in arrays) \
                or not np.all(comp.x_std > 0) or not comp.y_std_mm > 0 \
                or not (comp.innovation_reference_mm is None
                        or comp.innovation_reference_mm > 0 and comp.gate_window_frames >= 1):
            raise WeightsError(f"{path}: BP weights have wrong shapes or non-finite values")
        return comp


class SlowInnovation:
    """The slow part of the filter's innovations (measurement - PF prediction): the mean
    of the last ``window`` valid ones (their sum / window), per frame.

    A filter whose model fits the seam has nearly white innovations, and their
    mean over a few tens of frames is small. When it does not fit (a curved
    seam it lags on, a vibration it does not model) the innovations are
    correlated and this mean grows: the PF's errors are then of another kind
    than on the frames the compensator learnt from.
    """

    def __init__(self, window: int) -> None:
        self._last: deque[float] = deque(maxlen=window)
        self._window = window
        self._sum = 0.0  # of the innovations in _last, kept as they come and go

    def __call__(self, innovation: float) -> float:
        """Take one frame's innovation (NaN: none this frame); the current slow mean."""
        if math.isfinite(innovation):
            if len(self._last) == self._window:
                self._sum -= self._last[0]
            self._last.append(innovation)
            self._sum += innovation
        return self._sum / self._window


def slow_innovation_rms(innovations: Sequence[Sequence[float]], window: int,
                        first: int | None = None, last: int | None = None) -> float:
    """RMS (mm) of ``SlowInnovation`` over frames ``first``..``last`` (1-based,
    inclusive) of each run's innovations (the window fills from each run's start)."""
    values = []
    for run in innovations:
        slow = SlowInnovation(window)
        for k, v in enumerate(run, start=1):
            s = slow(v)
            if k > window and (first is None or k >= first) and (last is None or k <= last):
                values.append(s)
    if not values:
        raise WeightsError(f"no frames past the first {window} to take the innovation "
                           "reference from")
    return float(np.sqrt(np.mean(np.square(values))))


class InnovationGate:
    """How much of the BP correction to apply (0..1), from the filter's innovations.

    The compensator learnt the PF's errors on its training frames; it holds
    while the filter errs in the same way. The gate compares the slow part of
    the innovations (``SlowInnovation``, its mean square smoothed over
    ``tau_frames``) with the same figure on the training frames: at most
    ``on_ratio`` times it, the full correction; from ``off_ratio`` times, none
    (the PF alone); in between, a linear fade, so the estimate never jumps.
    It starts at ``off_ratio``: the correction comes in once the innovations
    have shown, over some ``tau_frames``, that they look as in training. A
    transient (a step in the seam, a re-acquisition) puts it back there at
    once: a slow mean beyond ``spike_ratio`` times the reference, which white
    innovations like the training frames' reach about once in 10^4 frames.
    """

    def __init__(self, reference_mm: float, window: int, tau_frames: float,
                 on_ratio: float, off_ratio: float, spike_ratio: float) -> None:
        if not 0 < on_ratio < off_ratio < spike_ratio:
            raise ConfigError(f"gate ratios must satisfy 0 < on ({on_ratio}) < off "
                              f"({off_ratio}) < spike ({spike_ratio})")
        self.reference_mm = reference_mm
        self.window = window
        self.alpha = 1.0 / tau_frames
        self.on_ratio, self.off_ratio, self.spike_ratio = on_ratio, off_ratio, spike_ratio
        self.reset()

    def reset(self) -> None:
        """Start over: no correction until the innovations have been seen."""
        self._slow = SlowInnovation(self.window)
        self._mean_square = (self.off_ratio * self.reference_mm) ** 2
        self._started = False

    @property
    def ratio(self) -> float:
        """The innovations' slow RMS now, over the training frames'."""
        return math.sqrt(self._mean_square) / self.reference_mm

    def __call__(self, innovation: float) -> float:
        """Take one frame's innovation (NaN: none); the share of the correction to apply."""
        s = self._slow(innovation)
        if abs(s) > self.spike_ratio * self.reference_mm:
            self._mean_square = max(self._mean_square, (self.off_ratio * self.reference_mm) ** 2)
        elif self._started:
            self._mean_square += self.alpha * (s * s - self._mean_square)
        self._started = True
        return min(max((self.off_ratio - self.ratio) / (self.off_ratio - self.on_ratio), 0.0),
                   1.0)
