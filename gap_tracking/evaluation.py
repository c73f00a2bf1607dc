"""Error statistics and the comparison with the paper's Tables 2 and 3.

Frames are numbered from 1 in reports, as in the paper ("frames 501-1000");
segments are inclusive.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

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


def segment_slice(n_frames: int, first: int | None, last: int | None) -> tuple[int, int]:
    """Validate a 1-based inclusive segment [first, last] against n_frames."""
    first = 1 if first is None else first
    last = n_frames if last is None else last
    if not 1 <= first <= last <= n_frames:
        raise ValueError(f"segment [{first}, {last}] is not inside frames 1..{n_frames}")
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
