"""Turn decoded messages into RGB images, steering values and timestamps.

Decoded messages come in several shapes (rosbags dataclasses, the mcap ROS 1/ROS 2 dynamic
classes, JSON dicts); every accessor here works on all of them.
"""

from __future__ import annotations

import base64
import math
from typing import Any

import cv2
import numpy as np

from .base import normalize_type

RAW_IMAGE_TYPES = frozenset({"sensor_msgs/Image", "foxglove.RawImage", "foxglove_msgs/RawImage"})
COMPRESSED_IMAGE_TYPES = frozenset(
    {"sensor_msgs/CompressedImage", "foxglove.CompressedImage", "foxglove_msgs/CompressedImage"}
)

#: Default steering field per message type (DESIGN.md section 5).
STEERING_FIELDS: dict[str, str] = {
    "ackermann_msgs/AckermannDriveStamped": "drive.steering_angle",
    "ackermann_msgs/AckermannDrive": "steering_angle",
    "geometry_msgs/Twist": "angular.z",
    "geometry_msgs/TwistStamped": "twist.angular.z",
    "std_msgs/Float32": "data",
    "std_msgs/Float64": "data",
    "dbw_mkz_msgs/SteeringReport": "steering_wheel_angle",
    "dbw_mkz_msgs/SteeringCmd": "steering_wheel_angle_cmd",
    "autoware_auto_control_msgs/AckermannControlCommand": "lateral.steering_tire_angle",
    "autoware_control_msgs/Control": "lateral.steering_tire_angle",
}

#: The vehicle's speed inside the steering message, per message type, where it has one: a
#: vehicle standing still gives the monitors nothing to judge.
SPEED_FIELDS: dict[str, str] = {
    "ackermann_msgs/AckermannDriveStamped": "drive.speed",
    "ackermann_msgs/AckermannDrive": "speed",
    "geometry_msgs/Twist": "linear.x",
    "geometry_msgs/TwistStamped": "twist.linear.x",
    "dbw_mkz_msgs/SteeringReport": "speed",
    "autoware_auto_control_msgs/AckermannControlCommand": "longitudinal.speed",
    "autoware_control_msgs/Control": "longitudinal.velocity",
}

#: The speed field per type of a topic named by ``--speed-topic`` (a topic of its own, such
#: as odometry or a vehicle's speed report): the steering types' and these.
SPEED_TOPIC_FIELDS: dict[str, str] = {
    **SPEED_FIELDS,
    # The whole linear velocity (its planar length, ``speed_value``): odometry's twist is meant
    # to be in the vehicle's frame, but some sources give it in the world's.
    "nav_msgs/Odometry": "twist.twist.linear",
    "geometry_msgs/TwistWithCovarianceStamped": "twist.twist.linear",
    "std_msgs/Float32": "data",
    "std_msgs/Float64": "data",
    "autoware_vehicle_msgs/VelocityReport": "longitudinal_velocity",
    "autoware_auto_vehicle_msgs/VelocityReport": "longitudinal_velocity",
}

#: Types that only ever report how the vehicle moved (never a command): a log's one topic of
#: these gives the speed without being named (``ingest.topics.pick_speed``). A ``Float64`` or
#: a ``TwistStamped`` may as well be a command, so they are read only when named.
MEASURED_SPEED_TYPES = frozenset(
    {
        "nav_msgs/Odometry",
        "geometry_msgs/TwistWithCovarianceStamped",
        "autoware_vehicle_msgs/VelocityReport",
        "autoware_auto_vehicle_msgs/VelocityReport",
    }
)

_MISSING = object()


def is_image_type(msgtype: str) -> bool:
    name = normalize_type(msgtype)
    return name in RAW_IMAGE_TYPES or name in COMPRESSED_IMAGE_TYPES


def is_measured_speed_type(msgtype: str) -> bool:
    return normalize_type(msgtype) in MEASURED_SPEED_TYPES


def default_steering_field(msgtype: str) -> str | None:
    return STEERING_FIELDS.get(normalize_type(msgtype))


def speed_field(msgtype: str, own_topic: bool = False) -> str | None:
    """Where a steering message of this type holds the vehicle's speed, or with
    ``own_topic`` a message of a speed topic (None: nowhere)."""
    fields = SPEED_TOPIC_FIELDS if own_topic else SPEED_FIELDS
    return fields.get(normalize_type(msgtype))


def _child(node: Any, name: str) -> Any:
    if isinstance(node, dict):
        return node.get(name, _MISSING)
    return getattr(node, name, _MISSING)


