"""``gap-tracking view``: the frames with what the measurement found drawn on them.

For a run bag (``offline``, or a recorded ``launch``) and the bag of its
images, each frame is measured again by the same core with the same config
(``GapMeasurer``: deterministic, so the drawing shows what the run
measured; a frame whose deviation differs from the run's is counted and
reported, as it means the run used another config) and drawn with:

* the P1 row (cyan) and the ridge peak found on it (magenta ring, its SNR);
* the keyhole's front point (red cross) and the beam column (grey);
* the gap positions, as columns: measured (orange), estimated (green) and,
  where the bag knows it, true (yellow);
* the frame's validity reason when the measurement gave no gap;

with a strip chart of the deviations and the estimate's error under it.
The output is an MP4 (``--out run.mp4``) or a PNG sequence (``--out
folder/``); ``--sheet`` writes a contact sheet of chosen frames: the worst
errors, invalid frames, and frames evenly spaced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from gap_tracking import topics
from gap_tracking.bagio import BagReader
from gap_tracking.camera.mounting import weld_geometry
from gap_tracking.camera.replay import iter_bag_frames
from gap_tracking.config import CameraGeometry, Config
from gap_tracking.errors import GapTrackingError
from gap_tracking.evaluation import BEAM_ON_GAP_MM, run_values, segment_slice
from gap_tracking.measurement.frames import to_mono8
from gap_tracking.measurement.robust import GapMeasurer, Measurement

# BGR colours of the overlays.
P1_ROW = (255, 200, 0)
RIDGE = (255, 0, 255)
FRONT = (0, 0, 255)
BEAM = (170, 170, 170)
MEASURED = (0, 165, 255)
ESTIMATE = (0, 220, 0)
TRUTH = (0, 255, 255)
ERROR = (60, 60, 255)
TEXT = (255, 255, 255)
CHART_H_PX = 140
CHART_WINDOW = 300          # frames shown in the strip chart, up to the current one
SHEET_TILES = 12
FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class RunValues:
    """A run's per-frame values by stamp (mm; absent where the run has none)."""

    measured: dict[int, float]
    estimate: dict[int, float]
    truth: dict[int, float]


def read_run_values(run_bag: str | Path) -> RunValues:
    """Measured, estimated and true deviations of a run bag (mm), by frame stamp."""
    wanted: dict[str, dict[int, float]] = {topics.MEASUREMENT: {}, topics.ESTIMATE: {},
                                           topics.GROUND_TRUTH: {}}
    for topic, stamp, value in run_values(run_bag, list(wanted)):
        wanted[topic][stamp] = value
    return RunValues(wanted[topics.MEASUREMENT], wanted[topics.ESTIMATE],
                     wanted[topics.GROUND_TRUTH])


@dataclass(frozen=True)
class ViewFrame:
    """One frame to draw: its index (0-based), stamp, image (in the weld frame:
    ``mounting.Mounting.to_weld``) and what is known of it."""

    index: int
    stamp_ns: int
    image: np.ndarray
    measurement: Measurement
    measured_mm: float       # the run's (NaN: none)
    estimate_mm: float
    truth_mm: float


def _gray_bgr(image: np.ndarray, bit_depth: int) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(to_mono8(image, bit_depth)), cv2.COLOR_GRAY2BGR)


def _column_tick(img: np.ndarray, col: float, top: int, bottom: int, colour: tuple,
                 scale: int, thickness: int = 2) -> None:
    if math.isfinite(col):
        x = int(round((col + 0.5) * scale))
        cv2.line(img, (x, top), (x, bottom), colour, thickness, cv2.LINE_AA)


