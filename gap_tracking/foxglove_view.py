"""What the tracker sees, in Foxglove's own schemas: the image, its overlays, the deviations.

One frame becomes three messages (``foxglove-sdk``):

* ``/gap_tracking/view/image`` (foxglove.RawImage, mono8 or mono16);
* ``/gap_tracking/view/annotations`` (foxglove.ImageAnnotations): the P1 row,
  the ridge peak found on it, the keyhole's front point, the measured,
  estimated and true gap columns, the validity reason; the colours of
  ``gap-tracking view``;
* ``/gap_tracking/view/deviation`` (JSON): measured, estimate, truth and
  error in mm, for a Plot panel.

The same builder feeds the live view (a WebSocket server, ``nodes.live_view``)
and the Foxglove MCAP that ``gap-tracking view --mcap`` writes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from gap_tracking import view
from gap_tracking.camera.mounting import weld_geometry
from gap_tracking.config import CameraGeometry
from gap_tracking.measurement.robust import Measurement

IMAGE_TOPIC = "/gap_tracking/view/image"
ANNOTATIONS_TOPIC = "/gap_tracking/view/annotations"
DEVIATION_TOPIC = "/gap_tracking/view/deviation"
DEVIATION_SCHEMA = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in (
        "measured_mm", "estimate_mm", "truth_mm", "error_mm")} | {
        "valid": {"type": "boolean"}, "reason": {"type": "string"},
        "frame": {"type": "integer"}},
}


def _rgba(bgr: tuple[int, int, int], a: float = 1.0) -> Any:
    from foxglove.messages import Color
    b, g, r = bgr
    return Color(r=r / 255, g=g / 255, b=b / 255, a=a)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


class FrameMessages:
    """Builds one frame's Foxglove messages for a camera geometry; the frames and the
    pixels drawn on them are the weld frame's (the weld advancing down)."""

    def __init__(self, camera: CameraGeometry, frame_id: str | None = None) -> None:
        self.camera = weld_geometry(camera)
        self.frame_id = frame_id or camera.frame_id
        self.colours = {"p1": view.P1_ROW, "ridge": view.RIDGE, "front": view.FRONT,
                        "measured": view.MEASURED, "estimate": view.ESTIMATE,
                        "truth": view.TRUTH, "text": view.TEXT}

    def image(self, stamp_ns: int, frame: np.ndarray) -> Any:
        """foxglove.RawImage of an (H, W) uint8 / uint16 frame."""
        from foxglove.messages import RawImage, Timestamp
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        mono16 = frame.dtype == np.uint16
        return RawImage(timestamp=Timestamp(sec=sec, nsec=nsec), frame_id=self.frame_id,
                        width=frame.shape[1], height=frame.shape[0],
                        encoding="mono16" if mono16 else "mono8",
                        step=frame.shape[1] * (2 if mono16 else 1),
                        data=np.ascontiguousarray(frame).tobytes())

    def annotations(self, stamp_ns: int, m: Measurement, measured_mm: float,
                    estimate_mm: float, truth_mm: float) -> Any:
        """foxglove.ImageAnnotations of what the measurement found (pixel coordinates)."""
        from foxglove.messages import (CircleAnnotation, ImageAnnotations, Point2,
                                       PointsAnnotation, PointsAnnotationType, TextAnnotation,
                                       Timestamp)
        cam, c = self.camera, self.colours
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        ts = Timestamp(sec=sec, nsec=nsec)
        p1_y = cam.p1_row_px + 0.5
        points = [PointsAnnotation(timestamp=ts, type=PointsAnnotationType.LineList,
                                   points=[Point2(x=0.0, y=p1_y),
                                           Point2(x=float(cam.width_px), y=p1_y)],
                                   outline_color=_rgba(c["p1"]), thickness=1.0)]
        top, bottom = cam.beam_row_px + 4.0, cam.p1_row_px - 4.0
        third = (bottom - top) / 3
        for k, (value, key) in enumerate(((measured_mm, "measured"), (estimate_mm, "estimate"),
                                          (truth_mm, "truth"))):
            if math.isfinite(value):
                x = cam.deviation_to_col(value) + 0.5
                points.append(PointsAnnotation(
                    timestamp=ts, type=PointsAnnotationType.LineList,
                    points=[Point2(x=x, y=top + k * third), Point2(x=x, y=top + (k + 1) * third)],
                    outline_color=_rgba(c[key]), thickness=2.0))
        circles = []
        if math.isfinite(m.p1_col_px):
            circles.append(CircleAnnotation(
                timestamp=ts, position=Point2(x=m.p1_col_px + 0.5, y=p1_y), diameter=6.0,
                thickness=2.0, outline_color=_rgba(c["ridge"] if math.isfinite(m.p1_mm)
                                                   else (170, 170, 170)),
                fill_color=_rgba((0, 0, 0), 0.0)))
        if math.isfinite(m.front_col_px):
            circles.append(CircleAnnotation(
                timestamp=ts, position=Point2(x=m.front_col_px + 0.5, y=m.front_row_px + 0.5),
                diameter=4.0, thickness=2.0, outline_color=_rgba(c["front"]),
                fill_color=_rgba(c["front"])))
        text = "valid" if m.valid else f"invalid: {m.reason}"
        texts = [TextAnnotation(timestamp=ts, position=Point2(x=4.0, y=14.0), text=text,
                                font_size=12.0, text_color=_rgba(c["text"]),
                                background_color=_rgba((0, 0, 0), 0.5))]
        return ImageAnnotations(circles=circles, points=points, texts=texts)

    @staticmethod
    def deviation(index: int, m: Measurement, measured_mm: float, estimate_mm: float,
                  truth_mm: float) -> dict[str, Any]:
        """The JSON sample of one frame's deviations (mm; absent where unknown)."""
        sample: dict[str, Any] = {"frame": index + 1, "valid": m.valid, "reason": m.reason}
        for key, v in (("measured_mm", measured_mm), ("estimate_mm", estimate_mm),
                       ("truth_mm", truth_mm), ("error_mm", estimate_mm - truth_mm)):
            if _finite(v) is not None:
                sample[key] = v
        return sample


