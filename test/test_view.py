"""``gap-tracking view``: annotated frames, a video and a contact sheet of real pixels."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import pytest

from conftest import (CLI, BagFactory, Processes, real_camera_config, real_recording, run_cli,
                      wait_gone)
from gap_tracking.config import Config, load_config
from gap_tracking.view import (FRONT, MEASURED, P1_ROW, RIDGE, annotate, sheet_choice,
                               view_frames)

JS_READER = Path(__file__).parent / "data" / "js" / "mcap_core_read.js"


@pytest.fixture(scope="module")
def dropout_run(scenario_bag: BagFactory, tmp_path_factory: pytest.TempPathFactory
                ) -> tuple[Path, Path]:
    """The dropout scenario (seed 3007: plume and spatter bursts) and its offline run."""
    bag = scenario_bag("dropout", 3007)
    run = tmp_path_factory.mktemp("view") / "run"
    run_cli("offline", bag, "--out", run, "--quiet", check=True)
    return bag, run


def _near(img: np.ndarray, x: int, y: int, colour: tuple, r: int = 3) -> bool:
    patch = img[max(y - r, 0):y + r + 1, max(x - r, 0):x + r + 1].reshape(-1, 3)
    return bool((np.abs(patch.astype(int) - colour).sum(axis=1) < 60).any())


@pytest.mark.slow
def test_the_drawing_shows_what_the_measurement_found(dropout_run: tuple[Path, Path],
                                                      config: Config) -> None:
    """The ridge ring, the keyhole front cross and the measured column sit where the core's
    result puts them; every frame re-measured agrees with the run."""
    bag, run = dropout_run
    frames, differ = view_frames(run, bag, config, 1, 600)
    assert len(frames) == 600 and differ == 0
    cam = config.camera
    f = next(f for f in frames if f.measurement.valid and math.isfinite(f.measurement.p1_mm))
    img = annotate(f, cam, scale=2)
    assert img.shape == (2 * cam.height_px, 2 * cam.width_px, 3)
    m = f.measurement
    p1_y = int(round((cam.p1_row_px + 0.5) * 2))
    assert _near(img, 5, p1_y, P1_ROW, 1)
    ring_x = int(round((m.p1_col_px + 0.5) * 2))
    assert _near(img, ring_x + 6, p1_y, RIDGE) or _near(img, ring_x - 6, p1_y, RIDGE)
    cross = (int(round((m.front_col_px + 0.5) * 2)), int(round((m.front_row_px + 0.5) * 2)))
    assert _near(img, *cross, FRONT, 1)
    col = int(round((cam.deviation_to_col(f.measured_mm) + 0.5) * 2))
    assert _near(img, col, int(round((cam.beam_row_px + 6.5) * 2)), MEASURED, 1)
    # The front point is the keyhole's: ahead of the beam, near its column.
    assert m.front_row_px > cam.beam_row_px and abs(m.front_col_px - cam.beam_col_px) < 40


def test_the_contact_sheet_picks_the_worst_the_invalid_and_evenly_spaced_frames(
        dropout_run: tuple[Path, Path], config: Config) -> None:
    bag, run = dropout_run
    frames, _ = view_frames(run, bag, config, 401, 700)  # the plume burst at frame 501
    picks = sheet_choice(frames)
    invalid = [i for i, f in enumerate(frames) if not f.measurement.valid]
    assert invalid and set(picks) & set(invalid)
    err = [abs(f.estimate_mm - f.truth_mm) for f in frames]
    worst = int(np.nanargmax(err))
    assert worst in picks and 0 in picks and len(frames) - 1 in picks


@pytest.mark.slow
def test_view_writes_a_video_and_a_sheet(dropout_run: tuple[Path, Path], tmp_path: Path
                                         ) -> None:
    bag, run = dropout_run
    video, sheet = tmp_path / "run.mp4", tmp_path / "sheet.png"
    proc = run_cli("view", run, "--bag", bag, "--from", "481", "--to", "560", "--out", video,
                   "--sheet", sheet, "--quiet")
    assert proc.returncode == 0, proc.stderr
    cap = cv2.VideoCapture(str(video))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, first = cap.read()
    cap.release()
    cam = load_config().camera
    assert ok and n == 80 and first.shape[1] == 2 * cam.width_px
    img = cv2.imread(str(sheet))
    assert img is not None and img.shape[0] > cam.height_px and img.shape[1] >= 4 * cam.width_px
    assert "80 frames" in proc.stdout and "sheet" in proc.stdout


@pytest.mark.slow
def test_a_png_sequence_and_bad_arguments(dropout_run: tuple[Path, Path], tmp_path: Path
                                          ) -> None:
    bag, run = dropout_run
    proc = run_cli("view", run, "--bag", bag, "--from", "1", "--to", "5", "--out",
                   tmp_path / "frames", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == \
        [f"frame_{k:05d}.png" for k in range(1, 6)]
    for args, expected in (((run, "--bag", bag, "--out", tmp_path / "x.avi"), "a .mp4 file"),
                           ((bag, "--bag", bag, "--out", tmp_path / "y.mp4"), "not a run bag"),
                           ((run, "--bag", bag, "--from", "9999", "--out", tmp_path / "z.mp4"),
                            "segment")):
        proc = run_cli("view", *args, "--quiet")
        assert proc.returncode == 2 and expected in proc.stderr, proc.stderr


@pytest.mark.slow
def test_a_real_recording_is_drawn_with_why_no_gap_was_found(tmp_path: Path) -> None:
    """Real 512x512 mono16 melt-pool frames (another camera, no seam in view): the sheet
    shows each frame's reason."""
    bag = real_recording(tmp_path / "real")
    overlay = real_camera_config(tmp_path / "camera512.yaml")
    run_cli("offline", bag, "--out", tmp_path / "run", "--config", overlay, "--quiet",
            check=True)
    config = load_config(overlay)
    frames, differ = view_frames(tmp_path / "run", bag, config)
    assert differ == 0 and all(not f.measurement.valid for f in frames)
    assert all(f.measurement.reason for f in frames)
    proc = run_cli("view", tmp_path / "run", "--bag", bag, "--config", overlay, "--out",
                   tmp_path / "real.mp4", "--sheet", tmp_path / "real.png", "--quiet")
    assert proc.returncode == 0, proc.stderr


