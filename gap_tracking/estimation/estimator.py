"""The estimation core: PF (+ KF baseline) + BP compensation, one frame at a time.

``GapEstimator.update`` is what the ``gap_estimator`` node and the offline
pipeline both call. Time steps come from the frame stamps; the head's
position (mm) is the known input of the model. An estimate is reported only
while it rests on a measurement: until the first valid one, and from
``coast_s`` after the last valid one, every estimate is NaN (variance inf);
the next valid measurement re-draws the particles around itself.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from gap_tracking.config import CompensatorParams, Config, FilterParams, resolve_beside
from gap_tracking.errors import ConfigError, WeightsError
from gap_tracking.estimation.compensator import (BpCompensator, FeatureTracker, FilterView,
                                                 InnovationGate)
from gap_tracking.estimation.kalman import KalmanFilter
from gap_tracking.estimation.model import GapStateModel
from gap_tracking.estimation.filter_base import PfEstimate, PfSettings
from gap_tracking.estimation.particle_filter import ParticleFilter
from gap_tracking.estimation.rao_blackwell import RaoBlackwellParticleFilter
from gap_tracking.estimation.seam_curve import SeamCurve
from gap_tracking.estimation.vibration import VibrationFinder, VibrationMode
from gap_tracking.estimation.vibration_tracker import (Change, DeferredLooks, VibrationEvent,
                                                       found_state, tracker_for)

# filter.algorithm -> the particle filter the estimator runs (one interface)
FILTERS = {"rao_blackwell": RaoBlackwellParticleFilter, "bootstrap": ParticleFilter}


@dataclass(frozen=True)
class Estimate:
    """One frame's estimates (mm, mm^2); KF fields NaN when the KF is off."""

    stamp_ns: int
    measured_mm: float
    pf_mm: float
    pf_var_mm2: float
    estimate_mm: float
    estimate_var_mm2: float
    correction_mm: float
    kf_mm: float
    kf_var_mm2: float
    view: FilterView
    head_mm: float = 0.0  # the head position the frame was filtered at
    bp_share: float = 1.0  # the share of the BP correction applied (the innovation gate)
    # The robot's vibration in the deviation (mm): the modelled mode's part of it (0 with
    # no mode). The beam vibrates, not the gap.
    vibration_mm: float = 0.0

    @property
    def path_mm(self) -> float:
        """The gap's lateral position in the path frame (mm): head + compensated deviation,
        less the robot's vibration (it moves the beam, not the gap: a command that
        chased it would come a frame's latency and the axis' lag too late)."""
        return self.head_mm + self.estimate_mm - self.vibration_mm


def load_compensator(config: Config) -> tuple[BpCompensator | None, str]:
    """The configured compensator, or None and a warning (fallback), or WeightsError."""
    return load_compensator_file(config.compensator, resolve_beside(config,
                                                                    config.compensator.weights))


def load_compensator_file(params: CompensatorParams, path: Path
                          ) -> tuple[BpCompensator | None, str]:
    """The compensator in ``path`` per ``params`` (enabled, fallback_to_pf)."""
    if not params.enabled:
        return None, ""
    try:
        return BpCompensator.load(path), ""
    except WeightsError as exc:
        if params.fallback_to_pf:
            return None, f"{exc}; running the PF without BP compensation"
        raise


def innovation_gate(compensator: BpCompensator | None, gate: CompensatorParams | None
                    ) -> InnovationGate | None:
    """The gate of ``compensator``'s correction per ``gate``; None (always applied) without
    a compensator, with the gate off, or with weights without an innovation reference."""
    if compensator is None or compensator.innovation_reference_mm is None \
            or gate is None or not gate.gate:
        return None
    return InnovationGate(compensator.innovation_reference_mm, compensator.gate_window_frames,
                          gate.gate_tau_frames, gate.gate_on_ratio, gate.gate_off_ratio,
                          gate.gate_spike_ratio)


