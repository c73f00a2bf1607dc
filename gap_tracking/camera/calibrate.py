"""A new camera's block from the first seconds of a weld, and a config checked against a bag.

``propose`` reads the first frames of a bag of a camera nobody has set up and
finds what the ``camera:`` block needs:

* image size and encoding (the first image), frame rate (the median time
  between header stamps), bit depth (mono16: the bits the largest values
  fill), the colour channel that carries the NIR (rgb8 / bgr8: the one that
  saturates on the keyhole);
* the keyhole's pixel: the centroid of the pixels saturated in nearly every
  frame (the keyhole rides with the head; spatter and the fluctuating front
  do not stay);
* the direction of advance, from the pool's shape: the trail lies behind, so
  the glow's centroid (the keyhole left out) lies behind the beam;
* P1 at the paper's distance ahead of the keyhole (0.40 mm);
* the measurement's levels: ``keyhole_level`` below what the keyhole reaches
  when it does not saturate, ``ridge_width_mm`` from the widths the
  measurement sees with the block.

What an image cannot tell: the calibration (mm per pixel, ``--mm-per-px``)
and whether the image is mirrored (the pool is symmetric across the weld's
axis; the deviation's sign says it: move the head by a known offset).

``check`` measures the first frames with a config and says whether it fits:
the valid fraction, the frames with a keyhole at the beam, the ridge's SNR.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from gap_tracking import topics, wire
from gap_tracking.camera.replay import open_image_bag
from gap_tracking.config import CameraGeometry, Config, MeasurementParams
from gap_tracking.errors import BagError
from gap_tracking.measurement.frames import colour_to_mono, full_scale, image_pixels
from gap_tracking.measurement.robust import KEYHOLE_CORE_PX, GapMeasurer

PAPER_P1_AHEAD_MM = 0.40  # the paper's P1 row lies 0.40 mm (45 px of 0.0088 mm) ahead
SATURATED = 0.98  # of full scale: a keyhole pixel (the measurement's keyhole_level)
RELATIVE_LEVEL_RANGE = (0.5, 0.95)  # keyhole_level of a keyhole that does not saturate
CORE_SHARE = 0.9  # a pixel saturated in this share of the frames is the keyhole's core
# A frame fits a config when this share of frames is valid and has a keyhole at the beam.
FITS_SHARE = 0.9
# A proposed ridge width within this share of the config's is the config's.
WIDTH_KEEP_SHARE = 0.15
_COLOURS = ("red", "green", "blue")


@dataclass(frozen=True)
class Frames:
    """The first frames of a bag: stamps (ns), pixels (N, H, W[, 3]) and their encoding."""

    stamps_ns: np.ndarray
    pixels: np.ndarray
    encoding: str


def read_frames(bag: str | Path, max_frames: int) -> Frames:
    """The first ``max_frames`` images of ``bag`` as delivered. BagError for a bag with
    fewer than 16 images or images of changing size or encoding."""
    stamps, pixels = [], []
    encoding = None
    with open_image_bag(bag) as reader:
        for m in reader.messages([topics.IMAGE]):
            image = wire.read_image(m.raw)
            if encoding is None:
                encoding = image.encoding
            frame = image_pixels(image)
            if image.encoding != encoding or (pixels and frame.shape != pixels[0].shape):
                raise BagError(f"{bag}: image {len(pixels)} is {image.encoding} "
                               f"{'x'.join(map(str, frame.shape))}, the first "
                               f"{encoding} {'x'.join(map(str, pixels[0].shape))}")
            stamps.append(image.stamp_ns)
            pixels.append(frame.copy())
            if len(pixels) >= max_frames:
                break
    if len(pixels) < 16:
        raise BagError(f"{bag}: {len(pixels)} images; calibrating needs 16 at least")
    return Frames(np.array(stamps, dtype=np.int64), np.stack(pixels), str(encoding))


@dataclass
class Proposal:
    """The camera block (and measurement levels) found, with what was found how surely."""

    camera: CameraGeometry
    measurement: dict[str, Any] = field(default_factory=dict)
    findings: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def overlay(self) -> dict[str, Any]:
        """The parameter overlay that ``--config`` takes."""
        cam = {f.name: getattr(self.camera, f.name) for f in dataclasses.fields(self.camera)}
        doc: dict[str, Any] = {"/**": {"ros__parameters": {"camera": cam}}}
        if self.measurement:
            doc["/**/gap_measurement"] = {"ros__parameters": {"measurement": self.measurement}}
        return doc


def _frame_rate_hz(stamps_ns: np.ndarray) -> float:
    dt = np.diff(stamps_ns)
    dt = dt[dt > 0]
    if not dt.size:
        raise BagError("the images' stamps never advance: no frame rate")
    return round(1e9 / float(np.median(dt)), 1)


def _bit_depth(frames: Frames) -> tuple[int, str]:
    """The camera's bits in mono16 (0: the encoding's own) and how it was found."""
    if frames.pixels.dtype != np.uint16:
        return 0, f"{frames.encoding}: 8 bits"
    top = int(np.percentile(frames.pixels.reshape(len(frames.pixels), -1).max(axis=1), 99))
    bits = max(8, int(math.ceil(math.log2(top + 1))))
    if bits >= 16:
        return 0, f"mono16 filled to {top}: 16 bits"
    return bits, f"mono16 values up to {top} (99 % of frames): {bits} bits"


def _channel(frames: Frames) -> tuple[str, str]:
    """The colour that carries the NIR: the one that saturates on the keyhole most."""
    if frames.pixels.ndim != 4:
        return "gray", ""
    index = {"rgb8": (0, 1, 2), "bgr8": (2, 1, 0)}[frames.encoding]
    saturated = [int((frames.pixels[..., i] >= SATURATED * 255).sum()) for i in index]
    order = np.argsort(saturated)[::-1]
    best, second = int(order[0]), int(order[1])
    if saturated[best] == 0:
        top = [float(np.percentile(frames.pixels[..., i], 99.9)) for i in index]
        best = int(np.argmax(top))
        return _COLOURS[best], f"{frames.encoding}: no colour saturates; {_COLOURS[best]} " \
            f"is the brightest"
    if saturated[second] > 0.8 * saturated[best]:
        return "max", f"{frames.encoding}: {_COLOURS[best]} and {_COLOURS[second]} " \
            f"saturate alike: the brightest of the three"
    return _COLOURS[best], f"{frames.encoding}: {_COLOURS[best]} saturates on the keyhole " \
        f"({saturated[best]} pixels, {_COLOURS[second]} {saturated[second]})"


def _keyhole(mono: np.ndarray, full: float) -> tuple[int, int, float, float]:
    """The keyhole's pixel (row, column), the share of frames in which it is saturated, and
    the level (x full scale) taken as saturated."""
    # The keyhole rides with the head, spatter and noise do not stay: the brightest of
    # the per-pixel medians over the frames is the keyhole's level.
    top = float(np.median(mono, axis=0).max())
    level = SATURATED
    if top < SATURATED * full:  # the keyhole does not saturate: take most of its top
        level = 0.85 * top / full
    hot = mono >= level * full
    share = hot.mean(axis=0)
    core = (share >= CORE_SHARE).astype(np.uint8)
    if not core.any():
        core = (share >= 0.5).astype(np.uint8)
    if not core.any():
        raise BagError("no pixel is bright in half the frames: no keyhole found "
                       "(is the beam in the image, the camera exposed for it?)")
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(core, connectivity=8)
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    col, row = centroids[biggest]
    r, c = int(round(row)), int(round(col))
    return r, c, float(share[r, c]), level


def _relative_keyhole_level(mono: np.ndarray, row: int, col: int) -> float:
    """keyhole_level for a keyhole that does not saturate: the measurement takes it as a
    fraction of the keyhole core's level (the median of the 5 x 5 pixels at the beam
    pixel); 4 of the core's noise (MAD) below it, so that noise leaves no holes."""
    k = KEYHOLE_CORE_PX
    core = mono[:, max(row - k, 0):row + k + 1, max(col - k, 0):col + k + 1]
    core = core.reshape(len(mono), -1).astype(np.float64)
    level = np.median(core, axis=1)
    noise = 1.4826 * np.median(np.abs(core - level[:, None]), axis=1)
    ok = level > 0
    rel = float(np.median(noise[ok] / level[ok])) if ok.any() else 0.0
    return float(np.clip(1.0 - 4.0 * rel, *RELATIVE_LEVEL_RANGE))