def field_names(node: Any) -> list[str]:
    """The field names of a decoded message (or sub-message)."""
    if isinstance(node, dict):
        return list(node)
    for attr in ("__slots__", "__dataclass_fields__"):
        names = getattr(node, attr, None)
        if names:
            return [n for n in names if not n.startswith("_")]
    return [n for n in vars(node) if not n.startswith("_")] if hasattr(node, "__dict__") else []


def get_field(message: Any, path: str) -> Any:
    """The value at a dotted path such as ``drive.steering_angle``.

    Raises ``KeyError(path_so_far, available_fields)`` when a part is missing.
    """
    node = message
    walked: list[str] = []
    for part in path.split("."):
        value = _child(node, part)
        if value is _MISSING:
            raise KeyError(".".join([*walked, part]), field_names(node))
        walked.append(part)
        node = value
    return node


def stamp_ns(message: Any) -> int | None:
    """``header.stamp`` (or Foxglove's ``timestamp``) in nanoseconds; None when absent or zero."""
    stamp = _child(_child(message, "header"), "stamp")
    if stamp is _MISSING:
        stamp = _child(message, "timestamp")
    if stamp is _MISSING:
        return None
    sec = _child(stamp, "sec")
    if sec is _MISSING:
        sec = _child(stamp, "secs")
    nsec = _child(stamp, "nanosec")
    if nsec is _MISSING:
        nsec = _child(stamp, "nsec")
    if nsec is _MISSING:
        nsec = _child(stamp, "nsecs")
    if sec is _MISSING or nsec is _MISSING:
        return None
    total = int(sec) * 1_000_000_000 + int(nsec)
    return total or None


def _as_bytes(data: Any) -> Any:
    """Message byte-array fields (bytes, arrays, lists, base64 text) as a buffer."""
    if isinstance(data, str):  # JSON encodes byte arrays as base64
        return base64.b64decode(data)
    if isinstance(data, (bytes, bytearray, memoryview, np.ndarray)):
        return data
    return bytes(data)


class ImageError(ValueError):
    """The message does not hold an image this module can decode."""


_BAYER = {
    "bayer_rggb": cv2.COLOR_BayerBG2RGB,
    "bayer_bggr": cv2.COLOR_BayerRG2RGB,
    "bayer_gbrg": cv2.COLOR_BayerGR2RGB,
    "bayer_grbg": cv2.COLOR_BayerGB2RGB,
}


#: 16-bit colour encodings: channels, and the conversion to RGB (None: already RGB).
_COLOUR16: dict[str, tuple[int, int | None]] = {
    "rgb16": (3, None),
    "bgr16": (3, cv2.COLOR_BGR2RGB),
    "rgba16": (4, cv2.COLOR_RGBA2RGB),
    "bgra16": (4, cv2.COLOR_BGRA2RGB),
    "16uc3": (3, cv2.COLOR_BGR2RGB),
}


