"""Device configuration in physical units, with the paper's device as default, and its wire form.

Units on the host side: angles in degrees of the link, rates in degrees per second, duty as a
fraction of the supply voltage (1.0 = full).  The firmware works in encoder counts, ticks and
duty units of 1/1024; :meth:`DeviceConfig.to_fields` converts (docs/link.md gives the formulas).

Encoder map (docs/architecture.md): ``counts = sign * (theta_deg - zero_deg) * counts_per_rev / 360``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Mapping

import numpy as np

from ..errors import InputError
from ..protocol.messages import CURRENT_LIMIT_MA, PWM_LIMIT_DEFAULT

TICK_HZ = 1000
DUTY_FULL = 1024                       # firmware duty units for the full supply voltage
#: The duty limit the host sends unless told otherwise: the firmware's own default (the schema's
#: [power] pwm_limit_default, 800/1024 = 0.78125), never silently the full supply.
PWM_LIMIT_DEFAULT_DUTY = PWM_LIMIT_DEFAULT / DUTY_FULL
Q8 = 256
COUNTS_PER_REV = 48 * 34.014           # 48 CPR (x4) on the motor shaft x 34.014:1 gearbox = 1632.672
#: The firmware's stall / hold thresholds when Configure has not been sent (supervisor.h
#: kEncoderStallTravel, kEncoderHoldError), counts: sized for the 34:1 gearmotor (4.535 counts/deg:
#: 0.66 and 1.8 deg).  The host sends the same angles in the motor's counts, never fewer counts
#: than these: below them a coarser encoder's one-count steps are the PID's stick-slip itself.
STALL_TRAVEL_MIN_COUNTS = 3
HOLD_ERROR_MIN_COUNTS = 8
ZERO_DEG = (153.55, 83.07)             # the paper's encoder zero pose (sec. 3.3, Table 2)
ENCODER_SIGN = (-1, -1)                # Table 2: counts grow while the link angles fall


def sizing_limits() -> dict[str, float]:
    """The firmware's limits that actuator sizing checks against (planning.sizing.size_plan's
    keywords): the per-joint current limit, A, and the default duty limit, fraction of the supply."""
    return {"current_limit_A": CURRENT_LIMIT_MA / 1000.0, "pwm_limit_duty": PWM_LIMIT_DEFAULT_DUTY}


@dataclass(frozen=True)
class JointGains:
    """PID gains of one joint in physical units (duty fraction of the supply per degree, per
    degree-second, per degree/second).

    Defaults tuned against the simulated plant (host/fivebar_host/data/plant_params.json: Pololu 34:1 6 V gearmotor,
    default finger load), see docs/link.md: velocity feed-forward on the motor's no-load speed
    line (280 rpm at 6 V -> 1/1680 duty per deg/s = 0.000595, Q8 34,393 of the unsigned
    field's 65,535), D on the velocity error (the firmware filters the measured velocity,
    8 ms) at the field's limit, and a moderate P and I: one encoder count (0.22 deg) is
    0.4 * 0.22 = 8.8 % of the supply.  Before, the unfiltered one-tick velocity made the D term
    a +-kd square wave (the motors buzzed).  A lower P (0.25) moves more smoothly but tracks
    a relaxed (light) finger worse; ki >= 8 rings (VELOCITY_LIMIT).
    """

    kp_per_deg: float = 0.4           # Q8 23,121 (90.3 duty per count)
    ki_per_deg_s: float = 4.0         # Q8 231
    kd_per_deg_s: float = 0.00113     # Q8 65,316 of the unsigned field's 65,535
    kff_per_deg_s: float = 0.000595   # Q8 34,393: the no-load speed line
    i_limit_duty: float = 1.0         # the integral term's contribution is clamped to +-this (anti-windup)


@dataclass(frozen=True)
class DeviceConfig:
    """Everything the Configure message carries, in physical units; defaults = the paper's device."""

    gains: tuple[JointGains, JointGains] = (JointGains(), JointGains())
    pwm_limit_duty: float = PWM_LIMIT_DEFAULT_DUTY
    #: Opt-in to a pwm_limit_duty above PWM_LIMIT_DEFAULT_DUTY (up to 1.0, the full supply);
    #: the CLI's --allow-full-duty sets it and says so on stderr.
    allow_above_default_duty: bool = False
    soft_min_deg: tuple[float, float] = (80.0, 25.0)     # link-angle limits; replaced by for_plan()
    soft_max_deg: tuple[float, float] = (165.0, 95.0)
    vel_limit_deg_s: float = 150.0
    ferr_limit_deg: float = 8.0
    heartbeat_timeout_ms: int = 100      # motors off <= 100 ms after the last heartbeat
    start_tolerance_deg: float = 2.0
    #: The supervisor's stall rule: setpoint travel without a count change (and the error on that
    #: side) that trips FOLLOWING_ERROR + ENCODER while the PID pushes hard; deg of the link.
    stall_travel_deg: float = 0.66
    #: The hold rule: following error after 150 ms without a count change that trips ENCODER; deg.
    hold_error_deg: float = 1.8
    gravity_ff: bool = False
    counts_per_rev: float = COUNTS_PER_REV
    zero_deg: tuple[float, float] = ZERO_DEG
    encoder_sign: tuple[int, int] = ENCODER_SIGN
    enc_sign: tuple[int, int] = (1, 1)       # firmware-side sign of the raw count (wiring)
    motor_sign: tuple[int, int] = (1, 1)     # firmware-side sign of the duty (wiring)
    reference_deg: tuple[float, float] | None = None   # pose at Zero; None = zero_deg (offset 0)

    # -- unit conversion -------------------------------------------------------------------
    @property
    def counts_per_deg(self) -> float:
        return self.counts_per_rev / 360.0

    def deg_to_counts(self, theta_deg: Any) -> np.ndarray:
        """Link angle (deg, (..., 2)) -> encoder counts per the encoder map."""
        th = np.asarray(theta_deg, dtype=float)
        return np.asarray(self.encoder_sign) * (th - np.asarray(self.zero_deg)) * self.counts_per_deg

    def counts_to_deg(self, counts: Any) -> np.ndarray:
        """Encoder counts ((..., 2), may be fractional) -> link angle in degrees."""
        c = np.asarray(counts, dtype=float)
        return np.asarray(self.zero_deg) + c / (np.asarray(self.encoder_sign) * self.counts_per_deg)

    def validate(self) -> None:
        """Raise InputError on a value the firmware cannot take (NaN, out of range, wrong sign)."""
        def bad(msg: str) -> None:
            raise InputError(f"device config: {msg}")

        for j, g in enumerate(self.gains):
            for name, v in asdict(g).items():
                if not math.isfinite(v) or v < 0:
                    bad(f"joint {j} {name} must be finite and >= 0, got {v}")
        for name in ("pwm_limit_duty", "vel_limit_deg_s", "ferr_limit_deg", "start_tolerance_deg",
                     "stall_travel_deg", "hold_error_deg", "counts_per_rev"):
            v = getattr(self, name)
            if not math.isfinite(v) or v <= 0:
                bad(f"{name} must be finite and > 0, got {v}")
        if self.pwm_limit_duty > 1.0:
            bad(f"pwm_limit_duty must be <= 1, got {self.pwm_limit_duty}")
        if self.pwm_limit_duty > PWM_LIMIT_DEFAULT_DUTY and not self.allow_above_default_duty:
            bad(f"pwm_limit_duty {self.pwm_limit_duty:g} is above the firmware's default "
                f"{PWM_LIMIT_DEFAULT}/{DUTY_FULL} = {PWM_LIMIT_DEFAULT_DUTY:g}: raising it needs "
                "allow_above_default_duty=True (CLI: --allow-full-duty)")
        for j in range(2):
            if not (self.soft_min_deg[j] < self.soft_max_deg[j]):
                bad(f"joint {j} soft limits need min < max, got {self.soft_min_deg[j]}..{self.soft_max_deg[j]}")
            for s in (self.enc_sign[j], self.motor_sign[j], self.encoder_sign[j]):
                if s not in (-1, 1):
                    bad(f"signs must be +1 or -1, got {s}")
        if not 10 <= self.heartbeat_timeout_ms <= 60000:
            bad(f"heartbeat_timeout_ms must be 10..60000, got {self.heartbeat_timeout_ms}")

    # -- plan-derived limits --------------------------------------------------------------
    def for_plan(self, traj: Mapping[str, Any], margin_deg: float = 5.0) -> "DeviceConfig":
        """A copy whose soft limits are the plan's joint range +- ``margin_deg`` and whose encoder
        map is the plan's (``traj`` is a parsed traj.json).  A plan whose counts per revolution
        differ from this config's and are those of a catalogue gearmotor (``trajectory plan
        --motor``) also gets that motor's velocity feed-forward (:meth:`for_motor`)."""
        lo, hi = plan_joint_range_deg(traj)
        enc = traj.get("encoder", {})
        cpr = float(enc.get("counts_per_rev", self.counts_per_rev))
        if abs(cpr - self.counts_per_rev) > 0.01:
            from ..mechanism.motors import motor_by_counts

            m = motor_by_counts(cpr)
            if m is not None:
                self = self.for_motor(m.name)
        cfg = replace(self,
                      soft_min_deg=(float(lo[0] - margin_deg), float(lo[1] - margin_deg)),
                      soft_max_deg=(float(hi[0] + margin_deg), float(hi[1] + margin_deg)),
                      counts_per_rev=float(enc.get("counts_per_rev", self.counts_per_rev)),
                      zero_deg=tuple(float(v) for v in enc.get("zero_deg", self.zero_deg)),  # type: ignore[arg-type]
                      encoder_sign=tuple(int(v) for v in enc.get("sign", self.encoder_sign)))  # type: ignore[arg-type]
        cfg.validate()
        return cfg

    def for_motor(self, name: str) -> "DeviceConfig":
        """A copy for gearmotor ``name`` of the Pololu 25D catalogue (mechanism/motors.py): its
        encoder's counts per link revolution (48 x ratio) and the velocity feed-forward on its
        no-load speed line (1 / no-load speed in deg/s); the other gains are per degree of the link,
        so they carry over, and so do the limits and the stall / hold thresholds (degrees, sent in
        the motor's counts: :meth:`stall_counts`)."""
        from ..mechanism.motors import motor

        m = motor(name)
        kff = 1.0 / m.noload_speed_deg_s
        gains = tuple(replace(g, kff_per_deg_s=kff) for g in self.gains)
        cfg = replace(self, counts_per_rev=m.counts_per_rev, gains=gains)  # type: ignore[arg-type]
        cfg.validate()
        return cfg

    def stall_counts(self) -> tuple[int, int]:
        """(stall_travel, hold_error) in encoder counts for Configure: ``stall_travel_deg`` and
        ``hold_error_deg`` times counts per degree, rounded, never under the firmware's defaults
        (STALL_TRAVEL_MIN_COUNTS, HOLD_ERROR_MIN_COUNTS; the 34:1 gives exactly them: 2.99 -> 3,
        8.16 -> 8).  InputError if one does not fit the firmware's range (1..127, 1..255 counts)."""
        self.validate()
        c = self.counts_per_deg
        travel = max(STALL_TRAVEL_MIN_COUNTS, int(round(self.stall_travel_deg * c)))
        hold = max(HOLD_ERROR_MIN_COUNTS, int(round(self.hold_error_deg * c)))
        if travel > 127:
            raise InputError(f"device config: stall_travel_deg {self.stall_travel_deg:g} = {travel} counts "
                             f"at {c:.2f} counts/deg; the firmware takes at most 127")
        if hold > 255:
            raise InputError(f"device config: hold_error_deg {self.hold_error_deg:g} = {hold} counts "
                             f"at {c:.2f} counts/deg; the firmware takes at most 255")
        return travel, hold

    # -- wire form ---------------------------------------------------------------------------
    def to_fields(self) -> dict[str, Any]:
        """The Configure message's fields (firmware units, arrays are [joint 0, joint 1]).

        The firmware's PID per tick (protocol/schema.toml gives the units): error ``e`` in counts,
        ``duty = (kp*e + ki*sum(e) - kd*dpos + kff*v) / 256`` in units of 1/1024 of the supply,
        ``sum(e)`` over ticks, ``dpos`` the measured and ``v`` the planned velocity in counts/tick.
        The stall / hold thresholds are degrees in counts (:meth:`stall_counts`), the same for both
        joints (one encoder map).
        With ``c`` counts per degree and ``T`` = 1/1000 s the physical gains convert as
        kp = kp_per_deg*1024/c*256, ki = ki_per_deg_s*1024*T/c*256,
        kd = kd_per_deg_s*1024/(c*T)*256, kff likewise, i_limit = i_limit_duty*1024*256.
        """
        self.validate()
        c = self.counts_per_deg
        T = 1.0 / TICK_HZ
        soft_lo_c = self.deg_to_counts(self.soft_min_deg)
        soft_hi_c = self.deg_to_counts(self.soft_max_deg)
        ref = self.reference_deg if self.reference_deg is not None else self.zero_deg
        zero_off = self.deg_to_counts(ref)
        out: dict[str, list[int]] = {k: [] for k in (
            "kp", "ki", "kd", "kff", "i_limit", "pwm_limit", "soft_min", "soft_max", "vel_limit",
            "ferr_limit", "enc_sign", "motor_sign", "zero_offset")}
        for j, g in enumerate(self.gains):
            out["kp"].append(_i16(g.kp_per_deg * DUTY_FULL / c * Q8, f"joint {j} kp"))
            out["ki"].append(_i16(g.ki_per_deg_s * DUTY_FULL * T / c * Q8, f"joint {j} ki"))
            out["kd"].append(_u16(g.kd_per_deg_s * DUTY_FULL / (c * T) * Q8, f"joint {j} kd (Q8)"))
            out["kff"].append(_u16(g.kff_per_deg_s * DUTY_FULL / (c * T) * Q8, f"joint {j} kff (Q8)"))
            out["i_limit"].append(_clamp_i32(g.i_limit_duty * DUTY_FULL * Q8))
            out["pwm_limit"].append(int(round(self.pwm_limit_duty * DUTY_FULL)))
            lo, hi = sorted((float(soft_lo_c[j]), float(soft_hi_c[j])))
            out["soft_min"].append(int(math.floor(lo)))
            out["soft_max"].append(int(math.ceil(hi)))
            out["vel_limit"].append(_u16(self.vel_limit_deg_s * c, "vel_limit"))
            out["ferr_limit"].append(_u16(self.ferr_limit_deg * c, "ferr_limit"))
            out["enc_sign"].append(int(self.enc_sign[j]))
            out["motor_sign"].append(int(self.motor_sign[j]))
            out["zero_offset"].append(int(round(float(zero_off[j]))))
        fields: dict[str, Any] = dict(out)
        fields.update({
            "counts_per_rev_milli": int(round(self.counts_per_rev * 1000)),
            "heartbeat_timeout_ms": int(self.heartbeat_timeout_ms),
            "start_tolerance": _u16(max(1.0, self.start_tolerance_deg * c), "start_tolerance"),
            "gravity_ff": 1 if self.gravity_ff else 0,
        })
        travel, hold = self.stall_counts()
        fields.update({"stall_travel": [travel, travel], "hold_error": [hold, hold]})
        return fields

    def to_dict(self) -> dict[str, Any]:
        """Physical-unit view for logs and JSON output."""
        d = asdict(self)
        d["gains"] = [asdict(g) for g in self.gains]
        return d


