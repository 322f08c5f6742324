"""A forward-looking pinhole camera rendering the road (or corridor) as a driver sees it.

The ground is ray-cast per image row: every row below the horizon sees the ground at one
forward distance, so the road's centreline is looked up once per row and each pixel only needs
its lateral offset from it. Roadside objects are projected boxes; the sky carries a distant
horizon profile that moves with the vehicle's yaw, so the image responds to steering both ways.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from .road import Road

Image = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class CameraConfig:
    width: int = 320
    height: int = 240
    hfov_deg: float = 70.0
    mount_height_m: float = 1.4
    pitch_deg: float = 5.0
    max_range_m: float = 90.0


@dataclass(frozen=True)
class Look:
    """Colours and lighting of one drive (drawn from its seed)."""

    sky_top: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    ground: tuple[float, float, float]
    surface: tuple[float, float, float]
    line: tuple[float, float, float]
    centre_line: tuple[float, float, float]
    curb: tuple[float, float, float]
    wall: tuple[float, float, float]
    door: tuple[float, float, float]
    hills: tuple[float, float, float]
    gain: float
    gain_swing: float
    gain_period_s: float


def random_look(rng: np.random.Generator, environment: str) -> Look:
    def jitter(base: tuple[float, float, float], amount: float) -> tuple[float, float, float]:
        r, g, b = (np.clip(np.asarray(base) + rng.uniform(-amount, amount, 3), 0, 255)).tolist()
        return (r, g, b)

    if environment == "corridor":
        return Look(
            sky_top=jitter((225, 225, 215), 15),
            sky_horizon=jitter((200, 200, 190), 15),
            ground=jitter((120, 110, 100), 20),
            surface=jitter((150, 140, 125), 20),
            line=jitter((60, 60, 60), 10),
            centre_line=jitter((150, 140, 125), 5),
            curb=jitter((70, 70, 75), 10),
            wall=jitter((205, 200, 185), 20),
            door=jitter((120, 80, 50), 20),
            hills=jitter((205, 200, 185), 5),
            gain=float(rng.uniform(0.75, 1.15)),
            gain_swing=float(rng.uniform(0.03, 0.12)),
            gain_period_s=float(rng.uniform(15, 40)),
        )
    return Look(
        sky_top=jitter((90, 140, 210), 25),
        sky_horizon=jitter((190, 210, 230), 20),
        ground=jitter((80, 125, 55), 25),
        surface=jitter((85, 85, 90), 15),
        line=jitter((235, 235, 235), 10),
        centre_line=jitter((230, 200, 60), 15),
        curb=jitter((170, 165, 160), 15),
        wall=(0.0, 0.0, 0.0),
        door=(0.0, 0.0, 0.0),
        hills=jitter((60, 90, 60), 20),
        gain=float(rng.uniform(0.7, 1.2)),
        gain_swing=float(rng.uniform(0.03, 0.12)),
        gain_period_s=float(rng.uniform(15, 40)),
    )


def _tileable_noise(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    """Gaussian-blurred white noise that wraps seamlessly at its edges, ``(size, size)``."""
    frequencies = np.fft.fftfreq(size)
    radius2 = frequencies[:, None] ** 2 + frequencies[None, :] ** 2
    low_pass = np.exp(-2 * (np.pi * sigma) ** 2 * radius2)  # the Gaussian's transform
    noise = np.fft.fft2(rng.normal(0, 1, (size, size)))
    return np.real(np.fft.ifft2(noise * low_pass)).astype(np.float32)


# Palette indices of the ground label map.
GROUND, SURFACE, LINE, CENTRE, CURB, WALL, DOOR = range(7)
SHADE_LEVELS = 16
FOG_LEVELS = 8


class Renderer:
    """Renders frames of one drive: ``render(x, y, yaw, s, t) -> (H, W, 3)`` uint8 RGB."""

    def __init__(
        self,
        road: Road,
        camera: CameraConfig,
        look: Look,
        seed: int,
        environment: str = "road",
    ) -> None:
        self.road = road
        self.camera = camera
        self.look = look
        self.environment = environment
        w, h = camera.width, camera.height
        self.focal = (w / 2) / math.tan(math.radians(camera.hfov_deg) / 2)
        pitch = math.radians(camera.pitch_deg)
        self.cos_p, self.sin_p = math.cos(pitch), math.sin(pitch)
        self.cx, self.cy = (w - 1) / 2, (h - 1) / 2
        yc = (np.arange(h) - self.cy) / self.focal
        down = yc * self.cos_p + self.sin_p
        forward = self.cos_p - yc * self.sin_p
        ground_rows = down > 1e-4
        t = np.where(ground_rows, camera.mount_height_m / np.maximum(down, 1e-4), np.inf)
        distance = t * forward
        visible = ground_rows & (distance < camera.max_range_m)
        self.first_ground_row = int(np.argmax(visible))
        self.row_distance = distance[self.first_ground_row :].astype(np.float32)  # (Hg,)
        self.row_t = t[self.first_ground_row :].astype(np.float32)
        xc = ((np.arange(w) - self.cx) / self.focal).astype(np.float32)
        self.column_slope = xc  # (W,)
        self.column_angle = np.arctan(xc).astype(np.float32)
        # Right-hand lateral position of every ground pixel, (Hg, W).
        self.lateral = self.row_t[:, None] * xc[None, :]
        fog = np.clip(self.row_distance / camera.max_range_m, 0, 1) ** 1.5
        self.fog_level = np.round(fog * (FOG_LEVELS - 1)).astype(np.int32)[:, None]  # (Hg, 1)
        rng = np.random.default_rng(seed + 7919)
        texture = _tileable_noise(rng, 256, sigma=1.2)
        texture = np.clip(texture / texture.std(), -2, 2)
        # Texture as quantised shade levels, so colouring is one palette lookup per pixel.
        self.texture_level = np.round((texture + 2) / 4 * (SHADE_LEVELS - 1)).astype(np.int32)
        self.shade_values = (1.0 + 0.12 * np.linspace(-2, 2, SHADE_LEVELS)).astype(np.float32)
        self.fog_values = np.linspace(0, 1, FOG_LEVELS, dtype=np.float32)
        self.hill_phase = rng.uniform(0, 2 * math.pi, 4)
        self.palette = np.asarray(
            [
                look.ground,
                look.surface,
                look.line,
                look.centre_line,
                look.curb,
                look.wall,
                look.door,
            ],
            dtype=np.float32,
        )
        sky_rows = max(1, self.first_ground_row)
        mix = np.linspace(0, 1, sky_rows, dtype=np.float32)[:, None]
        sky = (1 - mix) * np.asarray(look.sky_top, np.float32) + mix * np.asarray(
            look.sky_horizon, np.float32
        )
        self.sky = np.repeat(sky[:, None, :], w, axis=1)  # (sky_rows, W, 3)
        self.sky_u8 = np.clip(self.sky, 0, 255).astype(np.uint8)
        self.horizon_colour = np.asarray(look.sky_horizon, np.float32)

    def _centreline_ahead(
        self, x: float, y: float, yaw: float, s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Forward distance, right offset, relative heading and arc length of the centreline."""
        samples = np.arange(s - 4.0, s + self.camera.max_range_m + 20.0, 0.5)
        px, py, heading = self.road.at(samples)
        dx, dy = px - x, py - y
        c, si = math.cos(yaw), math.sin(yaw)
        forward = dx * c + dy * si
        right = dx * si - dy * c
        rel = -(heading - yaw)  # heading to the right, relative to the camera
        start = int(np.argmax(forward > 0.2))
        increasing = np.flatnonzero(np.diff(forward[start:]) <= 0)
        stop = start + (int(increasing[0]) + 1 if increasing.size else forward.size - start)
        sl = slice(start, max(stop, start + 2))
        return forward[sl], right[sl], rel[sl], samples[sl]

    def render(self, x: float, y: float, yaw: float, s: float, t: float) -> Image:
        """The camera image at vehicle pose ``(x, y, yaw)``, arc length ``s``, time ``t``."""
        cam = self.camera
        road_cfg = self.road.config
        forward, right, rel, arc = self._centreline_ahead(x, y, yaw, s)
        z = self.row_distance
        centre = np.interp(z, forward, right).astype(np.float32)[:, None]
        rel_heading = np.interp(z, forward, rel).astype(np.float32)[:, None]
        arc_row = np.interp(z, forward, arc).astype(np.float32)[:, None]
        across = self.lateral - centre
        offset = across * np.cos(rel_heading)  # (Hg, W) metres right of the centreline
        along = arc_row + across * np.sin(rel_heading)
        half = road_cfg.width_m / 2
        dist = np.abs(offset)

        labels = np.full(offset.shape, GROUND, dtype=np.uint8)
        labels[dist <= half] = SURFACE
        if self.environment == "road":
            labels[(dist > half) & (dist <= half + 0.35)] = CURB
            labels[(dist >= half - 0.3) & (dist <= half - 0.12)] = LINE
            near_centre = dist <= 0.08  # dashes: 3 m painted, 6 m gap
            dash = (along[near_centre] * (1 / 3.0)).astype(np.int32) % 3 == 0
            labels.reshape(-1)[np.flatnonzero(near_centre)[dash]] = CENTRE
        else:
            a, o = along * (1 / 1.2), offset * (1 / 1.2)  # 1.2 m floor tiles
            tiles = ((a - np.floor(a)) < 0.033) | ((o - np.floor(o)) < 0.033)
            labels[tiles & (dist <= half)] = LINE

        gain = self.look.gain * (
            1 + self.look.gain_swing * math.sin(2 * math.pi * t / self.look.gain_period_s)
        )
        # Texture coordinates wrap at 256 texels. The offset keeps them positive, so that
        # truncation is flooring and no seam runs along the road's centre.
        ti = (along * 12.0 + 65536.0).astype(np.int32) & 255
        tj = (offset * 12.0 + 65536.0).astype(np.int32) & 255
        index = (labels.astype(np.int32) * SHADE_LEVELS + self.texture_level[ti, tj]) * FOG_LEVELS
        index += self.fog_level
        ground = np.take(self._frame_palette(gain), index, axis=0)  # (Hg, W, 3) uint8
        image = np.empty((cam.height, cam.width, 3), dtype=np.uint8)
        image[self.first_ground_row :] = ground
        if self.environment == "corridor":
            self._corridor(image, dist > half, along, z, gain)
        else:
            sky = self.sky_u8.copy()
            self._hills(sky, yaw)
            image[: self.first_ground_row] = cv2.convertScaleAbs(sky, alpha=gain)
            self._objects(image, x, y, yaw, s, gain)
        return image

    def _frame_palette(self, gain: float) -> np.ndarray:
        """``(labels * shades * fog levels, 3)`` uint8 colours under this frame's lighting."""
        shaded = self.palette[:, None, :] * self.shade_values[None, :, None]  # (L, S, 3)
        fog = self.fog_values[None, None, :, None]
        mixed = shaded[:, :, None, :] * (1 - fog) + self.horizon_colour * fog  # (L, S, F, 3)
        return np.clip(mixed * gain, 0, 255).astype(np.uint8).reshape(-1, 3)

    def _hills(self, sky: np.ndarray, yaw: float) -> None:
        """A far horizon profile tied to world azimuth: it slides sideways as the vehicle yaws."""
        azimuth = yaw - self.column_angle
        height = np.zeros_like(azimuth)
        for k, phase in enumerate(self.hill_phase):
            height += np.sin((k + 2) * azimuth + phase) / (k + 1)
        horizon = self.first_ground_row
        top = horizon - horizon * (0.10 + 0.06 * (height + 1.5))
        columns = np.arange(top.size)
        outline = np.stack([columns, top], axis=1)
        corners = np.array([[top.size - 1, horizon], [0, horizon]], dtype=np.float64)
        polygon = np.round(np.concatenate([outline, corners])).astype(np.int32)
        colour = tuple(float(c) for c in self.look.hills)
        cv2.fillPoly(sky, [polygon], colour)

    def _corridor(
        self,
        image: np.ndarray,
        beyond: np.ndarray,
        along: np.ndarray,
        z: np.ndarray,
        gain: float,
    ) -> None:
        """Walls where a floor ray would pass the corridor's side; the ceiling above them.

        Per column, the nearest ground row past a side wall gives the wall's distance; the
        wall covers the image from its top edge down to that row.
        """
        cam = self.camera
        wall_height = 2.4
        rows_g = beyond.shape[0]
        has_wall = beyond.any(axis=0)
        nearest = rows_g - 1 - np.argmax(beyond[::-1], axis=0)  # ground rows run far -> near
        nearest = np.where(has_wall, nearest, 0)
        z_wall = np.where(has_wall, z[nearest], cam.max_range_m)
        arc_wall = along[nearest, np.arange(cam.width)]
        down = cam.mount_height_m - wall_height
        v_top = self.cy + self.focal * (down * self.cos_p - z_wall * self.sin_p) / (
            z_wall * self.cos_p + down * self.sin_p
        )
        rows = np.arange(cam.height)[:, None]
        bottom = np.where(has_wall, self.first_ground_row + nearest, -1)
        wall_rows = (rows >= v_top[None, :]) & (rows <= bottom[None, :])
        door = np.mod(arc_wall, 11.0) < 1.3
        frame = np.abs(np.mod(arc_wall, 11.0) - 0.65) > 0.55  # dark door frames
        fog = np.clip(z_wall / cam.max_range_m, 0, 1)[:, None] ** 1.5
        colour = np.where(door[:, None], self.palette[DOOR], self.palette[WALL])
        colour = np.where((door & frame)[:, None], self.palette[LINE], colour)
        colour = (colour * (1 - fog) + self.horizon_colour * fog) * gain
        image[: self.first_ground_row] = cv2.convertScaleAbs(self.sky, alpha=gain)
        wall = np.clip(colour, 0, 255).astype(np.uint8)  # (W, 3)
        # Skirting board: the bottom few rows of each wall column are dark.
        skirting = wall_rows & (rows >= bottom[None, :] - max(1, cam.height // 60))
        np.copyto(image, np.broadcast_to(wall[None, :, :], image.shape), where=wall_rows[..., None])
        image[skirting] = (0.4 * gain * self.palette[LINE]).clip(0, 255).astype(np.uint8)

    def _objects(
        self, image: np.ndarray, x: float, y: float, yaw: float, s: float, gain: float
    ) -> None:
        """Roadside boxes in range, far to near."""
        objects = self.road.objects
        if objects.size == 0:
            return
        near = objects[(objects[:, 0] > s - 5) & (objects[:, 0] < s + self.camera.max_range_m)]
        c, si = math.cos(yaw), math.sin(yaw)
        boxes = []
        for arc, lateral, height, width in near:
            px, py, heading = (float(v) for v in self.road.at(arc))
            wx = px - lateral * math.sin(heading)
            wy = py + lateral * math.cos(heading)
            dx, dy = wx - x, wy - y
            forward = dx * c + dy * si
            right = dx * si - dy * c
            if forward < 2.0:
                continue
            boxes.append((forward, right, height, width))
        for forward, right, height, width in sorted(boxes, reverse=True):
            u0 = self.cx + self.focal * (right - width / 2) / forward
            u1 = self.cx + self.focal * (right + width / 2) / forward
            base = self._row_of(forward, 0.0)
            top = self._row_of(forward, height)
            colour = (0.3 * forward % 60 + 150, 60.0, 40.0) if width > 0.8 else (200.0, 200.0, 60.0)
            fog = min(1.0, (forward / self.camera.max_range_m) ** 1.5)
            mixed = tuple(
                min(255.0, gain * float((1 - fog) * a + fog * b))
                for a, b in zip(colour, self.horizon_colour, strict=True)
            )
            cv2.rectangle(
                image, (int(u0), int(top)), (max(int(u0), int(u1)), int(base)), mixed, thickness=-1
            )

    def _row_of(self, forward: float, height: float) -> float:
        down = self.camera.mount_height_m - height
        return self.cy + self.focal * (down * self.cos_p - forward * self.sin_p) / (
            forward * self.cos_p + down * self.sin_p
        )