def _npm_mcap_core(root: Path) -> Path | None:
    """node_modules with @mcap/core (npm install into ``root``), None where npm cannot."""
    modules = root / "node_modules"
    if (modules / "@mcap" / "core").is_dir():
        return modules
    if shutil.which("npm") is None or shutil.which("node") is None:
        return None
    root.mkdir(parents=True, exist_ok=True)
    try:
        proc = subprocess.run(["npm", "install", "--silent", "--prefix", str(root),
                               "@mcap/core@2"], capture_output=True, text=True, timeout=180)
    except subprocess.TimeoutExpired:
        return None
    return modules if proc.returncode == 0 and (modules / "@mcap" / "core").is_dir() else None


def _decode(schema: object, data: bytes) -> object:
    """A protobuf message from an MCAP schema record (a FileDescriptorSet)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)  # type: ignore[attr-defined]
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))  # type: ignore
    return cls.FromString(data)


@pytest.mark.slow
def test_a_foxglove_mcap_of_a_run_carries_the_overlays_and_opens_in_mcap_core(
        dropout_run: tuple[Path, Path], tmp_path: Path, config: Config) -> None:
    """``view --mcap``: Foxglove's own schemas (RawImage, ImageAnnotations, a JSON deviation
    series); the annotations decode to the measurement's own positions; @mcap/core, the
    reader the Foxglove app uses, opens the file."""
    from mcap.reader import make_reader
    bag, run = dropout_run
    out = tmp_path / "run_foxglove.mcap"
    proc = run_cli("view", run, "--bag", bag, "--from", "401", "--to", "430", "--mcap", out,
                   "--quiet")
    assert proc.returncode == 0, proc.stderr
    frames, _ = view_frames(run, bag, config, 401, 430)
    by_stamp = {f.stamp_ns: f for f in frames}
    seen = {}
    with out.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == "/gap_tracking/view/annotations":
                ann = _decode(schema, message.data)
                frame = by_stamp[message.log_time]
                if math.isfinite(frame.measurement.p1_col_px):
                    ring = ann.circles[0].position  # type: ignore[attr-defined]
                    assert ring.x == pytest.approx(frame.measurement.p1_col_px + 0.5)
                    assert ring.y == pytest.approx(config.camera.p1_row_px + 0.5)
            elif channel.topic == "/gap_tracking/view/image":
                img = _decode(schema, message.data)
                assert (img.width, img.height, img.encoding) == (  # type: ignore[attr-defined]
                    config.camera.width_px, config.camera.height_px, "mono8")
    assert seen == {"/gap_tracking/view/image": 30, "/gap_tracking/view/annotations": 30,
                    "/gap_tracking/view/deviation": 30}
    modules = _npm_mcap_core(Path.home() / ".cache" / "gap_tracking" / "npm")
    if modules is None:
        pytest.skip("npm could not install @mcap/core here (no registry)")
    node = subprocess.run(["node", str(JS_READER), str(out)], capture_output=True, text=True,
                          timeout=60, env={**os.environ, "NODE_PATH": str(modules)})
    assert node.returncode == 0, node.stderr
    doc = json.loads(node.stdout)
    assert doc["messages"] == 90
    assert doc["channels"]["/gap_tracking/view/annotations"]["schema"] == \
        "foxglove.ImageAnnotations"


async def _foxglove_client(url: str, topics: list[str], timeout_s: float = 30.0,
                           wanted: Callable[[str, Any], bool] = lambda topic, msg: True
                           ) -> dict[str, object]:
    """Connect to a Foxglove WebSocket server, subscribe to ``topics`` and return the
    first message of each that is ``wanted``, decoded (protobuf by the advertised schema,
    or JSON)."""
    import asyncio
    import base64
    import struct

    import websockets
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    got: dict[str, object] = {}
    channels: dict[int, dict] = {}
    subscribed: dict[int, int] = {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        while len(got) < len(topics):
            msg = await asyncio.wait_for(ws.recv(), timeout_s)
            if isinstance(msg, str):
                doc = json.loads(msg)
                for ch in doc.get("channels", []) if doc.get("op") == "advertise" else []:
                    channels[ch["id"]] = ch
                    if ch["topic"] in topics:
                        sid = len(subscribed) + 1
                        subscribed[sid] = ch["id"]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": sid, "channelId": ch["id"]}]}))
                continue
            if msg[0] != 1:  # 1: message data
                continue
            sid, _ = struct.unpack_from("<IQ", msg, 1)
            ch = channels[subscribed[sid]]
            payload = msg[13:]
            if ch["encoding"] == "json":
                doc = json.loads(payload)
                if wanted(ch["topic"], doc):
                    got[ch["topic"]] = doc
                continue
            fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
            pool = descriptor_pool.DescriptorPool()
            for fd in fds.file:
                pool.Add(fd)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))
            got[ch["topic"]] = cls.FromString(payload)
    return got


@pytest.mark.graph
def test_the_live_view_serves_frames_overlays_and_deviations_to_a_foxglove_client(
        config: Config, tmp_path: Path, processes: Processes) -> None:
    """``launch --view --view-mcap``: a WebSocket client speaking the Foxglove protocol
    decodes a frame, its annotations and a deviation sample (measured, estimate, truth) of
    the running closed loop; the run ends normally and the MCAP holds what was served."""
    from mcap.reader import make_reader
    import asyncio
    import socket
    with socket.socket() as s:  # a free port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    domain = processes.domain()
    mcap = tmp_path / "live.mcap"
    launch = processes.start([*CLI, "launch", "--scenario", "sine", "--view", port,
                              "--view-mcap", mcap, "--domain-id", domain,
                              # the view's frames, not the tracker's priority: real-time
                              # (the default) leaves the view what the loop does not use
                              "--no-realtime"], stderr=subprocess.STDOUT)
    assert launch.stdout is not None
    for line in launch.stdout:  # the server is up before the replay starts
        if "live view on ws://" in line or "replay started" in line:
            break
    # The first frames may be served before the measurement and estimate subscriptions
    # have matched (DDS discovery): a deviation sample that has them.
    complete = {"measured_mm", "estimate_mm", "truth_mm", "error_mm"}
    got = asyncio.run(_foxglove_client(f"ws://127.0.0.1:{port}", [
        "/gap_tracking/view/image", "/gap_tracking/view/annotations",
        "/gap_tracking/view/deviation"],
        wanted=lambda topic, msg: not topic.endswith("deviation") or complete <= set(msg)))
    out = launch.communicate(timeout=120)[0]
    assert launch.returncode == 0, out[-3000:]
    image = got["/gap_tracking/view/image"]
    assert (image.width, image.height, image.encoding) == (  # type: ignore[attr-defined]
        config.camera.width_px, config.camera.height_px, "mono8")
    assert len(image.data) == config.camera.width_px * config.camera.height_px  # type: ignore
    ann = got["/gap_tracking/view/annotations"]
    p1_row = ann.points[0].points  # type: ignore[attr-defined]
    assert p1_row[0].y == pytest.approx(config.camera.p1_row_px + 0.5)
    sample = got["/gap_tracking/view/deviation"]
    assert complete <= set(sample), sample
    assert abs(sample["error_mm"]) < 0.05  # type: ignore[index]
    wait_gone(domain, 20.0)
    with mcap.open("rb") as f:
        stats = make_reader(f).get_summary().statistics  # type: ignore[union-attr]
        counts = set(stats.channel_message_counts.values())
    # The same frames on all three topics, served throughout the 3 s run: 30 a second
    # where the machine leaves the view (nice 19) the time, 47 in all once on a loaded CI one.
    assert len(counts) == 1 and counts.pop() >= 15