def raw_to_rgb(message: Any) -> np.ndarray:
    """A ``sensor_msgs/Image`` or Foxglove ``RawImage`` as ``(H, W, 3)`` uint8 RGB."""
    height = int(get_field(message, "height"))
    width = int(get_field(message, "width"))
    encoding = str(get_field(message, "encoding")).lower()
    step = int(get_field(message, "step"))
    big_endian = bool(_child(message, "is_bigendian") not in (_MISSING, 0, False))
    buffer = np.frombuffer(_as_bytes(get_field(message, "data")), dtype=np.uint8)
    if height <= 0 or width <= 0 or step <= 0 or buffer.size < step * height:
        raise ImageError(f"{width}x{height} {encoding} image with {buffer.size} bytes of data")
    rows = buffer[: step * height].reshape(height, step)
    if encoding in _COLOUR16:  # three or four 16-bit channels: keep the colour
        channels, code = _COLOUR16[encoding]
        dtype = np.dtype(">u2" if big_endian else "<u2")
        wide = rows[:, : width * 2 * channels].copy().view(dtype)
        pixels = (wide.reshape(height, width, channels) >> 8).astype(np.uint8)
        return pixels if code is None else cv2.cvtColor(pixels, code)
    sixteen = encoding in ("mono16", "16uc1") or encoding.endswith("16")
    if sixteen:
        dtype = np.dtype(">u2" if big_endian else "<u2")
        pixels16 = rows[:, : width * 2].copy().view(dtype).reshape(height, width)
        plane = (pixels16 >> 8).astype(np.uint8)
        if encoding.startswith("bayer_"):
            return cv2.cvtColor(plane, _BAYER[encoding[:10]])
        return cv2.cvtColor(plane, cv2.COLOR_GRAY2RGB)
    if encoding in ("rgb8", "bgr8", "8uc3"):
        pixels = rows[:, : width * 3].reshape(height, width, 3)
        return np.ascontiguousarray(pixels) if encoding == "rgb8" else pixels[..., ::-1].copy()
    if encoding in ("rgba8", "bgra8", "8uc4"):
        pixels = rows[:, : width * 4].reshape(height, width, 4)
        code = cv2.COLOR_RGBA2RGB if encoding == "rgba8" else cv2.COLOR_BGRA2RGB
        return cv2.cvtColor(np.ascontiguousarray(pixels), code)
    if encoding in ("mono8", "8uc1"):
        return cv2.cvtColor(np.ascontiguousarray(rows[:, :width]), cv2.COLOR_GRAY2RGB)
    if encoding.startswith("bayer_") and encoding[:10] in _BAYER:
        return cv2.cvtColor(np.ascontiguousarray(rows[:, :width]), _BAYER[encoding[:10]])
    if encoding.startswith(("yuv422", "uyvy", "yuyv")) and width % 2:
        raise ImageError(f"a {encoding} image needs an even width, not {width}")
    if encoding in ("yuv422", "uyvy"):
        pixels = rows[:, : width * 2].reshape(height, width, 2)
        return cv2.cvtColor(np.ascontiguousarray(pixels), cv2.COLOR_YUV2RGB_UYVY)
    if encoding in ("yuv422_yuy2", "yuyv"):
        pixels = rows[:, : width * 2].reshape(height, width, 2)
        return cv2.cvtColor(np.ascontiguousarray(pixels), cv2.COLOR_YUV2RGB_YUYV)
    raise ImageError(f"unsupported image encoding {encoding!r}")


_REDUCED = (
    (8, cv2.IMREAD_REDUCED_COLOR_8),
    (4, cv2.IMREAD_REDUCED_COLOR_4),
    (2, cv2.IMREAD_REDUCED_COLOR_2),
)


#: How much a reduced JPEG decode may fall short of the target size, as a factor.
MAX_UPSCALE = 1.1


class ImageDecoder:
    """Decodes the images of one topic straight to ``size = (width, height)``.

    JPEGs decode at 1/2, 1/4 or 1/8 scale when the result (nearly) covers the target size,
    several times faster than decoding in full and resizing. The first frame is decoded in
    full to learn the source size, then again as every later one is: a frame decodes to the
    same pixels whichever frame a pass starts at (``scoring/parts.py`` relies on it).
    """

    def __init__(self, size: tuple[int, int]) -> None:
        self.size = size
        self._source_shape: tuple[int, int] | None = None

    def _reduced_flag(self) -> int:
        if self._source_shape is None:
            return cv2.IMREAD_COLOR
        height, width = self._source_shape
        target_w, target_h = self.size
        for factor, flag in _REDUCED:
            # Accept up to MAX_UPSCALE of stretch on one axis (640x480 at 1/4 is 160x120,
            # stretched to 128 rows for a 128x128 model): far cheaper than a finer scale.
            if (
                width / factor * MAX_UPSCALE >= target_w
                and height / factor * MAX_UPSCALE >= target_h
            ):
                return flag
        return cv2.IMREAD_COLOR

    def decode_compressed(self, message: Any) -> np.ndarray:
        data = np.frombuffer(_as_bytes(get_field(message, "data")), dtype=np.uint8)
        if data.size == 0:
            raise ImageError("compressed image with no data")
        is_jpeg = data.size > 2 and data[0] == 0xFF and data[1] == 0xD8
        flag = self._reduced_flag() if is_jpeg else cv2.IMREAD_COLOR
        bgr = cv2.imdecode(data, flag)
        if bgr is None:
            fmt = _child(message, "format")
            raise ImageError(f"cannot decode compressed image (format {fmt!r})")
        if flag == cv2.IMREAD_COLOR:
            first = self._source_shape is None
            self._source_shape = (bgr.shape[0], bgr.shape[1])
            reduced = self._reduced_flag() if is_jpeg and first else cv2.IMREAD_COLOR
            if reduced != cv2.IMREAD_COLOR:  # the first frame, as every later one decodes
                bgr = cv2.imdecode(data, reduced)
                if bgr is None:
                    raise ImageError("cannot decode compressed image at a reduced scale")
        return self._fit(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))

    def decode(self, message: Any, msgtype: str) -> np.ndarray:
        """The image as ``(H, W, 3)`` uint8 RGB at the decoder's size."""
        try:
            if normalize_type(msgtype) in COMPRESSED_IMAGE_TYPES:
                return self.decode_compressed(message)
            return self._fit(raw_to_rgb(message))
        except cv2.error as err:  # e.g. a colour conversion the image's layout cannot take
            problem = str(err).strip().splitlines()[-1]
            raise ImageError(f"cannot convert the image: {problem}") from None

    def _fit(self, rgb: np.ndarray) -> np.ndarray:
        width, height = self.size
        if rgb.shape[1] == width and rgb.shape[0] == height:
            return rgb
        shrinking = rgb.shape[1] >= width and rgb.shape[0] >= height
        interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
        return cv2.resize(rgb, (width, height), interpolation=interpolation)


