"""live_view: the running graph in the Foxglove app, over the Foxglove WebSocket protocol.

Takes, when it serves, the newest camera image and the newest measurements,
estimates and ground truth (BEST_EFFORT, shallow, on a helper node that no
executor spins: it never holds the graph back, and what it does not show
costs no callback), and
``rate_hz`` times a second (30) serves the newest frame, measured again by
the same core and config as ``gap_measurement`` (so the overlay is that
node's result), with its overlays and deviations (``foxglove_view``) on a
foxglove-sdk WebSocket server at ``host``:``port`` (127.0.0.1:8765). In the
Foxglove app: Open connection -> Foxglove WebSocket -> ws://HOST:PORT; an
Image panel on /gap_tracking/view/image with /gap_tracking/view/annotations,
a Plot panel on /gap_tracking/view/deviation.measured_mm, .estimate_mm, ...
With ``mcap`` it also writes what it serves to a Foxglove MCAP (the overlays
of a recorded run at 30 frames a second, beside the recorder's ROS 2 bag).

It runs in a process of its own at nice 19; the critical path pays one more
reader of each topic (docs/views.md measures it).
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.context import Context
from rclpy.node import Node

from gap_tracking import topics, wire
from gap_tracking.config import CameraGeometry, MeasurementParams
from gap_tracking.errors import GapTrackingError
from gap_tracking.foxglove_view import FoxgloveChannels, FrameMessages
from gap_tracking.measurement.frames import image_to_array
from gap_tracking.measurement.robust import GapMeasurer
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_read_only, declare_section
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.common.readiness import Readiness
from gap_tracking.nodes.frame_tap import FrameTap
from gap_tracking.view import ViewFrame


class LiveViewNode(GapTrackingNode, Node):
    """Serves the newest frame, its overlays and the deviations to Foxglove."""

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__("live_view", context=context)
        import foxglove
        self.camera = declare_section(self, "camera", CameraGeometry)
        self.measurer = GapMeasurer(self.camera, declare_section(self, "measurement",
                                                                 MeasurementParams))
        host = declare_read_only(self, "host", "127.0.0.1", "WebSocket address").value
        port = declare_read_only(self, "port", 8765, "WebSocket port (0: any free)").value
        rate_hz = declare_read_only(self, "rate_hz", 30.0, "frames served per second").value
        self.diag = Diagnostics(self, "live view", self.camera.hardware_id)
        # Compile the measurement's kernels now, not in the middle of a run.
        self.measurer.measure(np.zeros((self.camera.height_px, self.camera.width_px),
                                       np.uint8))
        mcap = declare_read_only(self, "mcap", "", "also write what is served to this "
                                 "Foxglove MCAP (empty: none)").value
        self.server = foxglove.start_server(name="gap_tracking", host=host, port=port)
        # The server and the file are sinks of one context: a message logged once reaches
        # both; the file is complete once the node stops.
        self.mcap = None
        if mcap:
            from foxglove.mcap import MCAPWriteOptions
            self.mcap = foxglove.open_mcap(mcap, writer_options=MCAPWriteOptions(
                compression=None))
        self.channels = FoxgloveChannels()
        self.build = FrameMessages(self.camera)
        # Everything arrives on a helper node that no executor spins (FrameTap). The
        # replay waits until this node is ready (the camera's publisher seen).
        self.tap = FrameTap(self, "live_view_frames")
        self.frames = 0
        self.stopped = False
        self.pending: bytes | None = None
        self.ready = Readiness(self, bus=bus)
        self.ready.gate = self.tap.camera_seen
        self.create_timer(1.0 / rate_hz, self.serve)
        self.get_logger().info(f"live view on ws://{host}:{self.server.port}")
        self.diag.values["url"] = f"ws://{host}:{self.server.port}"

    def serve(self) -> None:
        """Measure the newest frame and send it with its overlays and deviations."""
        # The frame taken at the last serve is shown now: its measurement and estimate,
        # sent a millisecond after the frame, have arrived since.
        if self.stopped:  # the drain after the stop spins on
            return
        raw, self.pending = self.pending, self.tap.take_newest()
        self.tap.take_values()
        if self.tap.malformed:
            self.diag.counts["malformed"] = self.tap.malformed
        if raw is None:
            return
        self.diag.received()
        t0 = time.perf_counter()
        try:
            image = wire.read_image(raw)
            frame = image_to_array(image, self.camera)
            m = self.measurer.measure(frame)
            frame = self.measurer.mounting.to_weld(frame)
        except GapTrackingError as exc:
            self.diag.count("bad_frames")
            self.diag.values["last_error"] = str(exc)
            return
        stamp = image.stamp_ns
        get = self.tap.at(stamp)
        self.channels.log(self.build, ViewFrame(self.frames, stamp, frame, m,
                                                get[topics.MEASUREMENT], get[topics.ESTIMATE],
                                                get[topics.GROUND_TRUTH]))
        self.frames += 1
        self.diag.count("frames_served")
        self.diag.latency(time.perf_counter() - t0)

    def on_stop(self) -> None:
        """Close the WebSocket server and the MCAP."""
        self.stopped = True
        self.server.stop()
        if self.mcap is not None:
            self.mcap.close()
        self.tap.destroy()


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([LiveViewNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
