"""The vibration mode's life, off the frame path: found, refined, lost.

``VibrationTracker`` feeds every frame's measured deviation (in the path
frame: the head's own moves added back) to the finders of
``vibration.py`` and decides what the filter's model should do about it:
``FOUND`` a mode (with the fit's state at that frame), ``REFINED`` its
frequency and amplitude, ``LOST`` it. It needs nothing of the filter, so it
can run anywhere.

``DeferredLooks`` runs it either in the caller's thread or in a worker
process of its own, and hands back the events of frame k at frame
k + ``delay_frames``, never sooner and never later: when the worker has not
finished frame k by then, the caller waits for it. So the filter's answer is
the same bit for bit whether the looks run inline (offline), in a worker
behind a lock-step replay or behind a live camera; only where the time is
spent changes. A spectrum look costs 0.7-1.5 ms and a refining look
(1024 frames) 2.5 ms on a slow 2-core machine, more than a frame period at
1000 frames/s; in the worker they no longer delay the frame that triggered
them. A process, not a thread: the filter's compiled kernels release the
interpreter lock on every call, and each time the frame path would wait for
a thread in the middle of a look to give it back.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from gap_tracking.config import FilterParams
from gap_tracking.errors import ConfigError
from gap_tracking.estimation.look_worker import LookWorker
from gap_tracking.estimation.quick_look import QuickLook
from gap_tracking.estimation.vibration import VibrationFinder, VibrationMode

# Looks in a row (one every 32 frames) that must no longer see a mode found before it is
# dropped from the model: 0.26 s at 1000 frames/s.
VIBRATION_MISSES = 8
# A mode no look has seen for this long is dropped (s): when frames are skipped
# (the tracker behind a wall-clock camera) the spectra, which need 80 % of their window,
# may not look at all, and quick looks, which need half, may have found it.
VIBRATION_UNSEEN_S = 1.0
# Frames between two fits of a mode the quick looks found while the longer looks' window
# fills (the mode's frequency, refined as the window grows).
YOUNG_MODE_EVERY = 16


class Change(enum.Enum):
    """What a vibration event asks of the filter's model."""

    FOUND = "found"
    REFINED = "refined"
    LOST = "lost"


@dataclass(frozen=True)
class VibrationEvent:
    """A change of the vibration mode decided at ``frame`` (the tracker's frame count,
    from 0), stamped ``stamp_ns``, the head then at ``head_mm``; ``mode`` None when
    lost."""

    change: Change
    frame: int
    stamp_ns: int
    head_mm: float
    mode: VibrationMode | None


def advanced(mode: VibrationMode, dt_s: float) -> VibrationMode:
    """``mode`` carried ``dt_s`` forward: the trend along its slope, the sinusoid turned by
    2 pi f dt (its amplitude kept)."""
    w = 2.0 * math.pi * mode.hz * dt_s
    c, s = math.cos(w), math.sin(w)
    return replace(mode, trend_mm=mode.trend_mm + mode.trend_rate_mm_s * dt_s,
                   o1_mm=c * mode.o1_mm - s * mode.o2_mm, o2_mm=s * mode.o1_mm + c * mode.o2_mm)


def found_state(event: VibrationEvent, stamp_ns: int, head_mm: float, meas_std_mm: float,
                init_rate_mm_s: float) -> tuple[VibrationMode, np.ndarray, np.ndarray]:
    """A mode found at ``event``, applied at the frame ``stamp_ns`` (the head at
    ``head_mm``): the mode carried to that frame, and the filter's state to start from
    there with its spread (deviation, rate, seam, o1, o2; mm, mm/s): where the fit (path
    frame) puts it, the trend less the head as the seam deviation, its slope as the rate,
    the sinusoid as the oscillator."""
    assert event.mode is not None
    mode = advanced(event.mode, (stamp_ns - event.stamp_ns) * 1e-9)
    deviation = mode.trend_mm - head_mm
    state = np.array([deviation, mode.trend_rate_mm_s, deviation, mode.o1_mm, mode.o2_mm])
    spread = np.array([0.5 * meas_std_mm, init_rate_mm_s, 0.0,
                       0.25 * mode.amplitude_mm, 0.25 * mode.amplitude_mm])
    return mode, state, spread