#: Frames wider than this are measured on every second pixel and row: the detail of a full
#: HD frame costs several times a 640x480 one's, and skipping pixels (unlike shrinking the
#: frame) averages none of the noise away.
DETAIL_MAX_WIDTH = 1280


def camera_grey(message: Any, msgtype: str) -> np.ndarray:
    """The image as ``(H, W)`` uint8 grey at the camera's own size (every second pixel and
    row of frames wider than :data:`DETAIL_MAX_WIDTH`)."""
    try:
        if normalize_type(msgtype) in COMPRESSED_IMAGE_TYPES:
            data = np.frombuffer(_as_bytes(get_field(message, "data")), dtype=np.uint8)
            grey = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
            if grey is None:
                raise ImageError("cannot decode compressed image")
        else:
            grey = cv2.cvtColor(raw_to_rgb(message), cv2.COLOR_RGB2GRAY)
    except cv2.error as err:
        problem = str(err).strip().splitlines()[-1]
        raise ImageError(f"cannot convert the image: {problem}") from None
    return np.ascontiguousarray(grey[::2, ::2]) if grey.shape[1] > DETAIL_MAX_WIDTH else grey


def grey_detail(grey: np.ndarray) -> float:
    """``(H, W)`` uint8 grey -> the mean absolute difference of neighbouring grey levels,
    across and down (``scoring.images.image_detail`` for one grey frame)."""
    if grey.shape[0] < 2 or grey.shape[1] < 2:
        return float("nan")
    across = cv2.sumElems(cv2.absdiff(grey[:, 1:], grey[:, :-1]))[0] / grey[:, 1:].size
    down = cv2.sumElems(cv2.absdiff(grey[1:], grey[:-1]))[0] / grey[1:].size
    return (across + down) / 2.0


#: A frame whose grey levels have a standard deviation under this shows no scene: black,
#: saturated white, or a covered lens. The nominal frames of every simulated variant spread
#: by 11 or more (the van's at dusk, ``bench/blank_frames.py``): a dark scene keeps its edges.
BLANK_GREY_STD = 2.0


def scene_detail(grey: np.ndarray) -> float:
    """``(H, W)`` uint8 grey -> :func:`grey_detail`, or 0 for a blank frame (a grey standard
    deviation under :data:`BLANK_GREY_STD`): what differs between its neighbouring pixels is
    the sensor's noise, not the detail of a scene."""
    detail = grey_detail(grey)
    if np.isfinite(detail) and float(cv2.meanStdDev(grey)[1][0, 0]) < BLANK_GREY_STD:
        return 0.0
    return detail


def steering_value(message: Any, field: str) -> float:
    """The steering value at ``field`` as a float (NaN when it is not a number)."""
    value = get_field(message, field)
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def speed_value(message: Any, field: str | None, strict: bool = False) -> float:
    """The speed at ``field`` as a float; NaN when there is no field or no number. A field
    the message lacks is NaN too, or with ``strict`` (a field the user named) a ``KeyError``
    as :func:`get_field` raises."""
    if field is None:
        return float("nan")
    try:
        value = get_field(message, field)
    except KeyError:
        if strict:
            raise
        return float("nan")
    planar = [_child(value, axis) for axis in ("x", "y")]
    try:
        if _MISSING not in planar:
            # A velocity vector (odometry's): its planar length, whichever frame it is given in.
            return math.hypot(*(float(v) for v in planar))
        return float(value)
    except (TypeError, ValueError):
        return float("nan")
