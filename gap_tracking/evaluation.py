"""Error statistics and the comparison with the paper's Tables 2 and 3.

Frames are numbered from 1 in reports, as in the paper ("frames 501-1000");
segments are inclusive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from gap_tracking import topics
from gap_tracking.bagio import BagReader, read_truth_mm, stamp_ns_of
from gap_tracking.errors import BagError, GapTrackingError

# Paper Table 3 (frames 501-1000) and Table 2 (frames 1-500), mm and mm^2.
PAPER_TABLE3 = {
    "measured": {"min_mm": -0.0718, "max_mm": 0.0980, "mean_mm": 0.0281, "variance_mm2": 8.112e-4},
    "pf": {"min_mm": -0.0252, "max_mm": 0.0685, "mean_mm": 0.0198, "variance_mm2": 4.075e-4},
    "pf_bp": {"min_mm": -0.0444, "max_mm": 0.0298, "mean_mm": 0.0133, "variance_mm2": 2.729e-4},
}
PAPER_TABLE2 = {
    "measured": {"min_mm": -0.0723, "max_mm": 0.0896, "mean_mm": 0.0197, "variance_mm2": 6.316e-4},
    "pf": {"min_mm": -0.0537, "max_mm": 0.0346, "mean_mm": 0.0163, "variance_mm2": 4.201e-4},
}
STAT_KEYS = ("min_mm", "max_mm", "mean_abs_mm", "mean_mm", "variance_mm2", "rmse_mm",
             "p99_abs_mm", "paper_err_mean_mm")


def error_stats(predicted_mm: Sequence[float], truth_mm: Sequence[float]) -> dict[str, float]:
    """Statistics of predicted - truth over the frames where both are finite.

    ``paper_err_mean_mm`` is the mean of the paper's Eq. 25,
    Err = abs(predicted) - abs(real). ``valid_fraction`` is the share of frames
    with a finite prediction (a measurement says NaN when it sees no gap).
    """
    pred = np.asarray(predicted_mm, dtype=float)
    real = np.asarray(truth_mm, dtype=float)
    ok = np.isfinite(pred) & np.isfinite(real)
    if not ok.any():
        nan = float("nan")
        return {**{k: nan for k in STAT_KEYS}, "valid_fraction": 0.0}
    err = pred[ok] - real[ok]
    return {
        "min_mm": float(err.min()),
        "max_mm": float(err.max()),
        "mean_abs_mm": float(np.mean(np.abs(err))),
        "mean_mm": float(err.mean()),
        "variance_mm2": float(err.var()),
        "rmse_mm": float(math.sqrt(np.mean(err ** 2))),
        "p99_abs_mm": float(np.percentile(np.abs(err), 99)),
        "paper_err_mean_mm": float(np.mean(np.abs(pred[ok]) - np.abs(real[ok]))),
        "valid_fraction": float(ok.sum() / max(int(np.isfinite(real).sum()), 1)),
    }


def paper_rows(first: int, last: int) -> dict[str, dict[str, float]] | None:
    """The paper's table for a segment it reports (1-500: Table 2, 501-1000: Table 3)."""
    return {(1, 500): PAPER_TABLE2, (501, 1000): PAPER_TABLE3}.get((first, last))


def segment_slice(n_frames: int, first: int | None, last: int | None) -> tuple[int, int]:
    """Validate a 1-based inclusive segment [first, last] against n_frames."""
    first = 1 if first is None else first
    last = n_frames if last is None else last
    if not 1 <= first <= last <= n_frames:
        raise GapTrackingError(f"segment [{first}, {last}] is not inside frames 1..{n_frames}")
    return first, last


