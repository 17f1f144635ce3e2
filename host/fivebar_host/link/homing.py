"""Homing against the mechanical stops: :func:`home` (``fivebar-host home --port P``).

Where the logic lives: the device homes one joint per ``Home`` message by itself (state HOMING,
``firmware/core/include/fivebar/homing.h``): it moves the joint's setpoint slowly towards the
stop with the duty held low, takes the stop where the current reaches ``detect`` without a
count change for ``still`` ticks, gives the joint there the stop's count (the stop's angle
through the encoder map), backs off to the back-off angle and holds.  The stop is latched in
the tick that sees it, which a host behind a USB link could not do.  This module only turns
the physical choices (stop angle and side from the design file, speed in deg/s, current in A)
into the message's counts, ticks and duty, sends the one ``Home`` (both joints, in order), and
waits for both stops and HOLD.

After both joints the device is zeroed (``Status.zeroed``) and HOLDs at the back-off pose,
by default the design's start pose (theta1o, theta2o): a trajectory that starts there can be
started from HOLD at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import FivebarError, InputError
from ..mechanism.gravity import load_plant_params, motor_constants
from ..mechanism.stops import HomingStops, default_stops
from ..protocol import messages as M
from .client import CommandRefused, Device, DeviceFault, LinkError
from .config import DeviceConfig

__all__ = ["HomingError", "HomingParams", "JointHomed", "HomingResult", "home_message", "home",
           "DEFAULT_SPEED_DEG_S", "DEFAULT_CURRENT_A", "DEFAULT_DETECT_FRACTION", "DEFAULT_STILL_S"]

#: homing speed: slow enough that the link meets its stop gently (the stop's spring takes
#: the joint's kinetic energy in a fraction of a count) and fast enough for a 90 deg sweep in 18 s
DEFAULT_SPEED_DEG_S = 5.0
#: the push's current bound: above what gravity and the gearbox's friction need anywhere in the
#: working range (the plant's gravity hold peaks at about 0.1 N*m = 1.0 A, the Coulomb loss at
#: 0.025 N*m = 0.25 A), well under the firmware's 4.5 A limit and the motor's ~2 A continuous
#: rating, so the stop (and a finger, if one were in the thimble) sees at most ~0.2 N*m
DEFAULT_CURRENT_A = 2.0
#: the stop is the current at this share of the bound with no count change: a moving joint
#: against gravity draws up to ~1.3 A, a joint pressing its stop the whole bound
DEFAULT_DETECT_FRACTION = 0.8
#: ... for this long: three times the count interval at the default speed (one count every
#: 44 ms at 5 deg/s, 4.54 counts/deg), so the stick-slip of a slow joint is not a stop
DEFAULT_STILL_S = 0.15
#: the sweep that must find the stop: more than any joint's travel between its stops
DEFAULT_MAX_TRAVEL_DEG = 150.0
#: a stop counts only after the joint has moved this far since its seek began (a joint that
#: cannot move, or only takes up its gearbox's backlash, is not at its stop): the firmware's
#: former fixed 4 counts with the 34:1 gearmotor (0.88 deg), sent in the motor's counts
DEFAULT_MIN_TRAVEL_DEG = 0.9
#: ... and never fewer counts than that (a coarser encoder's single count is its quantization)
MIN_TRAVEL_MIN_COUNTS = 4


class HomingError(FivebarError):
    """Homing did not find a stop, or the device refused or faulted."""


@dataclass(frozen=True)
class HomingParams:
    """The physical homing choices (units in the names)."""

    speed_deg_s: float = DEFAULT_SPEED_DEG_S
    current_A: float = DEFAULT_CURRENT_A
    detect_fraction: float = DEFAULT_DETECT_FRACTION
    still_s: float = DEFAULT_STILL_S
    max_travel_deg: float = DEFAULT_MAX_TRAVEL_DEG
    min_travel_deg: float = DEFAULT_MIN_TRAVEL_DEG

    def __post_init__(self) -> None:
        for name in ("speed_deg_s", "current_A", "detect_fraction", "still_s", "max_travel_deg",
                     "min_travel_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"homing: {name} must be a positive number, got {v!r}")
        if self.detect_fraction >= 1.0:
            raise InputError(f"homing: detect_fraction must be below 1 (the push never exceeds its bound), "
                             f"got {self.detect_fraction!r}")


@dataclass
class JointHomed:
    """What one joint's homing did."""

    joint: int
    stop_deg: float
    stop_count: int          # the count the stop was given
    count_before: int        # the count the joint read at the stop before (the old reference)
    backoff_count: int
    ticks: int               # device ticks from the previous joint's stop (or Home) to this one's

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class HomingResult:
    joints: list[JointHomed] = field(default_factory=list)
    zeroed: bool = False
    pos: list[int] = field(default_factory=list)   # counts after homing (Status)
    state: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"joints": [j.to_dict() for j in self.joints], "zeroed": self.zeroed, "pos": self.pos,
                "state": self.state}