def _advance(mean: np.ndarray, hot: np.ndarray, row: int, col: int) -> tuple[str, float]:
    """Where the weld advances: away from the glow's centroid (the trail lies behind),
    and how far the centroid's offset along that axis stands over the other axis's."""
    glow = np.where(hot, 0.0, np.maximum(mean - np.median(mean), 0.0))
    rows, cols = np.indices(mean.shape)
    total = float(glow.sum())
    if total <= 0.0:
        raise BagError("the mean image shows no glow around the keyhole: no direction")
    dr = float((glow * (rows - row)).sum()) / total
    dc = float((glow * (cols - col)).sum()) / total
    if abs(dr) >= abs(dc):
        return ("up" if dr > 0 else "down"), abs(dr) / max(abs(dc), 1e-9)
    return ("left" if dc > 0 else "right"), abs(dc) / max(abs(dr), 1e-9)


def propose(bag: str | Path, base: Config, mm_per_px: float | None = None,
            max_frames: int = 1000) -> Proposal:
    """The camera block of the camera that recorded ``bag`` (module doc); ``base``: the
    config whose other fields it keeps."""
    frames = read_frames(bag, max_frames)
    n, h, w = frames.pixels.shape[:3]
    findings = [f"{n} frames of {w}x{h} {frames.encoding} (width x height)"]
    rate = _frame_rate_hz(frames.stamps_ns)
    findings.append(f"frame rate {rate:g} Hz (the stamps' median step)")
    bits, how = _bit_depth(frames)
    findings.append(f"bit depth {bits or 'of the encoding'}: {how}")
    channel, how = _channel(frames)
    if how:
        findings.append(f"channel {channel}: {how}")
    mono = np.stack([colour_to_mono(p, frames.encoding, channel) for p in frames.pixels]) \
        if frames.pixels.ndim == 4 else frames.pixels
    full = full_scale(mono.dtype, bits)
    row, col, share, level = _keyhole(mono, full)
    findings.append(f"keyhole at row {row}, column {col}: at its level there in {share:.0%} of "
                    f"the frames")
    mean = mono.astype(np.float32).mean(axis=0)
    advance, sure = _advance(mean, (mono >= level * full).mean(axis=0) > 0.1, row, col)
    findings.append(f"advance {advance}: the pool's glow lies behind the keyhole, "
                    f"{sure:.1f}x more along that axis than across it")
    warnings = []
    if sure < 2.0:
        warnings.append(f"the direction of advance is unsure ({sure:.1f}x): check it in the "
                        f"image (the long dim trail lies behind)")
    mm = mm_per_px if mm_per_px is not None else base.camera.mm_per_px
    if mm_per_px is None:
        warnings.append(f"mm_per_px {mm:g} is the config's, not yours: give --mm-per-px")
    warnings.append("mirror cannot be seen in the image: move the head by a known offset "
                    "and check the deviation's sign (+ toward the weld frame's larger "
                    "columns)")
    camera = dataclasses.replace(
        base.camera, width_px=w, height_px=h, frame_rate_hz=rate, mm_per_px=mm,
        beam_row_px=row, beam_col_px=col, advance=advance, mirror=False, channel=channel,
        bit_depth=bits, p1_ahead_px=1)
    room = {"down": h - 1 - row, "up": row, "right": w - 1 - col, "left": col}[advance]
    ahead = int(round(PAPER_P1_AHEAD_MM / mm))
    limit = room - base.measurement.band_half_rows
    if ahead > limit:
        warnings.append(f"P1 {ahead} px ahead (0.40 mm) lies beyond the image: "
                        f"{limit} px taken")
        ahead = limit
    camera = dataclasses.replace(camera, p1_ahead_px=max(ahead, 1))
    findings.append(f"P1 {camera.p1_ahead_px} px ({camera.p1_ahead_px * mm:.2f} mm) ahead "
                    f"of the keyhole")
    measurement = _measurement(mono, camera, base.measurement, level, findings, warnings)
    return Proposal(camera, measurement, findings, warnings)


