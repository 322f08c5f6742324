"""Run a simulated drive and write it as a real log plus its ``.truth.json`` sidecar."""

from __future__ import annotations

import heapq
import json
import math
import shutil
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from anomon_forensics.errors import UsageError
from anomon_forensics.folders import atomic_file, staging_for
from anomon_forensics.writers import LogWriter, stamp

from .dither import Dither
from .render import CameraConfig, Renderer, random_look
from .road import Road, RoadConfig, generate_road
from .scenarios import SCENARIOS, Faults, FaultSet, parse_scenario, place_fault
from .variants import Variant, variant
from .vehicle import BRAKING_M_S2, PurePursuit, VehicleConfig, VehicleState, step

#: Log times start here (2023-11-14T22:13:20Z), so stamps look like a real recording's.
T0_NS = 1_700_000_000_000_000_000
CAMERA_TOPIC = "/camera/image/compressed"
RAW_CAMERA_TOPIC = "/camera/image_raw"
STEERING_TOPIC = "/vehicle/cmd"
ENVIRONMENTS = ("road", "corridor")
LOG_FORMATS = {"mcap": "mcap", "ros1": "ros1", "ros2": "ros2"}
#: The types a drive's speed topic (``SimConfig.speed_topic``) may have.
SPEED_TYPES = ("std_msgs/msg/Float64", "nav_msgs/msg/Odometry")


@dataclass(frozen=True)
class Environment:
    road: RoadConfig
    vehicle: VehicleConfig
    camera_height_m: float
    max_range_m: float


def environment_preset(name: str) -> Environment:
    """Outdoor road (a car) or indoor corridor (a small ground robot, as in the paper)."""
    if name == "corridor":
        return Environment(
            road=RoadConfig(
                lane_width_m=2.4,
                lanes=1,
                straight_m=(12.0, 35.0),
                bend_m=(10.0, 20.0),
                radius_m=(6.0, 12.0),
                transition_m=3.0,
            ),
            vehicle=VehicleConfig(
                wheelbase_m=0.6, max_wheel_angle_rad=0.5, speed_m_s=2.0, lane_offset_m=0.0
            ),
            camera_height_m=0.5,
            max_range_m=40.0,
        )
    if name != "road":
        raise UsageError(f"--environment must be one of {', '.join(ENVIRONMENTS)}, not {name!r}")
    return Environment(RoadConfig(), VehicleConfig(), 1.4, 90.0)


