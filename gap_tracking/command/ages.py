"""How old each frame was when its command left: the figures a command node reports."""

from __future__ import annotations

from array import array
from typing import Any

import numpy as np

from gap_tracking.units import NS


class CommandAges:
    """Each command's frame age (s) with that frame's stamp (ns), for the whole run."""

    def __init__(self) -> None:
        self.ages_s = array("d")
        self.stamps = array("q")

    def add(self, age_s: float, stamp_ns: int) -> None:
        """One command left ``age_s`` after the exposure of the frame stamped ``stamp_ns``."""
        self.ages_s.append(age_s)
        self.stamps.append(stamp_ns)

    def figures(self) -> dict[str, Any] | None:
        """The ages (ms): ``frames``, ``p50_ms``, ``p99_ms``, ``max_ms`` and the p99 of
        each second of frames (``p99_per_second_ms``); None without a command."""
        if not self.ages_s:
            return None
        ms = np.frombuffer(self.ages_s, dtype=np.float64) * 1e3
        second = (np.frombuffer(self.stamps, dtype=np.int64) - self.stamps[0]) // NS
        return {"frames": int(ms.size), "p50_ms": float(np.percentile(ms, 50)),
                "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()),
                "p99_per_second_ms": [float(np.percentile(ms[second == k], 99))
                                      for k in range(int(second[-1]) + 1)
                                      if np.any(second == k)]}

    def line(self) -> str:
        """``figures`` as one line."""
        f = self.figures()
        if f is None:
            return "no frame stamped on this node's clock"
        per_s = " ".join(f"{x:.1f}" for x in f["p99_per_second_ms"])
        return (f"exposure-to-command latency over {f['frames']} frames: p50 "
                f"{f['p50_ms']:.3f} ms, p99 {f['p99_ms']:.3f} ms, "
                f"max {f['max_ms']:.3f} ms; p99 per second: {per_s} ms")