def home_message(config: DeviceConfig | None = None, stops: HomingStops | None = None,
                 backoff_deg: tuple[float, float] | None = None, params: HomingParams | None = None,
                 plant: Mapping[str, float] | None = None, tick_hz: int = 1000) -> M.Home:
    """The ``Home`` message for the device's encoder map ``config`` (one message homes both joints,
    ``stops.order[0]`` first).

    ``backoff_deg``: where each joint goes after its stop (default: the encoder map's zero pose,
    i.e. the design's start pose).  The duty bound is ``current_A`` through the motor's circuit
    resistance (winding at ambient plus the driver's on-resistance, plant_params.json) plus the
    back-emf at the homing speed.  The stop's minimum travel is ``min_travel_deg`` in the encoder's
    counts (at least MIN_TRAVEL_MIN_COUNTS)."""
    cfg = config or DeviceConfig()
    st = stops or default_stops()
    hp = params or HomingParams()
    if len(st.order) != 2:
        raise InputError(f"homing: the device homes both joints, so order must name 0 and 1, got {st.order!r}")
    prm = dict(plant) if plant is not None else load_plant_params()
    back = tuple(float(v) for v in (backoff_deg if backoff_deg is not None else cfg.zero_deg))
    if len(back) != 2 or not all(math.isfinite(v) for v in back):
        raise InputError(f"homing: backoff_deg must be two finite angles, got {backoff_deg!r}")
    stop_c = cfg.deg_to_counts(list(st.stop_deg))
    back_c = cfg.deg_to_counts(list(back))
    cpd = cfg.counts_per_deg
    mc = motor_constants(prm)
    r_ohm = mc.R_ohm + prm.get("driver_ron_ohm", 0.0)
    bemf_V = mc.k_V_s * mc.N * math.radians(hp.speed_deg_s)
    duty = round((hp.current_A * r_ohm + bemf_V) / mc.supply_V * 1024)
    if not 1 <= duty <= 400:
        raise InputError(f"homing: current {hp.current_A:g} A needs duty {duty}, outside 1..400 "
                         f"(the firmware's homing bound stays under its stall checks)")
    counts_per_tick = hp.speed_deg_s * cpd / tick_hz
    still_ticks = round(hp.still_s * tick_hz)
    if still_ticks * counts_per_tick < 2.0:
        raise InputError(f"homing: still_s {hp.still_s:g} s is under two counts of travel at "
                         f"{hp.speed_deg_s:g} deg/s: a slow joint would be taken for a stop")
    max_ticks = round(hp.max_travel_deg / hp.speed_deg_s * tick_hz)
    if not 1 <= max_ticks <= 0xFFFF or not 1 <= still_ticks <= 0xFFFF:
        raise InputError(f"homing: {hp.max_travel_deg:g} deg at {hp.speed_deg_s:g} deg/s is "
                         f"{max_ticks} ticks, outside 1..65535 (speed up or shorten the sweep)")
    min_travel = max(MIN_TRAVEL_MIN_COUNTS, round(hp.min_travel_deg * cpd))
    if min_travel > 0xFFFF:
        raise InputError(f"homing: min_travel_deg {hp.min_travel_deg:g} is {min_travel} counts, over 65535")
    # counts grow with the angle when the encoder sign is +1
    steps = [st.direction(j) * int(cfg.encoder_sign[j]) * max(1, round(counts_per_tick * 65536)) for j in (0, 1)]
    return M.Home(first_joint=int(st.order[0]), step_q16=[int(v) for v in steps], duty_limit=int(duty),
                  detect_ma=int(round(hp.detect_fraction * hp.current_A * 1000)),
                  still_ticks=int(still_ticks),
                  stop_count=[int(round(float(v))) for v in stop_c],
                  backoff_count=[int(round(float(v))) for v in back_c], max_ticks=int(max_ticks),
                  min_travel=int(min_travel))