@dataclass(frozen=True)
class SimConfig:
    scenario: str = "nominal"
    seconds: float = 60.0
    seed: int = 0
    environment: str = "road"
    #: Camera rate and image size; None: the vehicle variant's (20 Hz, 320x240 for sedan).
    camera_hz: float | None = None
    steering_hz: float = 50.0
    width: int | None = None
    height: int | None = None
    #: The vehicle and camera variant (``variants.py``).
    vehicle: str = "sedan"
    fault_duration_s: float = 2.0
    raw: bool = False
    jpeg_quality: int = 90
    #: Camera topic name (default /camera/image/compressed, or /camera/image_raw with raw).
    camera_topic: str | None = None
    #: Amplitude (m/s of sideways drift) of the slowly varying crosswind that nominal driving
    #: corrects; it is environmental, not a fault. It moves the vehicle, never its wheels, so
    #: the vehicle still does what its commands say.
    disturbance: float = 0.3
    #: Peak sideways speed of the occasional gusts, m/s (0 turns them off).
    gust: float = 2.5
    #: Largest random offset of the controller's commands while they are dithered (0: no
    #: dither); see ``dither.py``. Recorded and executed alike: nominal for SFAM, not CFAM.
    dither: float = 0.0
    #: Seconds the vehicle stands still around the drive's middle, braking to a stand first
    #: and driving on after (0: it never stops). Nominal driving, as at a junction.
    stop_s: float = 0.0
    #: A topic of its own for the vehicle's speed (``std_msgs/Float64``, with each command),
    #: the steering message then carrying a speed of 0, as a steering-only command does
    #: (None: the speed is in the steering message).
    speed_topic: str | None = None
    #: The speed topic's type: one of :data:`SPEED_TYPES` (a plain number, or odometry with
    #: the vehicle's pose and motion, as a real vehicle's localisation publishes it).
    speed_type: str = "std_msgs/msg/Float64"
    #: Standard deviation of the camera and steering clocks' jitter, seconds.
    camera_jitter_s: float = 0.0015
    steering_jitter_s: float = 0.0005

    def resolved(self) -> SimConfig:
        """This configuration with the vehicle variant's camera rate and size filled in."""
        try:
            chosen = variant(self.vehicle)
        except ValueError as err:
            raise UsageError(str(err)) from None
        return replace(
            self,
            camera_hz=chosen.camera_hz if self.camera_hz is None else self.camera_hz,
            width=chosen.width if self.width is None else self.width,
            height=chosen.height if self.height is None else self.height,
        )

    def check(self) -> None:
        try:
            parse_scenario(self.scenario)
            variant(self.vehicle)
        except ValueError as err:
            raise UsageError(str(err)) from None
        if not 2.0 <= self.seconds <= 36_000:
            raise UsageError("--seconds must be between 2 and 36000")
        if (self.camera_hz is not None and self.camera_hz <= 0) or self.steering_hz <= 0:
            raise UsageError("rates must be positive")
        if (self.width or 16) < 16 or (self.height or 16) < 16:
            raise UsageError("the image must be at least 16x16")
        if not 0.0 <= self.dither <= 1.0:
            raise UsageError("--dither must be between 0 and 1")
        if not 0.0 <= self.stop_s <= self.seconds / 2:
            raise UsageError("--stop-s must be between 0 and half of --seconds")
        if self.speed_type not in SPEED_TYPES:
            raise UsageError(f"the speed topic's type must be one of {', '.join(SPEED_TYPES)}")


@dataclass
class FrameTruth:
    stamp_ns: list[int] = field(default_factory=list)
    recorded: list[float] = field(default_factory=list)
    #: What the nominal controller commanded in the same state, before any controller fault
    #: (dither included): the command a controller-fault monitor should find.
    intended: list[float] = field(default_factory=list)
    executed: list[float] = field(default_factory=list)
    wheel: list[float] = field(default_factory=list)
    lateral_offset_m: list[float] = field(default_factory=list)
    curvature: list[float] = field(default_factory=list)
    in_fault: list[bool] = field(default_factory=list)
    fault_kind: list[str] = field(default_factory=list)
    speed_m_s: list[float] = field(default_factory=list)


@dataclass
class Stop:
    """A stand of ``seconds`` from the moment the vehicle, braking from ``brake_at_s`` on,
    first stands still (``seconds`` 0: no stop)."""

    brake_at_s: float
    seconds: float
    stood_at_s: float | None = None

    def stopping(self, now: float, speed: float) -> bool:
        if self.seconds <= 0 or now < self.brake_at_s:
            return False
        if self.stood_at_s is None and speed <= 0.0:
            self.stood_at_s = now
        return self.stood_at_s is None or now < self.stood_at_s + self.seconds


def _speed_message(
    msgtype: str, state: VehicleState, vehicle: VehicleConfig, stamp_ns: int
) -> dict[str, Any]:
    """The speed topic's message: the speed alone, or odometry (the pose in the road's
    frame, the motion in the vehicle's)."""
    if msgtype != "nav_msgs/msg/Odometry":
        return {"data": state.speed}
    yaw_rate = state.speed * math.tan(state.wheel_angle) / vehicle.wheelbase_m
    still = {"x": 0.0, "y": 0.0, "z": 0.0}
    return {
        "header": {"stamp": stamp(stamp_ns), "frame_id": "odom"},
        "child_frame_id": "base_link",
        "pose": {
            "pose": {
                "position": {"x": state.x, "y": state.y, "z": 0.0},
                "orientation": {
                    "x": 0.0,
                    "y": 0.0,
                    "z": math.sin(state.yaw / 2),
                    "w": math.cos(state.yaw / 2),
                },
            },
            "covariance": [0.0] * 36,
        },
        "twist": {
            "twist": {"linear": {**still, "x": state.speed}, "angular": {**still, "z": yaw_rate}},
            "covariance": [0.0] * 36,
        },
    }