def format_table(rows: dict[str, dict[str, float]], paper: dict[str, dict[str, float]]
                 | None = None) -> str:
    """A plain-text table of error statistics, the paper's rows beside ours."""
    head = (f"{'method':<22}{'min':>9}{'max':>9}{'mean|e|':>9}{'mean':>9}"
            f"{'var mm2':>11}{'rmse':>9}{'p99|e|':>9}{'Eq.25':>9}")
    lines = [head, "-" * len(head)]
    for name, s in rows.items():
        lines.append(f"{name:<22}{s['min_mm']:>9.4f}{s['max_mm']:>9.4f}{s['mean_abs_mm']:>9.4f}"
                     f"{s['mean_mm']:>9.4f}{s['variance_mm2']:>11.3e}{s['rmse_mm']:>9.4f}"
                     f"{s['p99_abs_mm']:>9.4f}{s['paper_err_mean_mm']:>9.4f}")
        if paper and name in paper:
            p = paper[name]
            lines.append(f"{'  paper ' + name:<22}{p['min_mm']:>9.4f}{p['max_mm']:>9.4f}"
                         f"{p['mean_mm']:>9.4f}{'':>9}{p['variance_mm2']:>11.3e}")
    return "\n".join(lines)


# ------------------------------------------------------------------ run bags
# Method name -> topic; the order is the table's.
METHOD_TOPICS = {
    "reference": topics.MEASUREMENT_REFERENCE,
    "measured": topics.MEASUREMENT,
    "kf": topics.ESTIMATE_KF,
    "pf": topics.ESTIMATE_PF,
    "pf_bp": topics.ESTIMATE,
}
BEAM_ON_GAP_MM = 0.05        # half the 0.1 mm gap
CLOSED_LOOP_SETTLE_S = 0.1   # closed-loop figures start after the first 100 ms


@dataclass
class RunSeries:
    """A run's per-frame series aligned on the truth's stamps (mm; NaN where missing)."""

    stamps_ns: np.ndarray
    truth_mm: np.ndarray
    methods: dict[str, np.ndarray]
    head_mm: np.ndarray | None
    width_mm: np.ndarray | None = None  # /gap/width, where the run has it
    truth_width_mm: np.ndarray | None = None  # the gap's true width, where known


def _value_mm(msg: object, msgtype: str) -> float:
    if msgtype == topics.POSE_COV_TYPE:
        return float(msg.pose.pose.position.y) * 1e3  # type: ignore[attr-defined]
    return float(msg.point.y) * 1e3  # type: ignore[attr-defined]


def load_run(run_bag: str | Path, truth_bag: str | Path | None = None,
             truth_mm: dict[int, float] | None = None) -> RunSeries:
    """Read a run bag (offline or recorded) and align every method on the ground truth:
    ``truth_mm`` ({stamp ns: mm}, a known seam's) if given, else ``truth_bag``'s, else
    the run bag's own."""
    with BagReader(run_bag) as bag:
        available = bag.topics
        wanted = [t for t in METHOD_TOPICS.values() if t in available]
        wanted += [t for t in (topics.HEAD_POSITION, topics.GAP_WIDTH) if t in available]
        if truth_bag is None and truth_mm is None:
            bag.require(topics.GROUND_TRUTH, topics.POINT_TYPE)
            wanted.append(topics.GROUND_TRUTH)
        if not any(t in available for t in METHOD_TOPICS.values()):
            raise BagError(f"{bag.path}: holds none of the estimate topics "
                           f"({', '.join(METHOD_TOPICS.values())})")
        series: dict[str, dict[int, float]] = {t: {} for t in wanted}
        for m in bag.messages(wanted):
            msg = m.decode()
            series[m.topic][stamp_ns_of(msg)] = _value_mm(msg, m.msgtype)
    truth = truth_mm if truth_mm is not None else read_truth_mm(truth_bag) \
        if truth_bag is not None else series[topics.GROUND_TRUTH]
    if not truth:
        raise BagError(f"{truth_bag or run_bag}: ground truth holds no messages")
    stamps = np.array(sorted(truth), dtype=np.int64)
    methods = {name: np.array([series[t].get(int(s), np.nan) for s in stamps])
               for name, t in METHOD_TOPICS.items() if t in series}
    head = None
    if topics.HEAD_POSITION in series and series[topics.HEAD_POSITION]:
        hs = np.array(sorted(series[topics.HEAD_POSITION]), dtype=np.int64)
        hv = np.array([series[topics.HEAD_POSITION][int(s)] for s in hs])
        head = np.interp(stamps, hs, hv)
    width = truth_width = None
    if series.get(topics.GAP_WIDTH):
        width = np.array([series[topics.GAP_WIDTH].get(int(s), np.nan) for s in stamps])
        known = read_truth_mm(truth_bag or run_bag, topics.GROUND_TRUTH_WIDTH)
        if known:
            truth_width = np.array([known.get(int(s), np.nan) for s in stamps])
    return RunSeries(stamps, np.array([truth[int(s)] for s in stamps]), methods, head, width,
                     truth_width)


