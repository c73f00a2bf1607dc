"""The vibration mode's life off the frame path: the same changes, applied a fixed number of
frames later, wherever the looks run."""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from conftest import PROBES, Processes

from gap_tracking.config import FilterParams
from gap_tracking.estimation.estimator import GapEstimator
from gap_tracking.estimation.vibration import VibrationMode
from gap_tracking.estimation.vibration_tracker import (Change, DeferredLooks, advanced,
                                                       tracker_for)

PERIOD = 1e-3


def _stream(n: int = 5000, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A curved seam with a 25 Hz mode that dies out at 2.5 s and a 40 Hz one from 3.5 s,
    1 % of the frames without a measurement; and a moving head."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * PERIOD
    y = 0.3 * np.sin(2 * np.pi * 1.5 * t) + 0.02 * (t < 2.5) * np.sin(2 * np.pi * 25 * t) \
        + 0.015 * (t > 3.5) * np.sin(2 * np.pi * 40 * t) + rng.normal(0.0, 0.01, n)
    y[rng.random(n) < 0.01] = np.nan
    return y, 0.05 * np.sin(2 * np.pi * 0.7 * t)


def _events(looks: DeferredLooks, y: np.ndarray, head: np.ndarray, reset_at: int = -1):
    out = []
    for i, (v, h) in enumerate(zip(y, head)):
        if i == reset_at:
            looks.reset()
        looks.feed(float(v), 1 + i * 1_000_000, float(h))
        out.extend((looks.frame, e) for e in looks.due())
    return out


@pytest.mark.slow
def test_looks_in_a_worker_process_decide_the_same_changes_at_the_same_frames() -> None:
    """Found, refined, lost and found again: the same events, handed back at the same
    frames, as inline; a reset in the middle starts both over alike."""
    y, head = _stream()
    params = FilterParams()
    inline = DeferredLooks(params, PERIOD, 8, apart=False)
    apart = DeferredLooks(params, PERIOD, 8, apart=True)
    try:
        assert apart.apart and not inline.apart
        for reset_at in (-1, 1800):
            got, want = _events(apart, y, head, reset_at), _events(inline, y, head, reset_at)
            apart.reset()
            inline.reset()
            assert got == want
            changes = [e.change for _, e in want]
            assert changes.count(Change.FOUND) >= 2 and Change.LOST in changes
            assert Change.REFINED in changes
            # Handed back exactly 8 frames after the frame that decided.
            assert all(at == e.frame + 8 for at, e in want)
    finally:
        apart.close()
    assert apart.worker is None


@pytest.mark.slow
def test_the_estimator_applies_a_mode_found_at_frame_k_at_k_plus_the_delay() -> None:
    """Delay 0: the model has the mode after the frame whose look found it; delay 8: eight
    frames later, started where the fit, carried forward, puts it (the estimates close)."""
    y, head = _stream()
    first: dict[int, int] = {}
    estimates = {}
    for delay in (0, 8):
        est = GapEstimator(replace(FilterParams(), vibration_delay_frames=delay), PERIOD)
        out = []
        for i in range(len(y)):
            e = est.update(1 + i * 1_000_000, float(y[i]), float(head[i]))
            out.append(e.estimate_mm)
            if est.vibration is not None:
                first.setdefault(delay, i)
        estimates[delay] = np.array(out)
    assert first[8] == first[0] + 8
    late = slice(first[8] + 1, 2400)
    assert np.nanmax(np.abs(estimates[8][late] - estimates[0][late])) < 0.02


def test_a_mode_carried_forward_is_the_sinusoid_it_fitted_later() -> None:
    """``advanced``: trend along its slope; oscillator as the model's transition turns it."""
    hz, a, p = 25.0, 0.02, 0.7
    mode = VibrationMode(hz, a, 0.1, 2.0, a * math.cos(p), a * math.sin(p), 100.0)
    later = advanced(mode, 0.013)
    w = 2 * math.pi * hz * 0.013
    assert later.trend_mm == pytest.approx(0.1 + 2.0 * 0.013)
    assert later.o1_mm == pytest.approx(a * math.cos(p + w))
    assert later.o2_mm == pytest.approx(a * math.sin(p + w))
    assert later.amplitude_mm == mode.amplitude_mm


def test_no_tracker_where_there_is_nothing_to_find() -> None:
    assert tracker_for(replace(FilterParams(), find_vibration=False), PERIOD) is None
    assert tracker_for(replace(FilterParams(), vibration_hz=25.0), PERIOD) is None
    assert tracker_for(FilterParams(), PERIOD) is not None


WORKER_PROBE = str(PROBES / "look_worker.py")


def _gone(pid: int, within_s: float) -> bool:
    """The process has exited (a zombie not yet reaped by its new parent counts) within
    ``within_s``."""
    end = time.monotonic() + within_s
    while time.monotonic() < end:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X"):
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.05)
    return False


def test_the_worker_process_ends_with_the_process_that_started_it(
        processes: Processes) -> None:
    """A tracker killed outright leaves no look worker behind: it sees its connection
    close."""
    parent = processes.start([sys.executable, WORKER_PROBE])
    worker = int(processes.line(parent))
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=10)
    if not _gone(worker, 10.0):
        os.kill(worker, signal.SIGKILL)
        pytest.fail("the look worker outlived its parent")


def test_frames_that_need_not_wait_go_on_past_a_stopped_worker() -> None:
    """``wait=False`` (a live camera): a worker that is behind (here stopped) holds no
    frame up; the events it decided come back, in order, once it runs again, later than
    the delay; with ``wait`` the same frames would have waited."""
    y, head = _stream(1500)
    params = FilterParams()
    inline = DeferredLooks(params, PERIOD, 8, apart=False)
    live = DeferredLooks(params, PERIOD, 8, apart=True, wait=False)
    try:
        want = _events(inline, y, head)
        assert want, "the stream has a mode to find"
        live.worker.process.send_signal(signal.SIGSTOP)
        t0, late = time.monotonic(), []
        for i, (v, h) in enumerate(zip(y, head)):
            if i == 300:  # 300 frames on, none held up (the ring has room for RING)
                assert late == [] and live.waits > 0 and time.monotonic() - t0 < 5.0
                live.worker.process.send_signal(signal.SIGCONT)
            live.feed(float(v), 1 + i * 1_000_000, float(h))
            late.extend((live.frame, e) for e in live.due())
        while live.worker.done() < len(y) - 1:
            time.sleep(0.001)
        for i in range(len(y), len(y) + 8):  # past the last frame's delay, no measurement
            live.feed(math.nan, 1 + i * 1_000_000, float(head[-1]))
            late.extend((live.frame, e) for e in live.due())
        assert [e for _, e in late] == [e for _, e in want]
        assert all(at >= wat for (at, _), (wat, _) in zip(late, want))
    finally:
        live.worker.process.send_signal(signal.SIGCONT)
        live.close()