def _measurement(mono: np.ndarray, camera: CameraGeometry, base: MeasurementParams,
                 level: float, findings: list[str], warnings: list[str]) -> dict[str, Any]:
    """The measurement settings the camera needs beyond ``base`` (what was found, said in
    ``findings`` and ``warnings``): a keyhole level of its core's where the keyhole does
    not saturate (``level``: its top, of full scale), the ridge's width where it differs."""
    measurement: dict[str, Any] = {}
    if level != SATURATED:
        relative = _relative_keyhole_level(mono, camera.beam_row_px, camera.beam_col_px)
        measurement["keyhole_level"] = round(relative, 3)
        findings.append(f"keyhole_level {relative:.3f}: the keyhole does not saturate (its "
                        f"top {level:.2f} of full scale); the level is of its core's")
    params = dataclasses.replace(base, **measurement)
    width = _ridge_width_mm(mono, camera, params)
    if math.isfinite(width):
        findings.append(f"the ridge reads {width:.3f} mm wide (median)")
        if abs(width - params.ridge_width_mm) > WIDTH_KEEP_SHARE * params.ridge_width_mm:
            measurement["ridge_width_mm"] = round(width, 3)
    else:
        warnings.append("no ridge found ahead of the keyhole: ridge_width_mm kept")
    return measurement


