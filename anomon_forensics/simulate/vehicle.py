"""Kinematic-bicycle vehicle and the pure-pursuit controller that drives it."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .road import Road


@dataclass(frozen=True)
class VehicleConfig:
    wheelbase_m: float = 2.7
    #: Road-wheel angle of a steering command of 1.0 (commands are in [-1, 1]).
    max_wheel_angle_rad: float = 0.45
    #: Fastest the road wheels turn, rad/s.
    steering_rate_rad_s: float = 0.8
    speed_m_s: float = 8.0
    speed_gain: float = 0.8
    #: Lateral offset of the lane the vehicle drives in (right lane: negative).
    lane_offset_m: float = -1.75


#: Deceleration of a vehicle braking to a stand, m/s^2.
BRAKING_M_S2 = 2.5


@dataclass
class VehicleState:
    x: float
    y: float
    yaw: float
    speed: float
    wheel_angle: float = 0.0
    s_hint: float = 0.0


def step(
    state: VehicleState,
    command: float,
    dt: float,
    config: VehicleConfig,
    grip: float = 1.0,
    push_m_s: float = 0.0,
    stopping: bool = False,
) -> None:
    """Advance ``state`` by ``dt`` seconds under a steering command in [-1, 1].

    The wheels slew toward the commanded angle at most ``steering_rate_rad_s``; ``grip`` below
    1 makes the vehicle turn less than its wheels say (a slippery road); ``push_m_s`` moves it
    sideways (to its left when positive) without turning it, as a crosswind does, in
    proportion to its speed (a standing vehicle is not blown along). ``stopping``: it brakes
    at ``BRAKING_M_S2`` to a stand and stays there.
    """
    target = max(-1.0, min(1.0, command)) * config.max_wheel_angle_rad
    max_change = config.steering_rate_rad_s * dt
    state.wheel_angle += max(-max_change, min(max_change, target - state.wheel_angle))
    if stopping:
        state.speed = max(0.0, state.speed - BRAKING_M_S2 * dt)
    else:
        state.speed += config.speed_gain * (config.speed_m_s - state.speed) * dt
    push_m_s *= min(1.0, state.speed / config.speed_m_s)
    yaw_rate = state.speed * math.tan(state.wheel_angle) * grip / config.wheelbase_m
    state.x += (state.speed * math.cos(state.yaw) - push_m_s * math.sin(state.yaw)) * dt
    state.y += (state.speed * math.sin(state.yaw) + push_m_s * math.cos(state.yaw)) * dt
    state.yaw += yaw_rate * dt
    state.s_hint += state.speed * dt


@dataclass(frozen=True)
class PurePursuit:
    """Steers toward a point on the lane centre a speed-dependent distance ahead."""

    lookahead_s: float = 0.9
    min_lookahead_m: float = 5.0

    def command(self, state: VehicleState, road: Road, config: VehicleConfig) -> float:
        """The steering command in [-1, 1]; positive turns left."""
        s_now, _ = road.project(state.x, state.y, state.s_hint)
        state.s_hint = s_now
        lookahead = max(self.min_lookahead_m, self.lookahead_s * state.speed)
        cx, cy, heading = road.at(s_now + lookahead)
        # The target is on the lane centre, offset from the road centreline.
        tx = float(cx) - config.lane_offset_m * math.sin(float(heading))
        ty = float(cy) + config.lane_offset_m * math.cos(float(heading))
        alpha = math.atan2(ty - state.y, tx - state.x) - state.yaw
        distance = math.hypot(tx - state.x, ty - state.y)
        wheel = math.atan2(2.0 * config.wheelbase_m * math.sin(alpha), distance)
        return max(-1.0, min(1.0, wheel / config.max_wheel_angle_rad))
