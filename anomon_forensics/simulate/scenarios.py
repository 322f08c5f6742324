"""Scenarios: where each fault goes on the road, and what it does while it lasts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .road import Road

#: Scenario name -> (fault class, monitors that should fire).
SCENARIOS: dict[str, tuple[str, tuple[str, ...]]] = {
    "nominal": ("none", ()),
    "late-right": ("controller", ("cfam",)),
    "early-left": ("controller", ("cfam",)),
    "stale-command": ("controller", ("cfam",)),
    "actuator-stuck": ("system", ("sfam",)),
    "actuator-bias": ("system", ("sfam",)),
    "low-friction": ("system", ("sfam",)),
    "frozen-camera": ("sensor", ("sensor",)),
    "blackout": ("sensor", ("sensor",)),
    "noise": ("sensor", ("sensor",)),
}

#: Where a fault placed on a bend's entry starts, relative to the bend (m).
BEND_ENTRY_LEAD_M = -4.0
#: How far before a bend's end a fault placed on its exit starts (m): the controller is
#: still turning there, and the fault's window reaches into the road after the bend.
BEND_EXIT_LEAD_M = 8.0

#: Where on the road each fault is placed.
PLACEMENT = {
    "late-right": "right",
    "early-left": "straight",
    "stale-command": "bend-exit",
    "actuator-stuck": "bend-entry",
    "actuator-bias": "straight",
    "low-friction": "bend",
    "frozen-camera": "bend",
    "blackout": "any",
    "noise": "any",
}


@dataclass(frozen=True)
class FaultWindow:
    """A fault active from ``start_s`` to ``end_s`` seconds of drive time."""

    start_s: float
    end_s: float

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


@dataclass
class Faults:
    """How a scenario alters the command chain and the camera.

    The fault starts when the vehicle reaches ``start_m`` metres of road and lasts
    ``duration_s`` seconds; ``window`` is set then.
    """

    scenario: str
    start_m: float | None
    duration_s: float
    window: FaultWindow | None = None
    early_left_command: float = 0.3
    bias: float = 0.3
    grip: float = 0.35
    stuck_at: float = 0.0
    #: The command a ``stale-command`` fault keeps publishing: the one the controller computed
    #: as the fault began (a controller that stopped updating its output then).
    held_command: float | None = None

    def update(self, t: float, s_m: float, wheel_command: float) -> None:
        """Open the window once the vehicle reaches the fault's place on the road."""
        if self.window is None and self.start_m is not None and s_m >= self.start_m:
            self.window = FaultWindow(t, t + self.duration_s)
            self.stuck_at = wheel_command

    def _on(self, t: float) -> bool:
        return self.window is not None and self.window.active(t)

    def controller_output(self, t: float, good: float) -> float:
        """The command the controller publishes (and the log records)."""
        if not self._on(t):
            return good
        if self.scenario == "late-right":
            return 0.0
        if self.scenario == "early-left":
            return self.early_left_command
        if self.scenario == "stale-command":
            if self.held_command is None:
                self.held_command = good
            return self.held_command
        return good

    def actuator(self, t: float, published: float) -> float:
        """The command the wheels execute, given the published one."""
        if not self._on(t):
            return published
        if self.scenario == "actuator-stuck":
            return self.stuck_at
        if self.scenario == "actuator-bias":
            return float(np.clip(published + self.bias, -1, 1))
        return published

    def grip_at(self, t: float) -> float:
        return self.grip if self.scenario == "low-friction" and self._on(t) else 1.0

    def camera(self, t: float) -> str | None:
        """The sensor fault in effect, if any: ``frozen-camera``, ``blackout`` or ``noise``."""
        if self.scenario in ("frozen-camera", "blackout", "noise") and self._on(t):
            return self.scenario
        return None