class VibrationTracker:
    """Finds a vibration mode, keeps it up to date, and drops it when it is gone.

    A mode the quick looks (``quick``, they run only while no mode is modelled) or the
    longer looks (``finder``) find is FOUND, unless its amplitude is below
    ``min_amplitude_ratio`` x the fit's residual std (the measurement's noise): too small
    to matter, it is likelier a chance peak. Until the longer looks' window is full, the
    mode fitted to all it holds refines the frequency every ``YOUNG_MODE_EVERY`` frames;
    then each longer look that sees the mode (finds it again, or its spectrum still shows
    the mode's peak: ``VibrationFinder.sees``) sets it, until refining looks four times
    as long take over. When ``VIBRATION_MISSES`` longer looks in a row no longer see the
    mode (it has died out, or it was a transient of the loop after all), or none has seen
    it for ``VIBRATION_UNSEEN_S``, it is LOST.

    Args:
        finder: makes the longer looks.
        quick: makes the quick looks (None from it: the longer looks alone find a mode).
        refiner: makes the refining looks (called when a mode is found).
        min_amplitude_ratio: a mode's amplitude over its fit's noise to be modelled.
    """

    def __init__(self, finder: Callable[[], VibrationFinder],
                 quick: Callable[[], QuickLook | None],
                 refiner: Callable[[], VibrationFinder | None],
                 min_amplitude_ratio: float) -> None:
        self._make_finder, self._make_quick, self._make_refiner = finder, quick, refiner
        self.min_amplitude_ratio = min_amplitude_ratio
        self.reset()

    def reset(self) -> None:
        """Start over: no mode, empty windows."""
        self.finder: VibrationFinder = self._make_finder()
        self.quick: QuickLook | None = self._make_quick()
        self.refiner: VibrationFinder | None = None
        self.mode: VibrationMode | None = None
        self.frame = -1  # the last frame taken
        self._misses = 0  # longer looks in a row that no longer saw the mode
        self._seen_ns = 0  # when a look last saw it

    def feed(self, measured_mm: float, stamp_ns: int, head_mm: float) -> list[VibrationEvent]:
        """Take one frame: the measured deviation (mm, NaN: none) at the head position
        head_mm, stamped stamp_ns. The changes this frame decides (at most one)."""
        self.frame += 1
        change = self._take(measured_mm + head_mm, stamp_ns)
        if change is None:
            return []
        if change is Change.FOUND:
            self._seen_ns, self._misses = stamp_ns, 0
            self.refiner = self._make_refiner()
        elif change is Change.LOST:
            self.mode, self.refiner = None, None
            self.quick = self._make_quick()  # its looks start over from here
        return [VibrationEvent(change, self.frame, stamp_ns, head_mm, self.mode)]

    def _take(self, value: float, stamp_ns: int) -> Change | None:
        looks = self.finder.looks
        mode = self.finder.add(value)
        if self.mode is None:
            first = self.quick.add(value) if self.quick is not None else None
            candidate = mode or first
            if candidate is not None \
                    and candidate.amplitude_mm >= self.min_amplitude_ratio * candidate.noise_mm:
                self.mode = candidate
                return Change.FOUND
            return None
        if (stamp_ns - self._seen_ns) * 1e-9 > VIBRATION_UNSEEN_S:
            return Change.LOST
        change = None
        held = self.finder.held
        if held < self.finder.window and held % YOUNG_MODE_EVERY == 0:
            young = self.finder.refine(self.mode)  # its window still filling
            if young is not None:
                self.mode, change = young, Change.REFINED
        refined = self.refiner.add(value) if self.refiner is not None else None
        if refined is not None and abs(refined.hz - self.mode.hz) > 0.002 * refined.hz:
            self.mode, change = refined, Change.REFINED
        if self.finder.looks == looks:
            return change
        found = mode is not None and abs(mode.hz - self.mode.hz) <= 2 * self.finder.bin_hz
        seen = found or self.finder.sees(self.mode.hz)
        if seen:
            self._seen_ns = stamp_ns
        if found and self.refiner is not None and self.refiner.looks == 0 \
                and abs(mode.hz - self.mode.hz) > 0.002 * mode.hz:
            self.mode, change = mode, Change.REFINED  # a longer look than the one that found it
        self._misses = 0 if seen else self._misses + 1
        return Change.LOST if self._misses >= VIBRATION_MISSES else change


def _finder(params: FilterParams, period_s: float, window: int, every: int = 32,
            confirm: int = 2) -> VibrationFinder | None:
    """A finder over the configured band, cut to 90 % of half the frame rate (a slower
    camera sees less of it); None when it is off, a mode is configured, or nothing of the
    band is left."""
    p = params
    max_hz = min(p.vibration_max_hz, 0.45 / period_s)
    if not p.find_vibration or p.vibration_hz > 0 or p.vibration_min_hz >= max_hz:
        return None
    try:
        return VibrationFinder(period_s, window, every, p.vibration_min_hz, max_hz,
                               p.vibration_snr, confirm)
    except ConfigError:  # the band holds too few bins of this window: nothing to find
        return None