def width_figures(width_mm: np.ndarray, truth_mm: np.ndarray | None = None
                  ) -> dict[str, float] | None:
    """The gap's width over a run (mm): median, 5 % and 95 % percentiles over the frames
    that show it, and the fraction that do; with the true width (``truth_mm``), the
    median true width and the measured - true error's median and p95 of its absolute
    value over the frames that show it. None when no frame does."""
    ok = np.isfinite(width_mm)
    shown = width_mm[ok]
    if not shown.size:
        return None
    p5, median, p95 = np.percentile(shown, [5, 50, 95])
    out = {"median_mm": float(median), "p5_mm": float(p5), "p95_mm": float(p95),
           "shown_fraction": shown.size / width_mm.size}
    if truth_mm is not None and np.isfinite(truth_mm[ok]).any():
        both = ok & np.isfinite(truth_mm)
        err = width_mm[both] - truth_mm[both]
        out.update({"truth_median_mm": float(np.median(truth_mm[both])),
                    "error_median_mm": float(np.median(err)),
                    "error_p95_abs_mm": float(np.percentile(np.abs(err), 95))})
    return out


def format_width(figures: dict[str, float]) -> str:
    """One line of ``width_figures``."""
    line = (f"gap width (the ridge's FWHM): median {figures['median_mm']:.3f} mm, 5-95 % "
            f"{figures['p5_mm']:.3f}-{figures['p95_mm']:.3f} mm, on "
            f"{figures['shown_fraction']:.1%} of the frames")
    if "error_median_mm" in figures:
        line += (f"; against the true width (median {figures['truth_median_mm']:.3f} mm): "
                 f"error median {figures['error_median_mm']:+.4f} mm, p95 |error| "
                 f"{figures['error_p95_abs_mm']:.4f} mm")
    return line


def has_truth(run_bag: str | Path) -> bool:
    """Whether a run bag carries ground truth (a recording of a real weld does not)."""
    with BagReader(run_bag) as bag:
        return bag.topics.get(topics.GROUND_TRUTH) == topics.POINT_TYPE and \
            bag.count(topics.GROUND_TRUTH) > 0


def run_values(run_bag: str | Path, wanted: Sequence[str]) -> Iterator[tuple[str, int, float]]:
    """(topic, header stamp, value) of every message of the ``wanted`` topics a run bag
    holds, in log order: deviations and positions in mm, velocities in mm/s. BagError
    for a bag with neither measurements nor estimates (not a run bag)."""
    with BagReader(run_bag) as bag:
        present = [t for t in wanted if bag.count(t)]
        if not bag.count(topics.MEASUREMENT) and not bag.count(topics.ESTIMATE):
            raise BagError(f"{bag.path}: holds neither {topics.MEASUREMENT} nor "
                           f"{topics.ESTIMATE}: not a run bag")
        for m in bag.messages(present):
            msg = m.decode()
            if m.topic == topics.CMD_TWIST:
                yield m.topic, stamp_ns_of(msg), float(msg.twist.linear.y) * 1e3  # type: ignore
            else:
                yield m.topic, stamp_ns_of(msg), _value_mm(msg, m.msgtype)