def _wrap(text: str, width_px: int, px_per_char: int = 8) -> list[str]:
    """``text`` broken at spaces into lines of at most ``width_px`` (roughly)."""
    limit = max(width_px // px_per_char, 10)
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > limit:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return lines + ([line] if line else [])


def annotate(f: ViewFrame, camera: CameraGeometry, scale: int = 2,
             caption: str = "") -> np.ndarray:
    """The frame, ``scale`` times enlarged (BGR), with the measurement drawn on it and
    ``caption`` under its text; drawn in the weld frame (the weld advancing down)."""
    camera = weld_geometry(camera)
    img = cv2.resize(_gray_bgr(f.image, camera.bit_depth), None, fx=scale, fy=scale,
                     interpolation=cv2.INTER_NEAREST)
    h = img.shape[0]
    m = f.measurement
    p1_y = int(round((camera.p1_row_px + 0.5) * scale))
    beam_y = int(round((camera.beam_row_px + 0.5) * scale))
    cv2.line(img, (0, p1_y), (img.shape[1] - 1, p1_y), P1_ROW, 1, cv2.LINE_AA)
    for y in range(0, h, 8):  # the beam column, dashed
        bx = int(round((camera.beam_col_px + 0.5) * scale))
        cv2.line(img, (bx, y), (bx, min(y + 3, h - 1)), BEAM, 1)
    # The columns first: the points the measurement found are drawn over them.
    gap_top, gap_bottom = beam_y + 4 * scale, p1_y - 4 * scale
    third = max((gap_bottom - gap_top) // 3, 1)
    _column_tick(img, camera.deviation_to_col(f.measured_mm), gap_top, gap_top + third,
                 MEASURED, scale)
    _column_tick(img, camera.deviation_to_col(f.estimate_mm), gap_top + third,
                 gap_top + 2 * third, ESTIMATE, scale)
    _column_tick(img, camera.deviation_to_col(f.truth_mm), gap_top + 2 * third, gap_bottom,
                 TRUTH, scale)
    if math.isfinite(m.p1_col_px):
        centre = (int(round((m.p1_col_px + 0.5) * scale)), p1_y)
        colour = RIDGE if math.isfinite(m.p1_mm) else BEAM  # grey: too weak to count
        cv2.circle(img, centre, 3 * scale, colour, 2, cv2.LINE_AA)
    if math.isfinite(m.front_col_px):
        c = (int(round((m.front_col_px + 0.5) * scale)),
             int(round((m.front_row_px + 0.5) * scale)))
        cv2.drawMarker(img, c, FRONT, cv2.MARKER_CROSS, 6 * scale, 2, cv2.LINE_AA)
    lines = [f"frame {f.index + 1}"]
    lines += _wrap("valid" if m.valid else f"invalid: {m.reason}", img.shape[1] - 12)
    if math.isfinite(m.p1_snr):
        lines.append(f"P1 SNR {m.p1_snr:.1f}")
    if caption:
        lines.append(caption)
    for i, text in enumerate(lines):
        cv2.putText(img, text, (6, 16 + 16 * i), FONT, 0.45, TEXT, 1, cv2.LINE_AA)
    return img


def _legend(img: np.ndarray) -> None:
    x = 6
    for label, colour in (("measured", MEASURED), ("estimate", ESTIMATE), ("true", TRUTH),
                          ("error", ERROR)):
        cv2.putText(img, label, (x, 12), FONT, 0.38, colour, 1, cv2.LINE_AA)
        x += 9 * len(label) + 12


class StripChart:
    """Deviation (upper lane) and estimate error (lower lane) up to the current frame."""

    def __init__(self, frames: list[ViewFrame], width_px: int) -> None:
        self.width = width_px
        self.measured = np.array([f.measured_mm for f in frames])
        self.estimate = np.array([f.estimate_mm for f in frames])
        self.truth = np.array([f.truth_mm for f in frames])
        values = np.concatenate([self.measured, self.estimate, self.truth])
        values = values[np.isfinite(values)]
        lo, hi = (float(values.min()), float(values.max())) if values.size else (-0.1, 0.1)
        pad = max(0.1 * (hi - lo), 0.01)
        self.lo, self.hi = lo - pad, hi + pad
        err = self.estimate - self.truth
        err = err[np.isfinite(err)]
        self.err_max = max(float(np.abs(err).max()) if err.size else 0.0, 2 * BEAM_ON_GAP_MM)

    def _poly(self, img: np.ndarray, values: np.ndarray, first: int, top: int, height: int,
              lo: float, hi: float, colour: tuple) -> None:
        n = len(values)
        step = self.width / max(CHART_WINDOW - 1, 1)
        pts: list[tuple[int, int]] = []
        for i, v in enumerate(values):
            if not math.isfinite(v):
                if len(pts) > 1:
                    cv2.polylines(img, [np.array(pts)], False, colour, 1, cv2.LINE_AA)
                pts = []
                continue
            x = int(round((first + i) * step))
            y = top + int(round((hi - v) / (hi - lo) * (height - 1)))
            pts.append((x, y))
        if len(pts) > 1 and n:
            cv2.polylines(img, [np.array(pts)], False, colour, 1, cv2.LINE_AA)
        elif len(pts) == 1:
            cv2.circle(img, pts[0], 1, colour, -1)

    def draw(self, k: int) -> np.ndarray:
        """The chart with the frames up to index ``k`` (the newest at the right edge)."""
        img = np.full((CHART_H_PX, self.width, 3), 24, np.uint8)
        start = max(0, k - CHART_WINDOW + 1)
        first = CHART_WINDOW - (k - start + 1)
        lane = (CHART_H_PX - 20) // 2
        top1, top2 = 18, 18 + lane + 2
        sl = slice(start, k + 1)
        for values, colour in ((self.measured, MEASURED), (self.truth, TRUTH),
                               (self.estimate, ESTIMATE)):
            self._poly(img, values[sl], first, top1, lane, self.lo, self.hi, colour)
        e = self.err_max
        for y in (-BEAM_ON_GAP_MM, 0.0, BEAM_ON_GAP_MM):  # half the gap either side
            yy = top2 + int(round((e - y) / (2 * e) * (lane - 1)))
            cv2.line(img, (0, yy), (self.width - 1, yy), (70, 70, 70), 1)
        self._poly(img, (self.estimate - self.truth)[sl], first, top2, lane, -e, e, ERROR)
        _legend(img)
        cv2.putText(img, f"{self.lo:+.2f}..{self.hi:+.2f} mm | error +-{e:.2f} mm",
                    (self.width - 210, CHART_H_PX - 6), FONT, 0.35, TEXT, 1, cv2.LINE_AA)
        return img


def view_frames(run_bag: str | Path, image_bag: str | Path, config: Config,
                first: int | None = None, last: int | None = None
                ) -> tuple[list[ViewFrame], int]:
    """The frames [first, last] (1-based) of the image bag with the run's values, measured
    again; and how many of them the run had measured differently (another config)."""
    values = read_run_values(run_bag)
    measurer = GapMeasurer(config.camera, config.measurement)
    with BagReader(image_bag) as bag:
        bag.require(topics.IMAGE, topics.IMAGE_TYPE)
        n = bag.count(topics.IMAGE)
    lo, hi = segment_slice(n, first, last)
    frames, differ, known = [], 0, 0
    for f in iter_bag_frames(image_bag, config.camera):
        k = f.index + 1
        if k < lo:
            continue
        if k > hi:
            break
        m = measurer.measure(f.image)
        run_measured = values.measured.get(f.stamp_ns, math.nan)
        if math.isfinite(run_measured) != math.isfinite(m.deviation_mm) or (
                math.isfinite(run_measured) and abs(run_measured - m.deviation_mm) > 1e-6):
            differ += 1
        known += f.stamp_ns in values.measured or f.stamp_ns in values.estimate
        truth = values.truth.get(f.stamp_ns, f.truth_mm)
        frames.append(ViewFrame(f.index, f.stamp_ns, measurer.mounting.to_weld(f.image), m,
                                run_measured,
                                values.estimate.get(f.stamp_ns, math.nan), truth))
    if not frames:
        raise GapTrackingError(f"{image_bag}: no frames in [{lo}, {hi}]")
    if not known:
        raise GapTrackingError(f"{run_bag} has no value for any frame of {image_bag}: "
                               "not the run of these images")
    return frames, differ


def composed(frames: list[ViewFrame], camera: CameraGeometry, scale: int = 2
             ) -> Iterator[np.ndarray]:
    """Each frame annotated, its strip chart under it."""
    chart = StripChart(frames, weld_geometry(camera).width_px * scale)
    for k, f in enumerate(frames):
        yield np.vstack([annotate(f, camera, scale), chart.draw(k)])


def write_video(frames: list[ViewFrame], camera: CameraGeometry, out: Path, fps: float,
                progress: bool = True) -> int:
    """MP4 (``out`` ending in .mp4) or a PNG sequence (``out`` a folder); frames written."""
    from tqdm import tqdm
    images = composed(frames, camera)
    bar = tqdm(images, total=len(frames), unit="frame", desc="view", disable=not progress)
    if out.suffix.lower() == ".mp4":
        writer = None
        for n, img in enumerate(bar):
            if writer is None:
                writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                         (img.shape[1], img.shape[0]))
                if not writer.isOpened():
                    raise GapTrackingError(f"{out}: OpenCV cannot write MP4 here; give a "
                                           "folder for a PNG sequence")
            writer.write(img)
        assert writer is not None
        writer.release()
        return n + 1
    if out.suffix:
        raise GapTrackingError(f"--out {out}: a .mp4 file or a folder (PNG sequence)")
    out.mkdir(parents=True, exist_ok=False)
    n = 0
    for n, img in enumerate(bar, 1):
        cv2.imwrite(str(out / f"frame_{frames[n - 1].index + 1:05d}.png"), img)
    return n


def sheet_choice(frames: list[ViewFrame], tiles: int = SHEET_TILES) -> list[int]:
    """Indices into ``frames``: the worst estimate errors, invalid frames, then evenly
    spaced ones, at most ``tiles``, in frame order."""
    err = np.array([abs(f.estimate_mm - f.truth_mm) for f in frames])
    chosen: list[int] = []
    if np.isfinite(err).any():
        order = np.argsort(np.where(np.isfinite(err), -err, np.inf))
        chosen += [int(i) for i in order[:tiles // 3] if np.isfinite(err[i])]
    invalid = [i for i, f in enumerate(frames) if not f.measurement.valid]
    if invalid:
        picks = np.linspace(0, len(invalid) - 1, min(tiles // 3, len(invalid))).round()
        chosen += [invalid[int(p)] for p in picks]
    rest = tiles - len(set(chosen))
    chosen += [int(i) for i in np.linspace(0, len(frames) - 1, max(rest, 0)).round()]
    return sorted(set(chosen))[:tiles]


def write_sheet(frames: list[ViewFrame], camera: CameraGeometry, out: Path,
                columns: int = 4, title: str = "") -> list[int]:
    """A contact sheet PNG of ``sheet_choice`` frames; the frame numbers shown (1-based)."""
    picks = sheet_choice(frames)
    tiles = []
    for i in picks:
        f = frames[i]
        err = f.estimate_mm - f.truth_mm
        caption = f"estimate error {err:+.3f} mm" if math.isfinite(err) else \
            f"estimate {f.estimate_mm:+.3f} mm" if math.isfinite(f.estimate_mm) else "no estimate"
        tile = annotate(f, camera, scale=1, caption=caption)
        tiles.append(cv2.copyMakeBorder(tile, 2, 2, 2, 2, cv2.BORDER_CONSTANT, value=(0, 0, 0)))
    blank = np.zeros_like(tiles[0])
    while len(tiles) % columns:
        tiles.append(blank)
    rows = [np.hstack(tiles[r:r + columns]) for r in range(0, len(tiles), columns)]
    sheet = np.vstack(rows)
    if title:
        band = np.full((28, sheet.shape[1], 3), 24, np.uint8)
        cv2.putText(band, title, (8, 19), FONT, 0.55, TEXT, 1, cv2.LINE_AA)
        sheet = np.vstack([band, sheet])
    if not cv2.imwrite(str(out), sheet):
        raise GapTrackingError(f"{out}: cannot write the contact sheet (a .png path?)")
    return [frames[i].index + 1 for i in picks]