class GapEstimator:
    """PF + BP (+ KF) over a stream of measurements.

    Args:
        params: filter parameters (model, N, resampling, seed).
        period_s: nominal frame period, the time step of the first frame.
        compensator: trained BP network, or None for PF only.
        gate: how the correction is gated (``InnovationGate``); None or ``gate`` off, or
            weights without an innovation reference: the correction is always applied.
        looks_apart, looks_wait: the vibration looks in a worker process, and whether a
            frame waits for it when it is behind (``DeferredLooks``).
    """

    def __init__(self, params: FilterParams, period_s: float,
                 compensator: BpCompensator | None = None,
                 gate: CompensatorParams | None = None, looks_apart: bool = False,
                 looks_wait: bool = True) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ConfigError(f"period_s must be > 0, got {period_s!r}")
        self.params = params
        self.period_s = period_s
        self.model = GapStateModel.from_params(params, period_s)
        self.compensator = compensator
        self.curve = SeamCurve(params)  # the seam's acceleration: noise to follow, coasting
        self.features = FeatureTracker(compensator.features if compensator else [])
        # The vibration mode's life: its looks run in a process apart (looks_apart) or
        # inline, their changes applied vibration_delay_frames later either way (None:
        # nothing to find).
        self.looks: DeferredLooks | None = None
        if tracker_for(params, period_s) is not None:
            self.looks = DeferredLooks(params, period_s, params.vibration_delay_frames,
                                       looks_apart, looks_wait)
        self.vibration: VibrationMode | None = None  # the mode found (None: none found)
        self.vibration_found_ns: int | None = None
        self.gate = innovation_gate(compensator, gate)
        self.reset()

    def reset(self) -> None:
        """Start over: new particles (same seed), forget the last stamp and head position,
        and any vibration mode found (the configured model again)."""
        p = self.params
        self.curve.reset()
        self.model = self._seam_model()
        self.vibration = self.vibration_found_ns = None
        self.vibrations_lost = 0  # modes found, then no longer seen and dropped
        if self.looks is not None:
            self.looks.reset()
        self.pf = FILTERS[p.algorithm](self.model, p.n_particles, np.random.default_rng(p.seed),
                                       PfSettings.of(p))
        self.kf = KalmanFilter(self.model, init_std_mm=p.init_range_mm) if p.run_kf else None
        self.features.reset()
        if self.gate is not None:
            self.gate.reset()
        self._last_stamp_ns: int | None = None
        self._last_head_mm: float | None = None
        self._last_valid_ns: int | None = None  # stamp of the last valid measurement
        self._last_pf: PfEstimate | None = None  # the last step's estimate
        self._candidates: deque[float] = deque(maxlen=p.reacquire_frames)
        self._held_mm = math.nan  # a measurement far from the prediction, held a frame
        self.outliers = 0  # held measurements the next frame did not confirm

    def observed(self, stamp_ns: int) -> bool:
        """Whether an estimate at ``stamp_ns`` rests on a measurement: one was valid at most
        ``coast_s`` before it."""
        last = self._last_valid_ns
        return last is not None and stamp_ns - last <= self.params.coast_s * 1e9

    def close(self) -> None:
        """End the vibration looks' worker process, if any (the estimator still runs,
        without finding a mode)."""
        if self.looks is not None:
            self.looks.close()
            self.looks = None

    @property
    def finder(self) -> VibrationFinder | None:
        """The vibration tracker's longer looks (None: nothing to find)."""
        return self.looks.tracker.finder if self.looks is not None else None

    def _seam_model(self) -> GapStateModel:
        """The configured model (no vibration mode) at the acceleration noise in use."""
        return replace(GapStateModel.from_params(self.params, self.period_s),
                       accel_std_mm_s2=self.curve.accel_std_mm_s2)

    def _apply(self, event: VibrationEvent, stamp_ns: int, head_mm: float) -> None:
        """A change the vibration tracker decided at an earlier frame, applied at this one
        (``stamp_ns``, the head at ``head_mm``)."""
        if event.change is Change.LOST:
            self.model = self._seam_model()  # back to the configured model
            self.pf.drop_vibration(self.model)
            self.vibration = self.vibration_found_ns = None
            self.vibrations_lost += 1
            return
        mode = event.mode
        # The mode in the model (its stationary std: amplitude / sqrt 2).
        self.model = replace(self.model, vibration_hz=mode.hz,
                             vibration_std_mm=mode.amplitude_mm / math.sqrt(2.0))
        if event.change is Change.REFINED and self.vibration is not None:
            self.pf.retune(self.model)  # frequency and amplitude; the state kept
            self.vibration = mode
            return
        mode, state, spread = found_state(event, stamp_ns, head_mm, self.model.meas_std_mm,
                                          self.params.init_rate_mm_s)
        self.pf.adopt(self.model, state, spread)
        self.vibration, self.vibration_found_ns = mode, stamp_ns

    def _reacquire(self, measured_mm: float, stamp_ns: int) -> float:
        """The measurement the filter takes (NaN: none). After ``coast_s`` unobserved, the
        cloud has drifted: it is re-drawn around the median of ``reacquire_frames``
        consecutive measurements that agree within ``reacquire_spread_mm``, and until
        then none is taken, so a stray first value (a false gap after a stretch with
        none) is not followed."""
        p = self.params
        lost = self._last_valid_ns is not None and not self.observed(stamp_ns)
        if not (lost and math.isfinite(measured_mm)):
            self._candidates.clear()
            return measured_mm
        self._candidates.append(measured_mm)
        if len(self._candidates) < p.reacquire_frames \
                or max(self._candidates) - min(self._candidates) > p.reacquire_spread_mm:
            return math.nan
        self.pf.reinit(float(np.median(self._candidates)))
        self._candidates.clear()
        return measured_mm

    def _confirm(self, measured_mm: float, dt_s: float, move_mm: float) -> str:
        """What the filter does with a measurement while tracking: "take" it, "hold" it
        (no estimate this frame: it cannot yet tell a step from an outlier) or take it as
        a "step". A measurement more than ``confirm_sigma`` spreads (the last estimate's
        and the noise scale's) from where the filter expects it is held for a frame: a
        step in the seam (a tack, a fixture) shows again in the next frame, within
        ``confirm_spread_mm`` of the held value, and is taken then, the particles
        re-drawn around it (each keeping its rate); a spatter or a reflection taken for
        the gap does not, and is dropped (``outliers``). The particle filter's jumps
        would follow either in the frame it shows, and only part of the way."""
        p = self.params
        held, self._held_mm = self._held_mm - move_mm, math.nan
        last = self._last_pf
        verdict = "take"
        if p.confirm_sigma > 0 and math.isfinite(measured_mm) and last is not None:
            expected = last.mean_mm + last.rate_mm_s * self.model.clip_dt(dt_s) - move_mm
            spread = math.sqrt(last.var_mm2 + self.model.meas_std_mm ** 2)
            if abs(measured_mm - expected) > p.confirm_sigma * spread:
                if abs(measured_mm - held) <= p.confirm_spread_mm:
                    return "step"  # seen twice: the seam moved
                self._held_mm, verdict = measured_mm, "hold"
        if math.isfinite(held):
            self.outliers += 1  # not seen again
        return verdict

    def update(self, stamp_ns: int, measured_mm: float, head_mm: float = 0.0) -> Estimate:
        """Filter one frame's measurement (NaN: no valid gap) at the head position head_mm:
        the frame's time step, the measurement admitted (or held), the particle filter's
        step, the vibration mode's changes due now, the estimate compensated."""
        dt, move = self._advance(stamp_ns, head_mm)
        measured_mm, held, coasting = self._admit(measured_mm, stamp_ns, dt, move)
        pf = self._filter(measured_mm, stamp_ns, dt, move - self.curve.bend(
            dt, coasting, self.model.clip_dt))
        if self.looks is not None:
            self._track_vibration(measured_mm, stamp_ns, head_mm, dt)
        return self._estimate(pf, measured_mm, stamp_ns, head_mm, dt, move, held)

    def _advance(self, stamp_ns: int, head_mm: float) -> tuple[float, float]:
        """The time step (s) to this frame and the head's move (mm) since the last one;
        ConfigError for a stamp not after the last."""
        if self._last_stamp_ns is None:
            dt = self.period_s
        elif stamp_ns <= self._last_stamp_ns:
            raise ConfigError(f"frame stamp {stamp_ns} ns is not after the previous "
                              f"{self._last_stamp_ns} ns")
        else:
            dt = (stamp_ns - self._last_stamp_ns) * 1e-9
        move = 0.0 if self._last_head_mm is None else head_mm - self._last_head_mm
        self._last_stamp_ns, self._last_head_mm = stamp_ns, head_mm
        return dt, move

    def _admit(self, measured_mm: float, stamp_ns: int, dt: float, move: float
               ) -> tuple[float, bool, bool]:
        """The measurement the filter takes (NaN: none), whether it is held a frame, and
        whether the filter coasts (tracking, without one): out of range is none;
        re-acquired after a loss (``_reacquire``); far from the prediction, held or taken
        as a step (``_confirm``: the cloud starts over on it)."""
        if not abs(measured_mm) <= self.params.max_abs_measurement_mm:
            measured_mm = math.nan  # inf, or far outside any image: not a measurement
        tracking = self.observed(stamp_ns)  # else a re-acquisition judges the measurement
        measured_mm = self._reacquire(measured_mm, stamp_ns)
        verdict = self._confirm(measured_mm, dt, move) if tracking else "take"
        if verdict == "hold":
            measured_mm = math.nan
        if math.isfinite(measured_mm):
            self._last_valid_ns = stamp_ns
        if verdict == "step":  # seen twice: the cloud starts over on it, rates kept
            self.pf.reinit(measured_mm)
        return measured_mm, verdict == "hold", tracking and not math.isfinite(measured_mm)

    def _filter(self, measured_mm: float, stamp_ns: int, dt: float, shift_mm: float
                ) -> PfEstimate:
        """The particle filter's step (``shift_mm``: the head's move less the seam's bend
        while coasting), and the acceleration noise following the seam."""
        pf = self.pf.step(measured_mm, dt, shift_mm)
        self._last_pf = pf
        if pf.updated:
            self.curve.add_rate(stamp_ns * 1e-9, pf.rate_mm_s)
        want = self.curve.follow()
        if want is not None:
            self.model = replace(self.model, accel_std_mm_s2=want)
            self.pf.retune(self.model)
        return pf

    def _track_vibration(self, measured_mm: float, stamp_ns: int, head_mm: float,
                         dt: float) -> None:
        """Hand the frame to the vibration looks; apply the changes due at it."""
        assert self.looks is not None
        # The finders' windows are frames at the camera's rate: a frame that never came
        # (dropped on the wall clock, the tracker behind) is a frame without a
        # measurement, or the spectrum would be of unevenly spaced samples.
        missed = min(round(dt / self.period_s) - 1, 4 * self.params.vibration_window_frames)
        for _ in range(max(missed, 0)):
            self.looks.feed(math.nan, stamp_ns, head_mm)
        self.looks.feed(measured_mm, stamp_ns, head_mm)
        for event in self.looks.due():
            self._apply(event, stamp_ns, head_mm)

    def _estimate(self, pf: PfEstimate, measured_mm: float, stamp_ns: int, head_mm: float,
                  dt: float, move: float, held: bool) -> Estimate:
        """The frame's estimate: the PF's, the BP correction (gated) added, the KF's
        beside; NaN while held or unobserved."""
        view = FilterView(pf.mean_mm, math.sqrt(pf.var_mm2), pf.rate_mm_s, pf.prior_mean_mm,
                          measured_mm)
        correction, share = 0.0, 1.0
        if self.compensator is not None:
            correction = self.compensator.correction(self.features(view))
            if self.gate is not None:
                share = self.gate(measured_mm - pf.prior_mean_mm)
                correction *= share
        kf_mm = kf_var = math.nan
        if self.kf is not None:
            kf = self.kf.step(measured_mm, dt, move)
            kf_mm, kf_var = kf.mean_mm, kf.var_mm2
        if held or not self.observed(stamp_ns):  # no estimate to act on: a step or an
            # outlier, the next frame says; or nothing seen for too long
            return Estimate(stamp_ns, measured_mm, math.nan, math.inf, math.nan, math.inf,
                            math.nan, math.nan, math.inf, view, head_mm, share)
        return Estimate(stamp_ns, measured_mm, pf.mean_mm, pf.var_mm2, pf.mean_mm + correction,
                        pf.var_mm2, correction, kf_mm, kf_var, view, head_mm, share,
                        self.pf.oscillation_mm())