def _ridge_width_mm(mono: np.ndarray, camera: CameraGeometry,
                    params: MeasurementParams) -> float:
    """The median width the measurement sees (its width checks off), NaN if none."""
    loose = dataclasses.replace(params, max_ridge_width_ratio=100.0, min_ridge_width_ratio=0.0)
    measurer = GapMeasurer(camera, loose)
    widths = [m.width_mm for m in (measurer.measure(f) for f in mono)
              if math.isfinite(m.p1_mm) and math.isfinite(m.width_mm)]
    return float(np.median(widths)) if len(widths) >= 0.2 * len(mono) else math.nan


@dataclass(frozen=True)
class Check:
    """How a config fits a bag's first frames."""

    frames: int
    valid_fraction: float
    keyhole_fraction: float
    ridge_snr_median: float
    reasons: list[tuple[str, int]]

    @property
    def fits(self) -> bool:
        """Enough frames valid, with a keyhole at the beam."""
        return self.valid_fraction >= FITS_SHARE and self.keyhole_fraction >= FITS_SHARE


def check(bag: str | Path, config: Config, max_frames: int = 1000) -> Check:
    """Measure the bag's first frames with ``config`` (module doc)."""
    from collections import Counter

    from gap_tracking.measurement.frames import image_to_array
    measurer = GapMeasurer(config.camera, config.measurement)
    found = []
    with open_image_bag(bag) as reader:
        for m in reader.messages([topics.IMAGE]):
            found.append(measurer.measure(image_to_array(wire.read_image(m.raw),
                                                         config.camera)))
            if len(found) >= max_frames:
                break
    if not found:
        raise BagError(f"{bag}: no images")
    keyhole = np.mean([m.keyhole_area_px >= config.measurement.keyhole_min_px for m in found])
    snr = [m.p1_snr for m in found if math.isfinite(m.p1_snr)]
    reasons = Counter(m.reason for m in found if m.reason).most_common(3)
    return Check(len(found), float(np.mean([m.valid for m in found])), float(keyhole),
                 float(np.median(snr)) if snr else math.nan, reasons)
