"""Image messages to numpy frames, with the checks every consumer needs.

Works on rosbags and rclpy ``sensor_msgs/Image`` alike (same field names).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from gap_tracking.config import CameraGeometry
from gap_tracking.errors import FrameError

# encoding -> (dtype, channels)
ENCODINGS: dict[str, tuple[type, int]] = {
    "mono8": (np.uint8, 1),
    "8UC1": (np.uint8, 1),
    "mono16": (np.uint16, 1),
    "16UC1": (np.uint16, 1),
    "rgb8": (np.uint8, 3),
    "bgr8": (np.uint8, 3),
}


# The index of each colour in an rgb8 / bgr8 pixel.
_CHANNEL_INDEX = {"rgb8": {"red": 0, "green": 1, "blue": 2},
                  "bgr8": {"red": 2, "green": 1, "blue": 0}}


def colour_to_mono(frame: np.ndarray, encoding: str, channel: str = "gray") -> np.ndarray:
    """(H, W) uint8 of an (H, W, 3) rgb8 / bgr8 frame: ``channel`` ``gray`` the luma
    (OpenCV's weights), ``red`` / ``green`` / ``blue`` that colour (a view), ``max``
    the brightest of the three per pixel. A colour sensor behind an NIR filter sees the
    NIR mostly in one colour (red, on most): the luma dims the keyhole below saturation
    (the measurement's levels follow it; the paper's absolute threshold does not)."""
    if channel == "gray":
        code = cv2.COLOR_RGB2GRAY if encoding == "rgb8" else cv2.COLOR_BGR2GRAY
        return cv2.cvtColor(frame, code)
    if channel == "max":
        return frame.max(axis=2)
    return frame[:, :, _CHANNEL_INDEX[encoding][channel]]


def image_pixels(msg: Any, camera: CameraGeometry | None = None) -> np.ndarray:
    """(H, W) uint8 / uint16 or, for rgb8 / bgr8, (H, W, 3) uint8 view/copy of an Image
    message's pixels, as delivered (``image_to_array`` takes one channel of colour).

    Raises FrameError for an unknown encoding, a wrong size (against ``camera``
    when given) or a data buffer that does not match height, width and step.
    """
    encoding = str(msg.encoding)
    if encoding not in ENCODINGS:
        raise FrameError(f"image encoding {encoding!r} is not supported "
                         f"(use one of {', '.join(ENCODINGS)})")
    dtype, channels = ENCODINGS[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if camera is not None and (height, width) != (camera.height_px, camera.width_px):
        raise FrameError(f"image is {height}x{width}, the config expects "
                         f"{camera.height_px}x{camera.width_px} (rows x columns)")
    itemsize = np.dtype(dtype).itemsize
    row_bytes = width * channels * itemsize
    data = np.frombuffer(memoryview(msg.data).cast("B"), dtype=np.uint8) \
        if not isinstance(msg.data, np.ndarray) else msg.data.view(np.uint8)
    if step < row_bytes or data.size < step * height or height == 0 or width == 0:
        raise FrameError(f"image data holds {data.size} bytes, {height} rows of step {step} "
                         f"need {step * height} (row of {row_bytes} bytes)")
    rows = data[: step * height].reshape(height, step)[:, :row_bytes]
    frame = np.ascontiguousarray(rows).view(dtype)
    if itemsize == 2 and bool(msg.is_bigendian) != (np.little_endian is False):
        frame = frame.byteswap()
    return frame.reshape(height, width, 3) if channels == 3 else frame.reshape(height, width)


def image_to_array(msg: Any, camera: CameraGeometry | None = None) -> np.ndarray:
    """(H, W) uint8 or uint16 view/copy of an Image message, as delivered (not turned to
    the weld frame); colour gives ``camera.channel`` (the luma without a camera).

    Raises FrameError as ``image_pixels`` does.
    """
    frame = image_pixels(msg, camera)
    if frame.ndim == 3:
        return colour_to_mono(frame, str(msg.encoding),
                              camera.channel if camera is not None else "gray")
    return frame


def bits_of(dtype: np.dtype, bit_depth: int = 0) -> int:
    """The bits a frame of ``dtype`` carries: ``bit_depth`` (a 10- or 12-bit camera fills
    the low bits of mono16), or the dtype's own when it is 0.

    Raises FrameError for a dtype other than uint8/uint16, and for a bit depth the
    frame cannot hold (more than 8 bits in a mono8 frame).
    """
    own = {np.dtype(np.uint8): 8, np.dtype(np.uint16): 16}.get(np.dtype(dtype))
    if own is None:
        raise FrameError(f"frame dtype {dtype} is not supported (uint8 or uint16)")
    if bit_depth > own:
        raise FrameError(f"a {own}-bit frame cannot carry camera.bit_depth = {bit_depth} bits "
                         f"(set camera.bit_depth to {own} or 0 for this camera)")
    return bit_depth or own


def full_scale(dtype: np.dtype, bit_depth: int = 0) -> float:
    """The gray level of a saturated pixel: 2^bits - 1 (``bits_of``)."""
    return float((1 << bits_of(dtype, bit_depth)) - 1)


def to_mono8(frame: np.ndarray, bit_depth: int = 0) -> np.ndarray:
    """(H, W) uint8: a uint8 frame as is, a uint16 frame's top 8 of its ``bit_depth`` bits
    (``bits_of``; levels above full scale saturate)."""
    shift = bits_of(frame.dtype, bit_depth) - 8
    if frame.dtype == np.uint8:
        return frame
    return np.minimum(frame >> shift, 255).astype(np.uint8)