def _apply_sensor_fault(
    fault: str | None, image: np.ndarray, frozen: np.ndarray | None, rng: np.random.Generator
) -> np.ndarray:
    if fault == "frozen-camera" and frozen is not None:
        return frozen
    if fault == "blackout":
        return rng.integers(0, 6, image.shape, dtype=np.uint8)
    if fault == "noise":
        noisy = image.astype(np.int16) + rng.normal(0, 55, image.shape).astype(np.int16)
        return np.clip(noisy, 0, 255).astype(np.uint8)
    return image


def _with_variant(env: Environment, chosen: Variant) -> Environment:
    """The road environment as the variant's vehicle and camera see it (the corridor robot
    keeps its own)."""
    if chosen.name == "sedan" or env.road != RoadConfig():
        return env
    return replace(
        env, vehicle=chosen.vehicle_config(env.vehicle), camera_height_m=chosen.mount_height_m
    )


def output_paths(out: Path, fmt: str) -> tuple[Path, Path]:
    """The log path (``.bag`` added for ROS 1 when missing) and its truth sidecar."""
    if fmt == "ros1" and out.suffix != ".bag":
        out = out.with_suffix(".bag")
    return out, out.with_name(out.name + ".truth.json")


def _road_with_faults(config: SimConfig, env: Environment) -> tuple[Road, FaultSet]:
    """The seed's road, or the first of its deterministic successors with a place for every
    fault; several faults get consecutive, separate parts of the drive."""
    speed = env.vehicle.speed_m_s
    length = speed * config.seconds + 100.0
    parts = [p for p in parse_scenario(config.scenario) if p != "nominal"]
    begin, end = max(6.0, config.seconds * 0.25), config.seconds - config.fault_duration_s - 4.0
    share = (end - begin) / max(1, len(parts))
    for attempt in range(64):
        road = generate_road(length, config.seed + 7919 * attempt, env.road)
        faults = []
        try:
            for index, part in enumerate(parts):
                between = (
                    begin + index * share,
                    begin
                    + (index + 1) * share
                    - (config.fault_duration_s + 4.0 if index + 1 < len(parts) else 0.0),
                )
                start = place_fault(
                    part,
                    road,
                    speed,
                    config.seconds,
                    config.fault_duration_s,
                    config.seed + index,
                    between,
                )
                faults.append(Faults(part, start, config.fault_duration_s))
        except ValueError:
            continue
        return road, FaultSet(faults)
    raise UsageError(
        f"a {config.seconds:g} s drive is too short for a {config.scenario} fault; "
        "use a longer --seconds"
    )