def place_fault(
    scenario: str,
    road: Road,
    speed_m_s: float,
    seconds: float,
    duration_s: float,
    seed: int,
    between_s: tuple[float, float] | None = None,
) -> float | None:
    """The arc length (m) where the fault starts, on a stretch of road where it matters.

    Right bends for ``late-right``, straights for ``early-left``, a bend's last metres for
    ``stale-command`` (a command frozen while turning), any bend for the faults that matter in
    turns. The fault starts a little into the stretch, after the first quarter of
    the drive (or within ``between_s``), and leaves time to show the aftermath.
    """
    if scenario == "nominal":
        return None
    where = PLACEMENT[scenario]
    rng = np.random.default_rng(seed + 104729)
    first, last = between_s or (max(6.0, seconds * 0.25), seconds - duration_s - 4.0)
    earliest, latest = first * speed_m_s, last * speed_m_s
    candidates = []
    for segment in road.segments:
        kind_ok = (
            where == "any"
            or segment.kind == where
            or (where in ("bend", "bend-entry", "bend-exit") and segment.kind in ("left", "right"))
        )
        if not kind_ok:
            continue
        # Metres into the stretch: curvature has ramped up, or the straight is settled; a
        # wheel that sticks on a bend's entry sticks before the turn-in.
        lead = BEND_ENTRY_LEAD_M if where == "bend-entry" else 12.0
        need = duration_s * speed_m_s * (0.6 if where != "straight" else 1.0)
        start_m = segment.start_m + lead
        if where == "bend-exit":  # well into a bend; the window runs on past its end
            need = 12.0 + BEND_EXIT_LEAD_M
            start_m = segment.end_m - BEND_EXIT_LEAD_M
        if segment.end_m - segment.start_m - lead < need:
            continue
        if earliest <= start_m <= latest:
            candidates.append(start_m)
    if not candidates:
        raise ValueError(
            f"no stretch of road fits a {scenario} fault in a {seconds:g} s drive; "
            "use a longer --seconds or another --seed"
        )
    return float(candidates[int(rng.integers(len(candidates)))])


COMMAND_CHAIN = ("late-right", "early-left", "stale-command", "actuator-stuck", "actuator-bias")


def parse_scenario(name: str) -> list[str]:
    """``late-right+actuator-stuck`` -> its parts; each must be a known scenario."""
    parts = [p.strip() for p in name.split("+") if p.strip()]
    unknown = [p for p in parts if p not in SCENARIOS]
    if not parts or unknown:
        raise ValueError(
            f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}, or join faults "
            "with '+' (late-right+actuator-stuck)"
        )
    if len(parts) > 1 and "nominal" in parts:
        raise ValueError("'nominal' cannot be combined with a fault")
    return parts


class FaultSet:
    """Several faults in one drive, each in its own window; the same interface as one."""

    def __init__(self, faults: list[Faults]) -> None:
        self.faults = faults
        self._tick_in_window = [False] * len(faults)

    def update(self, t: float, s_m: float, wheel_command: float) -> None:
        for fault in self.faults:
            fault.update(t, s_m, wheel_command)

    def controller_output(self, t: float, good: float) -> float:
        for fault in self.faults:
            good = fault.controller_output(t, good)
        return good

    def actuator(self, t: float, published: float) -> float:
        for index, fault in enumerate(self.faults):
            self._tick_in_window[index] = fault.window is not None and fault.window.active(t)
            published = fault.actuator(t, published)
        return published

    def grip_at(self, t: float) -> float:
        grip = 1.0
        for fault in self.faults:
            grip *= fault.grip_at(t)
        return grip

    def camera(self, t: float) -> str | None:
        for fault in self.faults:
            effect = fault.camera(t)
            if effect is not None:
                return effect
        return None

    def active_kind(self, t: float) -> str:
        """The fault a frame at ``t`` shows ('' for none). For faults of the command chain that
        is decided by the command in force (published at the last controller tick)."""
        for index, fault in enumerate(self.faults):
            if fault.scenario in COMMAND_CHAIN:
                if self._tick_in_window[index]:
                    return fault.scenario
            elif fault.window is not None and fault.window.active(t):
                return fault.scenario
        return ""