def run_overview(run_bag: str | Path) -> dict[str, object]:
    """What a run without ground truth can tell: frames, the fraction with a valid
    measurement and a valid estimate, and the range of the commands (mm, mm/s)."""
    values: dict[str, list[float]] = {t: [] for t in (topics.MEASUREMENT, topics.ESTIMATE,
                                                      topics.CMD_OFFSET, topics.CMD_TWIST,
                                                      topics.GAP_WIDTH)}
    for topic, _, value in run_values(run_bag, list(values)):
        values[topic].append(value)

    def fraction(t: str) -> float:
        v = np.array(values[t])
        return float(np.mean(np.isfinite(v))) if v.size else float("nan")

    def extent(t: str) -> list[float] | None:
        v = np.array(values[t])
        return [float(v.min()), float(v.max())] if v.size else None
    return {"frames": max(len(values[topics.MEASUREMENT]), len(values[topics.ESTIMATE])),
            "ground_truth": False,
            "valid_fraction": {"measured": fraction(topics.MEASUREMENT),
                               "pf_bp": fraction(topics.ESTIMATE)},
            "command_offset_mm": extent(topics.CMD_OFFSET),
            "command_velocity_mm_s": extent(topics.CMD_TWIST),
            "gap_width": width_figures(np.array(values[topics.GAP_WIDTH]))
            if values[topics.GAP_WIDTH] else None}


def format_overview(overview: dict[str, object]) -> str:
    """One paragraph of ``run_overview``."""
    valid = overview["valid_fraction"]
    lines = [f"no ground truth: {overview['frames']} frames, valid measurement "
             f"{valid['measured']:.1%}, valid estimate {valid['pf_bp']:.1%}"]  # type: ignore
    for key, unit in (("command_offset_mm", "mm"), ("command_velocity_mm_s", "mm/s")):
        if overview[key] is not None:
            lo, hi = overview[key]  # type: ignore[misc]
            lines.append(f"{key.split('_')[1]} commands from {lo:.4f} to {hi:.4f} {unit}")
    if overview.get("gap_width"):
        lines.append(format_width(overview["gap_width"]))  # type: ignore[arg-type]
    return "\n".join(lines)


# How a run's errors are scored: each method over the frames it has a value, or all
# over the frames where the measurement and the PF + BP estimate both have one (a run
# with stretches the camera cannot see, where the estimate coasts: the two compare on
# the same frames; valid fractions stay each method's own).
SCORED = ("each", "both")


def evaluate_run(run: RunSeries, first: int | None = None, last: int | None = None,
                 scored: str = "each") -> dict[str, object]:
    """The ``evaluate --json`` object for frames [first, last] (1-based), the errors
    ``scored`` as ``SCORED`` says."""
    if scored not in SCORED:
        raise ValueError(f"scored must be one of {SCORED}, got {scored!r}")
    first, last = segment_slice(len(run.stamps_ns), first, last)
    sl = slice(first - 1, last)
    both = np.ones(len(run.stamps_ns), bool)
    if scored == "both":
        for name in ("measured", "pf_bp"):
            if name in run.methods:
                both &= np.isfinite(run.methods[name])
    methods = {}
    for name, values in run.methods.items():
        stats = error_stats(values[sl], run.truth_mm[sl])
        if scored == "both":
            stats = {**error_stats(np.where(both, values, np.nan)[sl], run.truth_mm[sl]),
                     "valid_fraction": stats["valid_fraction"]}
        methods[name] = {k: stats[k] for k in STAT_KEYS + ("valid_fraction",)}
    out: dict[str, object] = {"frames": last - first + 1, "segment": [first, last],
                              "methods": methods}
    if scored != "each":
        out["scored"] = scored
    if run.head_mm is not None:
        t_s = (run.stamps_ns - run.stamps_ns[0]) * 1e-9
        out["closed_loop"] = closed_loop_figures(run.truth_mm[sl], t_s[sl])
    if run.width_mm is not None:
        out["gap_width"] = width_figures(
            run.width_mm[sl], run.truth_width_mm[sl] if run.truth_width_mm is not None else None)
    return out