def simulate(out: Path, config: SimConfig, fmt: str = "mcap") -> dict[str, Any]:
    """Simulate a drive, write the log at ``out`` and the truth beside it; return the truth.

    The log is written under a temporary name and renamed into place when complete.
    """
    config.check()
    config = config.resolved()
    if fmt not in LOG_FORMATS:
        raise UsageError(f"--format must be one of {', '.join(LOG_FORMATS)}, not {fmt!r}")
    out, truth_path = output_paths(out, fmt)
    for path in (out, truth_path):
        if path.exists() or path.is_symlink():
            raise UsageError(f"{path} already exists; remove it or choose another path")
    if not out.parent.is_dir():
        raise UsageError(f"{out.parent} is not a folder")
    chosen = variant(config.vehicle)
    env = _with_variant(environment_preset(config.environment), chosen)
    speed = env.vehicle.speed_m_s
    road, faults = _road_with_faults(config, env)
    rng = np.random.default_rng(config.seed)
    look = random_look(rng, config.environment)
    if chosen.name != "sedan":  # its own generator: the default vehicle's drives stay the same
        look = chosen.restyle(look, np.random.default_rng([config.seed, 1]))
    assert config.width is not None
    assert config.height is not None
    camera = CameraConfig(
        width=config.width,
        height=config.height,
        hfov_deg=chosen.hfov_deg,
        mount_height_m=env.camera_height_m,
        pitch_deg=chosen.pitch_deg,
        max_range_m=env.max_range_m,
    )
    renderer = Renderer(road, camera, look, config.seed, config.environment)
    controller = chosen.controller()
    x0, y0, h0 = (float(v) for v in road.at(0.0))
    lane = env.vehicle.lane_offset_m
    state = VehicleState(
        x=x0 - lane * math.sin(h0), y=y0 + lane * math.cos(h0), yaw=h0, speed=speed
    )

    staging = staging_for(out)
    tmp = staging / out.name  # the final name, so a ROS 2 bag's storage files match it
    writer_format = {"mcap": "mcap", "ros1": "ros1", "ros2": "ros2"}[fmt]
    truth = FrameTruth()
    camera_topic = config.camera_topic or (RAW_CAMERA_TOPIC if config.raw else CAMERA_TOPIC)
    try:
        with LogWriter(tmp, writer_format) as writer:  # type: ignore[arg-type]
            writer.add_topic(
                camera_topic,
                "sensor_msgs/msg/Image" if config.raw else "sensor_msgs/msg/CompressedImage",
            )
            writer.add_topic(STEERING_TOPIC, "ackermann_msgs/msg/AckermannDriveStamped")
            if config.speed_topic is not None:
                writer.add_topic(config.speed_topic, config.speed_type)
            _run(
                config,
                road,
                env,
                state,
                controller,
                faults,
                renderer,
                rng,
                writer,
                truth,
                camera_topic,
                chosen.steering_scale,
            )
        tmp.rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    parts = parse_scenario(config.scenario)
    monitors = sorted({m for part in parts for m in SCENARIOS[part][1]})
    classes = "+".join(dict.fromkeys(SCENARIOS[part][0] for part in parts))
    intervals = [
        {
            "kind": fault.scenario,
            "fault_class": SCENARIOS[fault.scenario][0],
            "start_ns": T0_NS + int(fault.window.start_s * 1e9),
            "end_ns": T0_NS + int(fault.window.end_s * 1e9),
            "start_s": fault.window.start_s,
            "end_s": fault.window.end_s,
            "monitors": list(SCENARIOS[fault.scenario][1]),
        }
        for fault in faults.faults
        if fault.window is not None
    ]
    record: dict[str, Any] = {
        "schema_version": 1,
        "scenario": config.scenario,
        "fault_class": classes,
        "seed": config.seed,
        "environment": config.environment,
        "log": out.name,
        "format": fmt,
        "camera_topic": camera_topic,
        "steering_topic": STEERING_TOPIC,
        "steering_field": "drive.steering_angle",
        "vehicle_variant": chosen.as_dict(),
        "monitors": monitors,
        "fault_intervals": intervals,
        "config": asdict(config),
        "vehicle": asdict(env.vehicle),
        "frames": asdict(truth),
    }
    with atomic_file(truth_path) as tmp_truth:
        tmp_truth.write_text(json.dumps(record, indent=1))
    return record


