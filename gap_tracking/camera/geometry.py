"""The camera as it delivers its images: size, rate, calibration, mounting, the beam
pixel, which colour carries the signal; one section of the config (under ``/**``: every
node reads it)."""

from __future__ import annotations

from dataclasses import dataclass

from gap_tracking.errors import ConfigError
from gap_tracking.section import Section, param

ADVANCES = ("down", "up", "right", "left")
CHANNELS = ("gray", "red", "green", "blue", "max")


@dataclass(frozen=True)
class CameraGeometry(Section):
    """Image geometry, mounting and calibration of the camera, as it delivers its images.

    The weld frame is the image turned so that the weld advances toward larger row
    index, with columns across the seam: every core (renderer, measurement,
    view) works in it (``gap_tracking.camera.mounting``). ``advance`` says in which
    direction of the delivered image the weld advances (``down``: toward larger
    rows, the weld frame itself; ``up``: the image turned by 180 degrees; ``right`` /
    ``left``: toward larger / smaller columns, turned by 90 degrees), ``mirror``
    that the image is mirrored across the weld's axis (a mirror in the optical path,
    a flipped readout; for ``down`` / ``up``: its columns flipped). The beam pixel
    (beam_row_px, beam_col_px) is the keyhole's pixel in the delivered image.

    The deviation d = gap - beam is positive toward larger column of the weld frame,
    whatever the mounting: seen from above, through no mirror, with the weld
    advancing away from the viewer, + lies to the left.
    """

    width_px: int = param(320, 32, 4096, "image width (columns) as delivered")
    height_px: int = param(256, 32, 4096, "image height (rows) as delivered")
    frame_rate_hz: float = param(1000.0, 1.0, 100000.0, "camera frame rate")
    mm_per_px: float = param(0.0088, 1e-4, 1.0, "calibration C_cal (paper: 0.88 mm / 100 px)")
    beam_row_px: int = param(200, 0, 4095, "row of the beam (keyhole centre), as delivered")
    beam_col_px: int = param(160, 0, 4095, "column of the beam, as delivered (L_center "
                             "in the default mounting)")
    advance: str = param("down", doc="direction in the delivered image in which the weld "
                         "advances: down (toward larger rows), up, right (toward larger "
                         "columns), left", choices=ADVANCES)
    mirror: bool = param(False, doc="the image is mirrored across the weld's axis (down / "
                         "up: its columns flipped)")
    p1_ahead_px: int = param(45, 1, 4095, "how far ahead of the keyhole, along the "
                             "advance, the P1 gray-value profile is taken (pixels)")
    channel: str = param("gray", doc="which colour of an rgb8 / bgr8 image is the NIR "
                         "signal: gray (the luma), red, green, blue, max (of the three)",
                         choices=CHANNELS)
    frame_id: str = param("ir_camera_optical_frame", doc="header.frame_id of the images")
    hardware_id: str = param("ir_camera", doc="the camera's device name: the hardware_id of "
                             "the /diagnostics about its frames")
    bit_depth: int = param(0, 0, 16, "bits the camera fills in a 16-bit frame (10, 12: the low "
                           "bits of mono16); 0: the encoding's own, 8 or 16")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.bit_depth and self.bit_depth < 8:
            raise ConfigError(f"CameraGeometry.bit_depth must be 0 (the encoding's) or 8-16, "
                              f"got {self.bit_depth}")
        for name, limit in (("beam_row_px", self.height_px), ("beam_col_px", self.width_px)):
            if getattr(self, name) >= limit:
                raise ConfigError(f"CameraGeometry.{name} = {getattr(self, name)} lies outside "
                                  f"the {self.height_px}x{self.width_px} frame")
        room = {"down": self.height_px - 1 - self.beam_row_px, "up": self.beam_row_px,
                "right": self.width_px - 1 - self.beam_col_px,
                "left": self.beam_col_px}[self.advance]
        if self.p1_ahead_px > room:
            raise ConfigError(f"CameraGeometry.p1_ahead_px = {self.p1_ahead_px}: the P1 row "
                              f"lies outside the frame ({room} px ahead of the beam "
                              f"(advance {self.advance}) are in it)")

    @property
    def upright(self) -> bool:
        """True when the delivered image is the weld frame (advance down, no mirror)."""
        return self.advance == "down" and not self.mirror

    @property
    def p1_row_px(self) -> int:
        """Row of the P1 profile; only in the weld frame (``mounting.weld_geometry``)."""
        if self.advance != "down":
            raise ConfigError(f"p1_row_px is a row of the weld frame; this camera's weld "
                              f"advances {self.advance} (use mounting.weld_geometry)")
        return self.beam_row_px + self.p1_ahead_px

    @property
    def period_s(self) -> float:
        """Nominal time between frames."""
        return 1.0 / self.frame_rate_hz

    def col_to_deviation_mm(self, col_px: float) -> float:
        """Eq. 10: deviation D = C_cal * (P - L_center), positive toward larger column
        (of the weld frame, when this geometry is one)."""
        return self.mm_per_px * (col_px - self.beam_col_px)

    def deviation_to_col(self, deviation_mm: float) -> float:
        """Inverse of Eq. 10: the column (may be fractional) of a deviation."""
        return self.beam_col_px + deviation_mm / self.mm_per_px
