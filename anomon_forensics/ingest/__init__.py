"""Reading drive logs: one reader per container behind one interface, plus decoding."""

from .base import LogReader, RawMessage, normalize_type
from .decode import ImageDecoder, default_steering_field, get_field, is_image_type, stamp_ns
from .open import open_log, sniff_format
from .topics import TopicStats, pick_camera, pick_speed, pick_steering, scan_topics

__all__ = [
    "ImageDecoder",
    "LogReader",
    "RawMessage",
    "TopicStats",
    "default_steering_field",
    "get_field",
    "is_image_type",
    "normalize_type",
    "open_log",
    "pick_camera",
    "pick_speed",
    "pick_steering",
    "scan_topics",
    "sniff_format",
    "stamp_ns",
]