class FoxgloveChannels:
    """The three channels on a foxglove-sdk context (a WebSocket server's or an MCAP's)."""

    def __init__(self, context: Any = None) -> None:
        import foxglove
        from foxglove.channels import ImageAnnotationsChannel, RawImageChannel
        kw = {"context": context} if context is not None else {}
        self.image = RawImageChannel(IMAGE_TOPIC, **kw)
        self.annotations = ImageAnnotationsChannel(ANNOTATIONS_TOPIC, **kw)
        schema = foxglove.Schema(name="gap_tracking.Deviation", encoding="jsonschema",
                                 data=json.dumps(DEVIATION_SCHEMA).encode())
        self.deviation = foxglove.Channel(DEVIATION_TOPIC, schema=schema,
                                          message_encoding="json", **kw)

    def log(self, build: FrameMessages, f: view.ViewFrame,
            log_time_ns: int | None = None) -> None:
        """Log one frame: its image, the overlays and the deviations."""
        t = {"log_time": log_time_ns} if log_time_ns is not None else {}
        m = f.measurement
        self.image.log(build.image(f.stamp_ns, f.image), **t)
        self.annotations.log(build.annotations(f.stamp_ns, m, f.measured_mm, f.estimate_mm,
                                               f.truth_mm), **t)
        self.deviation.log(build.deviation(f.index, m, f.measured_mm, f.estimate_mm,
                                           f.truth_mm), **t)


def write_foxglove_mcap(frames: list[view.ViewFrame], camera: CameraGeometry,
                        out: Path) -> int:
    """An MCAP the Foxglove app opens with the overlays (``foxglove_view``): each frame's
    image, annotations and deviations, logged at the frame's stamp; messages written."""
    import foxglove
    from foxglove.mcap import MCAPWriteOptions
    context = foxglove.Context()
    # Uncompressed chunks: any MCAP reader opens it without a zstd codec (the frames'
    # sensor noise barely compresses anyway).
    writer = foxglove.open_mcap(str(out), context=context,
                                writer_options=MCAPWriteOptions(compression=None))
    try:
        channels, build = FoxgloveChannels(context), FrameMessages(camera)
        for f in frames:
            channels.log(build, f, log_time_ns=f.stamp_ns)
    finally:
        writer.close()
    return 3 * len(frames)