def plan_joint_range_deg(traj: Mapping[str, Any], samples_per_segment: int = 200
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(min_deg[2], max_deg[2]) of the plan's joint angles, sampled on every quintic segment."""
    try:
        joints = traj["joints"]
        lo = np.empty(2)
        hi = np.empty(2)
        for j in range(2):
            vals = []
            for seg in joints[j]["segments"]:
                tau = np.linspace(0.0, float(seg["duration_s"]), samples_per_segment)
                coeffs = np.asarray(seg["coeffs_deg"], dtype=float)
                vals.append(np.polynomial.polynomial.polyval(tau, coeffs))
            v = np.concatenate(vals)
            lo[j], hi[j] = float(v.min()), float(v.max())
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise InputError(f"trajectory has no usable joint segments: {exc}") from None
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise InputError("trajectory has non-finite joint angles")
    return lo, hi


def _i16(v: float, what: str) -> int:
    r = int(round(v))
    if not -32768 <= r <= 32767:
        raise InputError(f"device config: {what} = {v:.1f} (Q8) does not fit the firmware's int16")
    return r


def _u16(v: float, what: str) -> int:
    r = int(round(v))
    if not 0 <= r <= 65535:
        raise InputError(f"device config: {what} = {v:.1f} does not fit the firmware's uint16")
    return r


def _clamp_i32(v: float) -> int:
    return int(max(-(2**31), min(2**31 - 1, round(v))))
