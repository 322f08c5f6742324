"""Vehicle and camera variants: drives of other vehicles than the one the tool was built on.

A variant changes what a monitor has to learn anew on another vehicle: where the camera sits
and how it looks (height, pitch, field of view), the image size and frame rate, the units and
range of the recorded steering, the road's colours and the light, the vehicle's geometry and
steering speed, and the controller's gains. ``sedan`` is the simulator's own default.
``truck`` was added after every detection setting had been chosen; only the tail's limits in
``detection/tail.py`` were changed since because of what it showed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .render import Look
from .vehicle import PurePursuit, VehicleConfig


@dataclass(frozen=True)
class Variant:
    name: str
    description: str
    width: int = 320
    height: int = 240
    camera_hz: float = 20.0
    hfov_deg: float = 70.0
    mount_height_m: float = 1.4
    pitch_deg: float = 5.0
    #: The recorded steering is the normalised command (in [-1, 1]) times this, in ``units``.
    steering_scale: float = 1.0
    units: str = "normalised command"
    vehicle: dict[str, float] = field(default_factory=dict)
    lookahead_s: float = 0.9
    #: Look colours replaced (RGB) and the range the overall brightness is drawn from.
    colours: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    gain: tuple[float, float] | None = None

    def vehicle_config(self, base: VehicleConfig) -> VehicleConfig:
        return replace(base, **self.vehicle)

    def controller(self) -> PurePursuit:
        return PurePursuit(lookahead_s=self.lookahead_s)

    def restyle(self, look: Look, rng: np.random.Generator) -> Look:
        """The drive's look in this variant's colours, jittered like the default ones."""
        changes: dict[str, Any] = {
            key: tuple(np.clip(np.asarray(rgb) + rng.uniform(-12, 12, 3), 0, 255).tolist())
            for key, rgb in self.colours.items()
        }
        if self.gain is not None:
            changes["gain"] = float(rng.uniform(*self.gain))
        return replace(look, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "image": [self.width, self.height],
            "camera_hz": self.camera_hz,
            "hfov_deg": self.hfov_deg,
            "mount_height_m": self.mount_height_m,
            "pitch_deg": self.pitch_deg,
            "steering_scale": self.steering_scale,
            "units": self.units,
        }


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("sedan", "the simulator's default car: 320x240 at 20 Hz, normalised command"),
        Variant(
            "van",
            "a tall van at dusk: 640x480 at 30 Hz, wide lens high and pitched down, steering "
            "in wheel radians",
            width=640,
            height=480,
            camera_hz=30.0,
            hfov_deg=90.0,
            mount_height_m=2.3,
            pitch_deg=10.0,
            steering_scale=0.55,
            units="wheel angle (rad)",
            vehicle={"wheelbase_m": 3.4, "max_wheel_angle_rad": 0.55, "steering_rate_rad_s": 0.6},
            lookahead_s=1.2,
            colours={"sky_top": (70, 60, 110), "sky_horizon": (220, 140, 90)},
            gain=(0.45, 0.7),
        ),
        Variant(
            "compact",
            "a low compact car on a desert road: 400x300 at 10 Hz, narrow lens, steering in "
            "wheel degrees",
            width=400,
            height=300,
            camera_hz=10.0,
            hfov_deg=55.0,
            mount_height_m=1.05,
            pitch_deg=2.0,
            steering_scale=30.0,
            units="wheel angle (deg)",
            vehicle={"wheelbase_m": 2.4, "max_wheel_angle_rad": 0.52, "steering_rate_rad_s": 1.1},
            lookahead_s=0.7,
            colours={
                "ground": (200, 170, 120),
                "surface": (125, 115, 105),
                "hills": (170, 120, 80),
                "centre_line": (240, 240, 240),
            },
            gain=(0.9, 1.3),
        ),
        Variant(
            "shuttle",
            "a slow shuttle in snow: 480x360 at 15 Hz, camera high at the front, steering as a "
            "command in [-100, 100]",
            width=480,
            height=360,
            camera_hz=15.0,
            hfov_deg=80.0,
            mount_height_m=2.0,
            pitch_deg=7.0,
            steering_scale=100.0,
            units="command (-100..100)",
            vehicle={"wheelbase_m": 3.0, "speed_m_s": 5.5, "steering_rate_rad_s": 0.5},
            lookahead_s=1.4,
            colours={
                "ground": (232, 234, 240),
                "sky_top": (170, 175, 185),
                "sky_horizon": (215, 218, 225),
                "hills": (200, 205, 215),
                "surface": (105, 105, 112),
            },
            gain=(0.8, 1.05),
        ),
        Variant(
            "truck",
            "a heavy truck on an overcast green-verged road: 512x288 at 25 Hz, camera high "
            "in the cab, steering as the handwheel angle in degrees",
            width=512,
            height=288,
            camera_hz=25.0,
            hfov_deg=75.0,
            mount_height_m=2.8,
            pitch_deg=8.0,
            steering_scale=540.0,
            units="handwheel angle (deg)",
            vehicle={
                "wheelbase_m": 4.6,
                "max_wheel_angle_rad": 0.6,
                "steering_rate_rad_s": 0.45,
                "speed_m_s": 7.0,
            },
            lookahead_s=1.6,
            colours={
                "ground": (95, 130, 70),
                "sky_top": (150, 155, 165),
                "sky_horizon": (190, 192, 198),
                "hills": (80, 100, 75),
                "surface": (70, 72, 78),
            },
            gain=(0.75, 1.0),
        ),
    )
}


def variant(name: str) -> Variant:
    if name not in VARIANTS:
        raise ValueError(f"--vehicle must be one of {', '.join(VARIANTS)}, not {name!r}")
    return VARIANTS[name]
