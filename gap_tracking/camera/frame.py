"""One camera frame, wherever it comes from (a bag, the renderer)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Frame:
    """A frame: index in its stream, header stamp (ns), (H, W) image, and the true
    deviation ``truth_m`` and gap width ``truth_width_m`` (m, as the ground-truth
    messages carry them; NaN: none known)."""

    index: int
    stamp_ns: int
    image: np.ndarray
    truth_m: float
    truth_width_m: float = float("nan")

    @property
    def truth_mm(self) -> float:
        """The true deviation, mm (NaN: none known)."""
        return self.truth_m * 1e3