def closed_loop_figures(truth_mm: np.ndarray, t_s: np.ndarray) -> dict[str, float]:
    """Beam on gap (|true deviation| <= BEAM_ON_GAP_MM) and the largest |deviation| (mm)
    over the frames from CLOSED_LOOP_SETTLE_S on; truth_mm, t_s: (n,), t from the start."""
    dev = np.asarray(truth_mm)[np.asarray(t_s) >= CLOSED_LOOP_SETTLE_S]
    if not dev.size:
        return {"beam_on_gap_fraction": float("nan"), "max_abs_deviation_mm": float("nan")}
    return {"beam_on_gap_fraction": float(np.mean(np.abs(dev) <= BEAM_ON_GAP_MM)),
            "max_abs_deviation_mm": float(np.max(np.abs(dev)))}


def valid_fractions(run: RunSeries, first: int, last: int) -> dict[str, float]:
    """Share of frames in the segment where each method gave a finite value."""
    sl = slice(first - 1, last)
    return {name: float(np.isfinite(v[sl]).mean()) for name, v in run.methods.items()}


def plot_run(run: RunSeries, first: int | None, last: int | None, out: str | Path,
             title: str = "") -> None:
    """Deviation curves (paper Fig. 12) and error curves (Fig. 13) as one PNG, with the
    gap's width below them where the run has it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first, last = segment_slice(len(run.stamps_ns), first, last)
    sl = slice(first - 1, last)
    k = np.arange(first, last + 1)
    style = {"reference": ("paper measurement (P1/P2, integer px)", "0.75", 0.8),
             "measured": ("measured (IR images)", "tab:gray", 0.8),
             "kf": ("Kalman filter", "tab:green", 1.0),
             "pf": ("particle filter", "tab:blue", 1.2),
             "pf_bp": ("PF + BP compensation", "tab:red", 1.4)}
    show_width = run.width_mm is not None and bool(np.isfinite(run.width_mm[sl]).any())
    fig, axes = plt.subplots(3 if show_width else 2, 1, figsize=(11, 10 if show_width else 8),
                             sharex=True, height_ratios=[3, 3, 1.4] if show_width else None)
    ax1, ax2 = axes[0], axes[1]
    for name, values in run.methods.items():
        label, colour, width = style[name]
        ax1.plot(k, values[sl], color=colour, lw=width, label=label)
        ax2.plot(k, values[sl] - run.truth_mm[sl], color=colour, lw=width, label=label)
    ax1.plot(k, run.truth_mm[sl], color="k", lw=1.6, ls="--", label="real deviation")
    ax2.axhline(0.0, color="k", lw=0.8)
    for y in (-BEAM_ON_GAP_MM, BEAM_ON_GAP_MM):
        ax2.axhline(y, color="k", lw=0.6, ls=":")
    ax1.set_ylabel("deviation between laser beam and gap / mm")
    ax2.set_ylabel("deviation error / mm")
    ax2.set_xlabel("sampling point / frame")
    ax1.set_title(title or "Predicted deviation of different methods (cf. paper Fig. 12)")
    ax2.set_title("Deviation errors of different methods (cf. paper Fig. 13); "
                  "dotted: +-0.05 mm, half the gap")
    ax1.legend(loc="best", fontsize=8)
    ax2.legend(loc="best", fontsize=8)
    if show_width:
        ax2.set_xlabel("")
        ax3 = axes[2]
        ax3.plot(k, run.width_mm[sl], ".", color="tab:purple", ms=1.5)  # type: ignore[index]
        ax3.set_ylabel("gap width / mm")
        ax3.set_xlabel("sampling point / frame")
        ax3.set_title("The gap's width as the camera sees it (the ridge's FWHM, /gap/width)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------ a recorded run