def _run(
    config: SimConfig,
    road: Any,
    env: Environment,
    state: VehicleState,
    controller: PurePursuit,
    faults: FaultSet,
    renderer: Renderer,
    rng: np.random.Generator,
    writer: LogWriter,
    truth: FrameTruth,
    camera_topic: str,
    steering_scale: float = 1.0,
) -> None:
    """The event loop: physics between camera and controller ticks, in time order. The
    recorded steering is the normalised command times ``steering_scale``."""
    vehicle = env.vehicle
    physics_dt = 0.005
    events: list[tuple[float, int, str]] = []
    assert config.camera_hz is not None
    n_camera = int(config.seconds * config.camera_hz)
    n_steering = int(config.seconds * config.steering_hz)
    camera_phase = 0.0113  # the two clocks are not in phase
    for i in range(n_camera):
        t = camera_phase + i / config.camera_hz + rng.normal(0, config.camera_jitter_s)
        events.append((t, i, "camera"))
    for k in range(n_steering):
        t = k / config.steering_hz + abs(rng.normal(0, config.steering_jitter_s))
        events.append((t, k, "steering"))
    heapq.heapify(events)
    # A smooth disturbance from a few incommensurate sinusoids (periods of 3 to 17 s).
    periods = rng.uniform(3.0, 17.0, 4)
    phases = rng.uniform(0, 2 * math.pi, 4)

    # Occasional gusts (every 12-30 s, 1.2 s long) push the vehicle well off its lane centre,
    # so that nominal driving also shows the controller recovering.
    gusts: list[tuple[float, float]] = []
    gust_at = float(rng.uniform(4.0, 12.0))
    while gust_at < config.seconds:
        gusts.append((gust_at, float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0))))
        gust_at += float(rng.uniform(12.0, 30.0))

    def disturbance(at: float) -> float:
        waves = sum(
            math.sin(2 * math.pi * at / p + f) for p, f in zip(periods, phases, strict=True)
        )
        value = config.disturbance * waves / 2.0
        for start, strength in gusts:
            if start <= at < start + 1.2:
                value += config.gust * strength * math.sin(math.pi * (at - start) / 1.2) ** 2
        return value

    dither = Dither(config.dither, config.seconds, config.seed)
    # Braking from cruising speed first, the stand is centred on the drive's middle.
    braking_s = vehicle.speed_m_s / BRAKING_M_S2
    stop = Stop(max(0.0, (config.seconds - config.stop_s) / 2 - braking_s), config.stop_s)
    now = 0.0
    published = 0.0
    intended = 0.0
    executed = 0.0
    frozen: np.ndarray | None = None
    encode = [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality]
    while events:
        t, _, kind = heapq.heappop(events)
        while now < t:
            dt = min(physics_dt, t - now)
            stopping = stop.stopping(now, state.speed)
            step(state, executed, dt, vehicle, faults.grip_at(now), disturbance(now), stopping)
            now += dt
        s_now, lateral = road.project(state.x, state.y, state.s_hint)
        faults.update(t, s_now, state.wheel_angle / vehicle.max_wheel_angle_rad)
        stamp_ns = T0_NS + round(t * 1e9)
        if kind == "steering":
            intended = dither.command(t, controller.command(state, road, vehicle))
            published = faults.controller_output(t, intended)
            executed = faults.actuator(t, published)
            message = {
                "header": {"stamp": stamp(stamp_ns), "frame_id": "base_link"},
                "drive": {
                    "steering_angle": published * steering_scale,
                    "speed": 0.0 if config.speed_topic else state.speed,
                },
            }
            writer.write(STEERING_TOPIC, stamp_ns + 400_000, message)
            if config.speed_topic is not None:
                speed = _speed_message(config.speed_type, state, vehicle, stamp_ns)
                writer.write(config.speed_topic, stamp_ns + 400_000, speed)
            continue
        image = renderer.render(state.x, state.y, state.yaw, s_now, t)
        fault = faults.camera(t)
        if fault is None:
            frozen = image
        image = _apply_sensor_fault(fault, image, frozen, rng)
        header = {"stamp": stamp(stamp_ns), "frame_id": "camera"}
        if config.raw:
            body: dict[str, Any] = {
                "height": image.shape[0],
                "width": image.shape[1],
                "encoding": "rgb8",
                "step": image.shape[1] * 3,
                "data": image.tobytes(),
            }
        else:
            ok, buffer = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), encode)
            assert ok
            body = {"format": "jpeg", "data": buffer.tobytes()}
        writer.write(camera_topic, stamp_ns + 4_000_000, {"header": header, **body})
        truth.stamp_ns.append(stamp_ns)
        truth.recorded.append(published)
        truth.intended.append(intended)
        truth.executed.append(executed * faults.grip_at(t))
        truth.wheel.append(state.wheel_angle / vehicle.max_wheel_angle_rad)
        truth.lateral_offset_m.append(lateral - vehicle.lane_offset_m)
        truth.curvature.append(float(road.curvature_at(s_now)))
        kind = faults.active_kind(t)
        truth.in_fault.append(bool(kind))
        truth.fault_kind.append(kind)
        truth.speed_m_s.append(state.speed)