def _quick(params: FilterParams, period_s: float) -> QuickLook | None:
    """Quick looks, short least-squares fits every 8 frames, to find a mode sooner (the
    longer looks keep it); None when the window is too short for any of the band."""
    finder = _finder(params, period_s, params.vibration_window_frames)
    try:
        return QuickLook(period_s, params.vibration_first_window_frames, 8, finder.min_hz,
                         finder.max_hz)
    except ConfigError:
        return None


def tracker_for(params: FilterParams, period_s: float) -> VibrationTracker | None:
    """The tracker the filter parameters ask for: longer looks of
    ``vibration_window_frames`` every 32 frames (two in a row confirm a peak), quick
    looks of ``vibration_first_window_frames``, refining looks four times as long every
    128 frames; None when there is nothing to find (``find_vibration`` off, a mode
    configured, or no band left at this frame rate)."""
    window = params.vibration_window_frames
    if _finder(params, period_s, window) is None:
        return None
    return VibrationTracker(lambda: _finder(params, period_s, window),
                            lambda: _quick(params, period_s),
                            lambda: _finder(params, period_s, 4 * window, every=128, confirm=1),
                            params.vibration_min_amplitude_ratio)


def warm_up(tracker: VibrationTracker) -> None:
    """Run every kind of look once on a made-up vibrating stream, then start over: the
    first calls of the FFT and the solvers cost ~20 ms, which no frame should wait for."""
    period_s = tracker.finder.period_s
    k = np.arange(5 * tracker.finder.window)
    hz = 0.5 * (tracker.finder.min_hz + tracker.finder.max_hz)
    y = 0.02 * np.sin(2.0 * math.pi * hz * k * period_s) \
        + np.random.default_rng(0).normal(0.0, 0.005, k.size)
    for i, v in enumerate(y):
        tracker.feed(float(v), 1 + round(i * period_s * 1e9), 0.0)
    tracker.reset()


class DeferredLooks:
    """Runs the ``VibrationTracker`` of the filter parameters and hands back each frame's
    events ``delay_frames`` frames later (module doc).

    Args:
        params, period_s: the filter parameters and the nominal frame period.
        delay_frames: frames between a frame and the one its events are applied at.
        apart: run the tracker in a worker process (``look_worker``; else in the
            caller's thread, as always with ``delay_frames`` 0).
        wait: when the worker is behind a frame's events, wait for it (the events are
            then applied at the frame they are due, as inline: bit for bit the same
            estimates); else apply them when they come, later (a live camera's frames
            do not wait for a look).
    """

    def __init__(self, params: FilterParams, period_s: float, delay_frames: int,
                 apart: bool, wait: bool = True) -> None:
        if delay_frames < 0:
            raise ConfigError(f"vibration_delay_frames must be >= 0, got {delay_frames}")
        self.delay_frames = delay_frames
        self.tracker = tracker_for(params, period_s)  # inline, and the finder's view
        if self.tracker is None:
            raise ConfigError("no vibration mode to look for with these parameters")
        self._events: deque[VibrationEvent] = deque()
        self._fed = -1  # the last frame handed over
        self.waits = 0  # frames that found the worker behind (and waited, with ``wait``)
        self.wait = wait
        self.worker = LookWorker(params, period_s) if apart and delay_frames > 0 else None

    @property
    def apart(self) -> bool:
        """The looks run in a worker process."""
        return self.worker is not None

    @property
    def frame(self) -> int:
        """The last frame handed over (-1: none yet)."""
        return self._fed

    def feed(self, measured_mm: float, stamp_ns: int, head_mm: float) -> None:
        """Hand one frame to the tracker."""
        self._fed += 1
        if self.worker is None:
            self._events.extend(self.tracker.feed(measured_mm, stamp_ns, head_mm))
            return
        self.worker.behind(self._fed)
        self.worker.push(self._fed, measured_mm, stamp_ns, head_mm)

    def due(self) -> list[VibrationEvent]:
        """The events of the frames up to ``delay_frames`` before the last one handed
        over, in order (with ``wait``, waiting for the worker if it is behind; else the
        ones it has posted)."""
        upto = self._fed - self.delay_frames
        w = self.worker
        if w is not None and upto >= 0:
            if w.done() < upto:
                self.waits += 1
                if self.wait:
                    w.wait(upto)
            for frame, stamp, change, head, *numbers in w.events():
                mode = VibrationMode(*numbers) if change != "lost" else None
                self._events.append(VibrationEvent(Change(change), frame, stamp, head, mode))
        out = []
        while self._events and self._events[0].frame <= upto:
            out.append(self._events.popleft())
        return out

    def reset(self) -> None:
        """Forget every frame handed over and every event not yet due; the tracker starts
        over."""
        self.tracker.reset()
        if self.worker is not None:
            self.worker.reset()
        self._events.clear()
        self._fed = -1

    def close(self) -> None:
        """End the worker process, if any."""
        if self.worker is not None:
            self.worker.close()
            self.worker = None