def _wait_homed(dev: Device, start_events: int, timeout_s: float) -> tuple[dict[int, tuple[int, int]], int]:
    """{joint: (count before, tick)} of the two HOMED events and the tick of HOLD; HomingError
    otherwise."""
    end = dev.clock.now_s() + timeout_s
    seen = start_events
    homed: dict[int, tuple[int, int]] = {}
    while True:
        evs = list(dev.events)
        new, seen = evs[seen:] if len(evs) >= seen else evs, len(evs)
        for ev, _ in new:
            if ev.kind == M.EventKind.HOMING_FAILED:
                why = {1: "no stop within the sweep", 2: "stopped by Stop"}.get(ev.value, f"code {ev.value}")
                raise HomingError(f"homing joint {ev.joint} failed: {why}")
            if ev.kind == M.EventKind.FAULT:
                raise HomingError("homing: device fault "
                                  f"{','.join(f.name for f in M.Fault if ev.fault & f) or ev.fault}")
            if ev.kind == M.EventKind.HOMED:
                homed[int(ev.joint)] = (int(ev.value), int(ev.tick))
            if len(homed) == 2 and ev.kind == M.EventKind.STATE_CHANGE and ev.state == M.State.HOLD:
                return homed, int(ev.tick)
        if dev.clock.now_s() >= end:
            raise HomingError(f"homing: not done within {timeout_s:g} s")
        dev.poll(0.02)


def home(device: Device, design: Any = None, *, config: DeviceConfig | None = None,
         stops: HomingStops | None = None, backoff_deg: tuple[float, float] | None = None,
         params: HomingParams | None = None, configure: bool = False) -> HomingResult:
    """Home both joints of ``device`` against their mechanical stops; returns what happened.

    ``design``: a :class:`fivebar_host.mechanism.design.Design` (its start pose is the default
    back-off pose) or None; ``stops``: the stops (default: the design file's, else the plant's,
    see :mod:`fivebar_host.mechanism.stops`); ``config``: the device's encoder map (default
    ``DeviceConfig()``, sent first if ``configure``).  The device must be DISARMED (motors off).
    The calling thread sends the heartbeats.  Raises HomingError if a joint finds no stop, the
    device faults or refuses."""
    cfg = config or DeviceConfig()
    if backoff_deg is None and design is not None and hasattr(design, "start_deg"):
        backoff_deg = tuple(design.start_deg)
    msg = home_message(cfg, stops, backoff_deg, params)
    hp = params or HomingParams()
    st = stops or default_stops()
    device.take_heartbeat()
    if configure:
        device.configure(cfg)
    n0 = len(device.events)
    try:
        device.command_when_ready(msg, poll_s=0.01)   # BUSY while the current-sense zero is taken (~17 ms)
    except CommandRefused as exc:
        raise HomingError(f"homing: {exc}") from None
    t0 = device.last_telemetry.tick if device.last_telemetry is not None else 0
    sweep_s = hp.max_travel_deg / hp.speed_deg_s
    try:
        homed, t_end = _wait_homed(device, n0, timeout_s=4.0 * sweep_s + 10.0)
    except (DeviceFault, LinkError) as exc:
        raise HomingError(f"homing: {exc}") from None
    result = HomingResult()
    t_prev = t0
    for j in st.order:
        before, t_j = homed[j]
        result.joints.append(JointHomed(joint=int(j), stop_deg=float(st.stop_deg[j]),
                                        stop_count=int(msg.stop_count[j]), count_before=before,
                                        backoff_count=int(msg.backoff_count[j]),
                                        ticks=int((t_j - t_prev) & 0xFFFFFFFF)))
        t_prev = t_j
    s = device.status()
    result.zeroed = bool(s["zeroed"])
    result.pos = [int(v) for v in s["pos"]]
    result.state = str(s["state"])
    return result
