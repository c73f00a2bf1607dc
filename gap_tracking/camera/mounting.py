"""How a camera is mounted: its delivered image against the weld frame the cores work in.

The weld frame is the image turned so that the weld advances toward larger row
index, columns across the seam (the deviation positive toward larger column).
A camera delivers its image turned by a multiple of 90 degrees from it
(``CameraGeometry.advance``: where the weld advances in the delivered image)
and, behind a mirror, mirrored across the weld's axis (``mirror``).

``Mounting.to_weld`` turns a delivered frame into the weld frame and
``from_weld`` back; both return numpy views (no copy), and the identity for an
upright camera. ``weld_geometry`` is the camera's geometry in the weld frame
(sizes swapped for a quarter turn, the beam pixel moved), which the renderer,
the measurements and the view use.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gap_tracking.config import CameraGeometry

# np.rot90's k that turns a delivered image into the weld frame (counter-clockwise
# quarter turns): the weld advancing toward larger columns (right) turns clockwise.
_QUARTER_TURNS = {"down": 0, "left": 1, "up": 2, "right": 3}


def _turned_back(turns: int, h: int, w: int, row: float, col: float) -> tuple[float, float]:
    """The delivered (H = ``h``, W = ``w``) pixel of a pixel of the image turned by
    ``turns`` counter-clockwise quarter turns (before any mirror)."""
    return {0: (row, col), 1: (col, w - 1 - row), 2: (h - 1 - row, w - 1 - col),
            3: (h - 1 - col, row)}[turns]


class Mounting:
    """The map between a camera's delivered image and the weld frame."""

    def __init__(self, camera: CameraGeometry) -> None:
        self.camera = camera
        self.turns = _QUARTER_TURNS[camera.advance]
        self.mirror = camera.mirror
        self.identity = camera.upright
        row, col = self.pixel_to_weld(camera.beam_row_px, camera.beam_col_px)
        height, width = self.weld_shape
        self.weld_geometry = dataclasses.replace(
            camera, width_px=width, height_px=height, beam_row_px=int(row),
            beam_col_px=int(col), advance="down", mirror=False)
        """The camera's geometry in the weld frame (advance down, no mirror)."""

    @property
    def weld_shape(self) -> tuple[int, int]:
        """(rows, columns) of the weld frame."""
        h, w = self.camera.height_px, self.camera.width_px
        return (w, h) if self.turns % 2 else (h, w)

    def to_weld(self, frame: np.ndarray) -> np.ndarray:
        """The weld frame of a delivered (H, W[, C]) frame: a view, no copy."""
        if self.identity:
            return frame
        out = np.rot90(frame, self.turns) if self.turns else frame
        return out[:, ::-1] if self.mirror else out

    def from_weld(self, frame: np.ndarray) -> np.ndarray:
        """The delivered frame of a weld-frame (H', W'[, C]) frame: a view, no copy."""
        if self.identity:
            return frame
        out = frame[:, ::-1] if self.mirror else frame
        return np.rot90(out, -self.turns) if self.turns else out

    def pixel_to_weld(self, row: float, col: float) -> tuple[float, float]:
        """A delivered pixel's (row, column) in the weld frame (fractions kept)."""
        h, w = self.camera.height_px, self.camera.width_px
        r, c = {0: (row, col), 1: (w - 1 - col, row), 2: (h - 1 - row, w - 1 - col),
                3: (col, h - 1 - row)}[self.turns]
        if self.mirror:
            c = self.weld_shape[1] - 1 - c
        return r, c

    def pixel_from_weld(self, row: float, col: float) -> tuple[float, float]:
        """A weld-frame pixel's (row, column) in the delivered image (fractions kept)."""
        if self.mirror:
            col = self.weld_shape[1] - 1 - col
        return _turned_back(self.turns, self.camera.height_px, self.camera.width_px, row, col)


def weld_geometry(camera: CameraGeometry) -> CameraGeometry:
    """``camera``'s geometry in the weld frame (itself for an upright camera)."""
    return camera if camera.upright else Mounting(camera).weld_geometry


def mounted(weld: CameraGeometry, advance: str, mirror: bool = False,
            channel: str | None = None) -> CameraGeometry:
    """The camera block of a camera that delivers the weld frame ``weld`` turned to
    ``advance`` (and mirrored): the sizes and the beam pixel as that camera delivers
    them (``weld_geometry`` of the result is ``weld``). ``channel``: the colour that
    carries the NIR (None: ``weld``'s)."""
    if not weld.upright:
        raise ValueError(f"weld must be a weld-frame geometry (advance down, no mirror), "
                         f"got advance {weld.advance}, mirror {weld.mirror}")
    turns = _QUARTER_TURNS[advance]
    h, w = (weld.width_px, weld.height_px) if turns % 2 else (weld.height_px, weld.width_px)
    row, col = float(weld.beam_row_px), float(weld.beam_col_px)
    if mirror:
        col = weld.width_px - 1 - col
    row, col = _turned_back(turns, h, w, row, col)
    return dataclasses.replace(weld, width_px=w, height_px=h, beam_row_px=int(row),
                               beam_col_px=int(col), advance=advance, mirror=mirror,
                               channel=weld.channel if channel is None else channel)
