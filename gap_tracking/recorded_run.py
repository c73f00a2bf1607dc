"""What a recorded run tells: its frames sent and answered, the drops, the
frame-to-command latency from the send-time probes, and the summary ``launch`` prints.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gap_tracking import topics, wire
from gap_tracking.bagio import BagReader
from gap_tracking.evaluation import (evaluate_run, format_overview, format_table, has_truth,
                                     load_run, paper_rows, run_overview)
from gap_tracking.units import NS


def run_latency_ms(run_bag: Path) -> tuple[np.ndarray, int, int]:
    """Frame-to-command latencies (ms) of a recorded run, frames sent, frames commanded.

    From the two latency probes (topics.FRAME_SENT, topics.CMD_SENT): for each
    frame stamp, the first command's send time minus the frame's send time.
    Without frame_sent (a live camera whose stamps are the system clock at
    exposure), the command's send time minus the frame's stamp.
    """
    sent: dict[int, int] = {}
    cmd: dict[int, int] = {}
    with BagReader(run_bag) as bag:
        wanted = [t for t in (topics.FRAME_SENT, topics.CMD_SENT) if bag.count(t)]
        for m in bag.messages(wanted):
            msg = m.decode()
            s = int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)
            ref = int(msg.time_ref.sec) * NS + int(msg.time_ref.nanosec)
            (sent if m.topic == topics.FRAME_SENT else cmd).setdefault(s, ref)
    if not sent:
        lat = np.array([(ref - s) / 1e6 for s, ref in cmd.items()])
    else:
        lat = np.array([(cmd[s] - sent[s]) / 1e6 for s in sent if s in cmd])
    return lat, len(sent), len(cmd)


def _stamps(run_bag: Path, wanted: list[str]) -> dict[str, set[int]]:
    """The distinct header stamps each topic holds (a dropped frame has none)."""
    out: dict[str, set[int]] = {t: set() for t in wanted}
    with BagReader(run_bag) as bag:
        for m in bag.messages([t for t in wanted if bag.count(t)]):
            out[m.topic].add(wire.stamp_of(m.raw))
    return out


@dataclass(frozen=True)
class RunCounts:
    """How many frames a recorded run sent, and how many each stage answered."""

    sent: int
    with_truth: int
    measured: int
    estimated: int
    complete: int       # frames with both a measurement and an estimate
    commanded: int

    @property
    def dropped(self) -> int:
        """Frames sent without both a measurement and an estimate."""
        return self.sent - self.complete


def run_counts(run_bag: Path, n_sent: int, n_cmd: int) -> RunCounts:
    """Count a recorded run's frames by their distinct stamps on each topic."""
    got = _stamps(run_bag, [topics.MEASUREMENT, topics.ESTIMATE, topics.GROUND_TRUTH])
    n = len(got[topics.GROUND_TRUTH])
    return RunCounts(max(n_sent, n, len(got[topics.MEASUREMENT])), n,
                     len(got[topics.MEASUREMENT]), len(got[topics.ESTIMATE]),
                     len(got[topics.MEASUREMENT] & got[topics.ESTIMATE]), n_cmd)


def run_figures(run_bag: Path) -> dict[str, Any]:
    """A recorded run's frame counts (sent, with ground truth, measured, estimated,
    complete, commanded, dropped) and its frame-to-command latency (``p50_ms``,
    ``p99_ms``, ``max_ms``; None without commands), as data."""
    lat, n_sent, n_cmd = run_latency_ms(run_bag)
    c = run_counts(run_bag, n_sent, n_cmd)
    latency = None if not lat.size else {
        "p50_ms": float(np.percentile(lat, 50)), "p99_ms": float(np.percentile(lat, 99)),
        "max_ms": float(lat.max())}
    return {**dataclasses.asdict(c), "dropped": c.dropped, "latency": latency}


def recorder_missed(figures: dict[str, Any]) -> int:
    """Frames the frame source sent (``source_sent``, from its own count, where known)
    that the recording does not hold: a recorder that fell behind, not a tracker's drop."""
    return max(int(figures.get("source_sent", figures["sent"])) - int(figures["sent"]), 0)


def run_summary(run_bag: Path, figures: dict[str, Any] | None = None) -> str:
    """Frames, drops, latency and the evaluation table of a recorded run (without ground
    truth, a real weld: what can be told without it); what ``launch`` prints at its end
    (``figures``: the run's ``run_figures``, if taken already)."""
    f = run_figures(run_bag) if figures is None else figures
    n, frames = f["with_truth"], f["sent"]
    missed = recorder_missed(f)
    sent = f"{frames} frames sent" if not missed else (
        f"{f['source_sent']} frames sent, {frames} in the recording ({missed} never reached "
        f"the recorder; what follows counts the recorded ones)")
    lines = [f"summary: {sent}, {n} with ground truth, "
             f"{f['measured']} with a measurement, {f['estimated']} with an estimate, "
             f"{f['dropped']} dropped; {f['commanded']}/{frames} frames commanded"]
    lat = f["latency"]
    if lat is not None:
        lines.append(f"frame-to-command latency: p50 {lat['p50_ms']:.3f} ms, "
                     f"p99 {lat['p99_ms']:.3f} ms, max {lat['max_ms']:.3f} ms")
    if not has_truth(run_bag):
        lines.append(format_overview(run_overview(run_bag)))
        return "\n".join(lines)
    run = load_run(run_bag)
    result = evaluate_run(run)
    lines.append(format_table(result["methods"], paper_rows(1, n)))  # type: ignore[arg-type]
    if "closed_loop" in result:
        cl = result["closed_loop"]
        lines.append(f"closed loop: beam on gap {cl['beam_on_gap_fraction']:.2%} after 100 ms, "
                     f"max |deviation| {cl['max_abs_deviation_mm']:.4f} mm")
    return "\n".join(lines)
