"""Production measurement on rendered frames with known truth, real frames, bad frames."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from gap_tracking import topics, wire
from gap_tracking.bagio import decode
from gap_tracking.camera.disturbances import Occlusion
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import CameraGeometry, Config
from gap_tracking.errors import FrameError
from gap_tracking.measurement.frames import image_to_array
from gap_tracking.measurement.robust import GapMeasurer

REAL = Path(__file__).resolve().parents[2] / "shared" / "realdata" / "meltpool_hs_mit"


def _measurer(config: Config, camera: CameraGeometry | None = None) -> GapMeasurer:
    return GapMeasurer(camera or config.camera, config.measurement)


@pytest.mark.parametrize("deviation_mm", [-0.25, -0.1, 0.0, 0.12, 0.27])
def test_measures_rendered_frames_with_known_truth(config: Config, deviation_mm: float) -> None:
    r = IrCameraRenderer(config.camera, config.renderer, 8)
    m = _measurer(config)
    res = [m.measure(r.render(deviation_mm)) for _ in range(100)]
    dev = np.array([x.deviation_mm for x in res])
    assert np.isfinite(dev).mean() > 0.95
    err = dev[np.isfinite(dev)] - deviation_mm
    assert abs(err.mean()) < 0.008   # within one pixel on average
    assert err.std() < 0.02           # P1 sub-pixel, a few microns of wander


def test_better_than_the_papers_reference(config: Config) -> None:
    from gap_tracking.measurement.reference import measure_reference
    r = IrCameraRenderer(config.camera, config.renderer, 9)
    m = _measurer(config)
    ours, ref = [], []
    for d in np.linspace(-0.25, 0.25, 200):
        f = r.render(float(d))
        ours.append(m.measure(f).deviation_mm - d)
        ref.append(measure_reference(f, config.camera, config.reference).deviation_mm - d)
    assert np.sqrt(np.nanmean(np.square(ours))) < 0.6 * np.sqrt(np.nanmean(np.square(ref)))


def test_the_papers_keyhole_point_is_the_front_of_opencvs_connected_region(
        config: Config) -> None:
    """The reference's keyhole front point (a fill from the beam pixel) against OpenCV's
    labelling of the whole frame: the same column on every frame, at the keyhole's
    level and at lower ones whose regions reach far across the frame; a saturated
    frame (the region is the frame) and a dark one (no region) too."""
    from gap_tracking.measurement.reference import keyhole_front_point
    cam = config.camera

    def opencv(frame: np.ndarray, level: int) -> float:
        mask = (frame >= level).astype(np.uint8)
        if not mask[cam.beam_row_px, cam.beam_col_px]:
            return float("nan")
        _, labels = cv2.connectedComponents(mask, connectivity=8)
        blob = labels == labels[cam.beam_row_px, cam.beam_col_px]
        front = np.flatnonzero(blob.any(axis=1))[-1]
        cols = np.flatnonzero(blob[front])
        return float(cols[0] + cols[-1]) / 2.0

    r = IrCameraRenderer(cam, config.renderer, 12)
    frames = [r.render(float(d), Occlusion("spatter") if k % 7 == 0 else None)
              for k, d in enumerate(np.linspace(-0.3, 0.3, 60))]
    shape = (cam.height_px, cam.width_px)
    frames += [np.full(shape, 255, np.uint8), np.zeros(shape, np.uint8)]
    for level in (250, 200, 100, 30):
        ours = [keyhole_front_point(f, cam, level) for f in frames]
        assert np.array_equal(ours, [opencv(f, level) for f in frames], equal_nan=True), level


def test_occluded_frames_say_no_valid_gap(config: Config) -> None:
    r = IrCameraRenderer(config.camera, config.renderer, 10)
    m = _measurer(config)
    res = [m.measure(r.render(0.1, Occlusion("plume"))) for _ in range(20)]
    assert sum(x.valid for x in res) <= 2
    assert all(np.isnan(x.deviation_mm) and x.reason for x in res if not x.valid)


def test_blank_and_saturated_frames(config: Config) -> None:
    m = _measurer(config)
    shape = (config.camera.height_px, config.camera.width_px)
    for frame in (np.zeros(shape, np.uint8), np.full(shape, 255, np.uint8)):
        res = m.measure(frame)
        assert not res.valid and np.isnan(res.deviation_mm)


def _real_frames() -> list[tuple[str, np.ndarray]]:
    return [(p.name, cv2.imread(str(p), cv2.IMREAD_UNCHANGED)) for p in sorted(REAL.glob("*.png"))]


@pytest.mark.skipif(not REAL.is_dir(), reason="shared/realdata not present")
def test_real_meltpool_frames_hold_no_gap(config: Config) -> None:
    """Real powder-bed frames (mono16): the beam on the pool, no gap ahead -> no valid gap.

    Each frame is oriented as the config expects (the weld advancing to larger
    rows, so the pool's trailing track lies at smaller rows), as a user
    mounting this camera would configure it.
    """
    frames = _real_frames()
    assert len(frames) == 8
    for name, frame in frames:
        assert frame.dtype == np.uint16 and frame.shape == (512, 512)
        hot = np.argwhere(frame >= 0.98 * 65535)
        row, col = (hot.mean(axis=0).astype(int) if hot.size else (256, 256))
        below = frame[min(row + 20, 511):min(row + 80, 512), max(col - 5, 0):col + 6].mean()
        above = frame[max(row - 80, 0):max(row - 20, 1), max(col - 5, 0):col + 6].mean()
        # The track trailing toward larger rows: the weld advances up the image (its rows
        # flipped: turned by 180 degrees and mirrored).
        flipped = below > above
        row, col = int(np.clip(row, 100, 400)), int(np.clip(col, 100, 400))
        cam = CameraGeometry(width_px=512, height_px=512, beam_row_px=row, beam_col_px=col,
                             p1_ahead_px=45, advance="up" if flipped else "down",
                             mirror=flipped)
        res = _measurer(config, cam).measure(frame)
        assert not res.valid, f"{name}: {res}"
        assert np.isnan(res.deviation_mm) and res.reason


def test_mono16_and_colour_messages(config: Config) -> None:
    r = IrCameraRenderer(config.camera, config.renderer, 11)
    frame8 = r.render(0.1)
    m = _measurer(config)
    base = m.measure(frame8)
    frame16 = frame8.astype(np.uint16) * 257
    msg16 = decode(wire.image(0, "ir", "mono16", frame16), topics.IMAGE_TYPE)
    assert msg16.encoding == "mono16"
    got16 = image_to_array(msg16, config.camera)
    assert got16.dtype == np.uint16 and np.array_equal(got16, frame16)
    assert m.measure(got16).deviation_mm == pytest.approx(base.deviation_mm, abs=0.003)

    class Colour:
        encoding, height, width, is_bigendian = "bgr8", *frame8.shape, 0
        step = 3 * frame8.shape[1]
        data = np.repeat(frame8[:, :, None], 3, axis=2).reshape(-1)
    gray = image_to_array(Colour(), config.camera)
    assert np.array_equal(gray, frame8)


def test_bad_frames_raise_frame_error(config: Config) -> None:
    m = _measurer(config)
    with pytest.raises(FrameError, match="10x10"):
        m.measure(np.zeros((10, 10), np.uint8))
    with pytest.raises(FrameError, match="float32"):
        m.measure(np.zeros((config.camera.height_px, config.camera.width_px), np.float32))


@pytest.mark.parametrize("bits", [10, 12])
def test_a_10_or_12_bit_camera_in_mono16_measures_with_its_bit_depth(config: Config,
                                                                     bits: int) -> None:
    """Frames of a 10/12-bit camera (data in the low bits of mono16): with camera.bit_depth
    set, every frame measures as its 8-bit original does; read as full 16-bit data (the
    keyhole never reaches the saturation level) none gives a gap; the view's gray image
    is the 8-bit original."""
    from dataclasses import replace
    from gap_tracking.camera.synth import widen
    from gap_tracking.measurement.frames import to_mono8
    r = IrCameraRenderer(config.camera, config.renderer, 13)
    rng = np.random.default_rng(0)
    deep = GapMeasurer(replace(config.camera, bit_depth=bits), config.measurement)
    as_16 = GapMeasurer(config.camera, config.measurement)
    for d in (-0.2, 0.0, 0.15):
        frame8 = r.render(d)
        frame = widen(frame8, bits, rng)
        assert frame.dtype == np.uint16 and int(frame.max()) < 1 << bits
        base = _measurer(config).measure(frame8).deviation_mm
        assert deep.measure(frame).deviation_mm == pytest.approx(base, abs=0.003)
        assert np.isnan(as_16.measure(frame).deviation_mm)
        assert np.array_equal(to_mono8(frame, bits), frame8)


def test_a_bit_depth_the_frame_cannot_hold(config: Config) -> None:
    """camera.bit_depth 12 with mono8 frames is a FrameError naming the setting; a bit depth
    below 8 is a ConfigError."""
    from dataclasses import replace
    from gap_tracking.errors import ConfigError
    m = GapMeasurer(replace(config.camera, bit_depth=12), config.measurement)
    with pytest.raises(FrameError, match="camera.bit_depth = 12"):
        m.measure(np.zeros((config.camera.height_px, config.camera.width_px), np.uint8))
    with pytest.raises(ConfigError, match="bit_depth"):
        replace(config.camera, bit_depth=4)


def test_the_block_median_is_numpys() -> None:
    """The keyhole core's level (``kernels.block_median``) equals np.median of the block,
    cut to the frame at its edges and corners (an even count there too)."""
    from gap_tracking.measurement import kernels
    rng = np.random.default_rng(0)
    for dtype in (np.uint8, np.uint16):
        frame = rng.integers(0, 255, (40, 50)).astype(dtype)
        for r, c in ((0, 0), (1, 49), (20, 25), (39, 0), (39, 49), (2, 2)):
            block = frame[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3]
            assert kernels.block_median(frame, r, c, 2) == float(np.median(block))
