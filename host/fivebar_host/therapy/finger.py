"""A patient's own finger: finger model, desired fingertip path, plans and their check.

The finger model (:class:`fivebar_host.mechanism.finger.FingerModel`) gets the patient's measured
phalanx lengths and range of motion (ROM): the fingertip's arc from the flexed limits of the MCP
and PIP joints to their extended limits (the DIP joint follows the PIP joint, as in the model),
with the default path's time law (the same synergy value at the via time).  The arc is placed in
the mechanism frame the way the default path is (the hand sits in the device the same way): the
flexed fingertip on the design's start point (the pose the encoders are zeroed at), the finger
frame turned by the default placement's rotation, lengths in real mm (no scale: a small hand has
a small path).

A block's ``amplitude`` is a share of that ROM in the device's sense of amplitude
(:meth:`~fivebar_host.mechanism.finger.DesiredPath.scaled`): the full-ROM fingertip path scaled
about its flexed start, so amplitude 1 is the whole ROM and 0.5 half of its excursion.  (The
other reading, the first part of the arc, runs the paper's design into its parallel singularity
within 20 % of a typical ROM: the arc leaves the start pose along the singular direction.)

Refusals, each one line (:class:`PathRefused`, an InputError): an amplitude beyond the patient's
ROM (above 1 or not positive), a path point outside the design's workspace (no inverse
kinematics in the plan's assembly mode), a plan the planner refuses (speed, acceleration,
singularity margin, assembly), and a plan the device's gearmotor cannot drive: the actuator
sizing (:func:`fivebar_host.planning.sizing.size_plan`, ``design check``'s model: inverse
dynamics with gravity, inertia and the finger spring) gives a joint "over" one of its ratings
(:func:`check_sizing`).  A plan driven past its motor's ratings tracks badly, and where the plan
runs near the stretched singularity (the margin-keeping planner holds 10 deg there, under 1 mm of
|BD| below 2 L2) the lag pushes the simulated chain onto its singular stop: a stall fault.
"""

from __future__ import annotations

import cmath
import math
from typing import Any, Sequence

import numpy as np

from ..errors import FivebarError, InputError, UnreachableError
from ..mechanism.design import PAPER_DESIGN, Design
from ..mechanism.finger import MIDDLE_FINGER, DesiredPath, FingerModel, placement_report
from ..mechanism.kinematics import forward, inverse
from ..mechanism.spline import eval_spline, via_spline_coeffs
from ..planning.planner import Plan, PlanConfig, plan
from .models import Patient
from .programs import Block

__all__ = ["PathRefused", "patient_finger_k", "finger_model", "patient_path", "patient_plan", "check_blocks", "check_sizing",
           "via_fractions", "PATH_SAMPLES", "VIA_U", "MAX_SEGMENT_S"]

#: Samples of a patient's path (odd: phase 0.5 is a sample).
PATH_SAMPLES = 501
#: Synergy value at the via (half) time: the default path's (its time law, so a patient's path
#: is timed like the default one).
VIA_U = float(placement_report()["via_synergy_u"])


#: The longest quintic segment of a patient's plan, s: the fixed-point encoding
#: (planning/fixedpoint.py) keeps a segment within 0.02 counts only up to a few seconds (a 5-s
#: segment of a 20-s cycle is refused); the paper's 10-s cycle has 2.5-s segments.
MAX_SEGMENT_S = 2.5


class PathRefused(InputError):
    """A patient's path or plan is refused: outside the ROM, the workspace or the planner's limits."""


def _joint_ranges(patient: Patient, amplitude: float) -> dict[str, tuple[float, float]]:
    """(flexed start, extended end) of MCP and PIP for ``amplitude`` (share of the ROM), deg."""
    mcp0, pip0 = patient.mcp_flex_deg, patient.pip_flex_deg
    return {"mcp": (mcp0, mcp0 + amplitude * (patient.mcp_ext_deg - mcp0)),
            "pip": (pip0, pip0 + amplitude * (patient.pip_ext_deg - pip0))}


def _check_amplitude(patient: Patient, amplitude: float) -> float:
    a = float(amplitude)
    if not math.isfinite(a) or a <= 0.0:
        raise PathRefused(f"patient {patient.pseudonym}: amplitude must be a positive share of the "
                          f"range of motion, got {amplitude!r}")
    if a > 1.0 + 1e-12:
        r = _joint_ranges(patient, a)
        raise PathRefused(f"patient {patient.pseudonym}: amplitude {a:g} is outside the range of motion "
                          f"(MCP would reach {r['mcp'][1]:.1f} deg, limit {patient.mcp_ext_deg:g}; PIP "
                          f"{r['pip'][1]:.1f} deg, limit {patient.pip_ext_deg:g})")
    return a


def patient_finger_k(patient: Patient) -> float | None:
    """The patient's finger stiffness against the device (N/mm; the spring the plant and the
    sizing put at the fingertip), or None: not measured, the plant's default
    (``plant_params.json`` ``finger_k_N_per_mm``)."""
    k = getattr(patient, "finger_k_n_per_mm", None)
    return None if k is None else float(k)


def finger_model(patient: Patient) -> FingerModel:
    """The patient's finger: their phalanx lengths, moving from the flexed ROM limits
    (synergy u = 0) to the extended ones (u = 1)."""
    lengths = np.array([patient.proximal_mm, patient.middle_mm, patient.distal_mm], dtype=float)
    # the model's "hand length" is the scale of its phalanx ratios: keep the default ratios' sum
    hand_mm = float(np.sum(lengths) / np.sum(MIDDLE_FINGER.phalanx_ratios))
    r = _joint_ranges(patient, 1.0)
    return FingerModel(hand_length_mm=hand_mm, phalanx_ratios=tuple(float(v) for v in lengths / hand_mm),
                       dip_pip_ratio=MIDDLE_FINGER.dip_pip_ratio,
                       mcp_flexed_deg=r["mcp"][0], pip_flexed_deg=r["pip"][0],
                       mcp_extended_deg=r["mcp"][1], pip_extended_deg=r["pip"][1])


def _rotation() -> complex:
    """The default path's placement rotation (finger frame -> mechanism frame), unit complex."""
    return cmath.exp(1j * math.radians(float(placement_report()["rotation_deg"])))


def patient_path(patient: Patient, amplitude: float, design: Design = PAPER_DESIGN,
                 samples: int = PATH_SAMPLES) -> DesiredPath:
    """The patient's desired fingertip path (mechanism frame, mm) for ``amplitude`` of their ROM.

    Raises :class:`PathRefused` if the amplitude is outside the ROM or a point of the path is
    outside ``design``'s workspace."""
    a = _check_amplitude(patient, amplitude)
    model = finger_model(patient)
    phase = np.linspace(0.0, 1.0, int(samples))
    knots = np.array([0.0, 0.5, 1.0])
    u = eval_spline(knots, via_spline_coeffs(knots, np.array([[0.0, VIA_U, 1.0]])), phase)[0]
    x, y = model.tip_mm(u)
    x0, y0 = model.tip_mm(np.asarray(0.0))
    sx, sz = forward(design.geometry, math.radians(design.theta1o_deg), math.radians(design.theta2o_deg))
    w = complex(float(sx), float(sz)) + _rotation() * ((x + 1j * y) - complex(float(x0), float(y0)))
    full = DesiredPath(w.real, w.imag, phase, name=f"{patient.pseudonym} {patient.hand} {patient.finger}",
                       info={"patient": patient.pseudonym})
    path = full.scaled(a)
    _check_workspace(patient, path, design, PlanConfig().mode)
    return path


def _check_workspace(patient: Patient, path: DesiredPath, design: Design, mode: Sequence[int]) -> None:
    try:
        inverse(design.geometry, path.x_mm, path.z_mm, tuple(mode))
    except UnreachableError:
        # the first point out of reach, for the message
        for k in range(len(path)):
            try:
                inverse(design.geometry, path.x_mm[k], path.z_mm[k], tuple(mode))
            except UnreachableError:
                raise PathRefused(
                    f"patient {patient.pseudonym}: the path at amplitude {path.info['amplitude']:g} leaves "
                    f"the workspace of design {design.name!r} at phase {path.phase[k]:.3f} "
                    f"(x = {path.x_mm[k]:.1f}, z = {path.z_mm[k]:.1f} mm)") from None
        raise


def via_fractions(cycle_s: float) -> tuple[float, ...]:
    """Evenly spaced vias so that no segment is longer than :data:`MAX_SEGMENT_S` (one via at
    half time up to 10-s cycles, the paper's plan)."""
    n_seg = max(2, math.ceil(0.5 * float(cycle_s) / MAX_SEGMENT_S - 1e-9))
    return tuple(k / n_seg for k in range(1, n_seg))


def patient_plan(patient: Patient, block: Block, design: Design = PAPER_DESIGN) -> Plan:
    """The checked plan of ``block`` for the patient: their path at the block's amplitude,
    ``block.repetitions`` cycles of ``block.cycle_s``.  PathRefused names the reason."""
    path = patient_path(patient, block.amplitude, design)
    try:
        cfg = PlanConfig(cycle_s=float(block.cycle_s), via_fractions=via_fractions(block.cycle_s))
        return plan(design, path, cycles=int(block.repetitions), config=cfg)
    except FivebarError as exc:
        raise PathRefused(f"patient {patient.pseudonym}: the plan at amplitude {block.amplitude:g}, "
                          f"cycle {block.cycle_s:g} s is refused: {exc}") from None


def check_sizing(patient: Patient, block: Block, p: Plan, motor: str | None = None,
                 pwm_limit_duty: float | None = None) -> dict[str, Any]:
    """The actuator sizing of the patient's plan ``p`` of ``block`` with gearmotor ``motor``
    (catalogue name; None: the paper's 34:1), the patient's finger stiffness
    (:func:`patient_finger_k`) and the firmware's current limit and duty limit
    (``pwm_limit_duty``, fraction of the supply; None: the firmware's default).  Returns the
    :func:`~fivebar_host.planning.sizing.size_plan` result; raises :class:`PathRefused` naming
    the joint and the rating exceeded when a joint's verdict is "over" ("marginal" passes)."""
    from ..link.config import sizing_limits
    from ..planning.sizing import size_plan

    lim = sizing_limits()
    if pwm_limit_duty is not None:
        lim["pwm_limit_duty"] = float(pwm_limit_duty)
    k = patient_finger_k(patient)
    r = size_plan(p, motor=motor, finger_k_N_per_mm=k, **lim)
    for j in r["joints"]:
        over = [c for c in j["checks"] if c["status"] == "over"]
        if over:
            c = max(over, key=lambda c: c["use_pct"])
            raise PathRefused(
                f"patient {patient.pseudonym}: the plan at amplitude {block.amplitude:g}, cycle "
                f"{block.cycle_s:g} s exceeds motor {r['motor']['name']}'s rating on joint {j['joint']}"
                + (f" (finger {k:g} N/mm)" if k is not None else "") + ": "
                f"{c['what']} {c['value']:.3g} of {c['limit']:.3g} {c['unit']} ({c['use_pct']:.0f} %)"
                + (f"; {r['smallest_ratio_that_passes']} would pass" if r["smallest_ratio_that_passes"] else ""))
    return r


def check_blocks(patient: Patient, blocks: Sequence[Block], design: Design = PAPER_DESIGN,
                 motor: str | None = None, pwm_limit_duty: float | None = None) -> list[dict[str, Any]]:
    """The design check of a patient's blocks: per block the joint ranges, the path, the plan's
    peaks and singularity margin, the actuator sizing with ``motor`` (:func:`check_sizing`), and
    ``ok`` / ``reason`` (never raises for a refused block)."""
    out = []
    for i, b in enumerate(blocks, start=1):
        row: dict[str, Any] = {"block": i, "amplitude": b.amplitude, "cycle_s": b.cycle_s,
                               "repetitions": b.repetitions}
        try:
            row["joint_ranges_deg"] = _joint_ranges(patient, _check_amplitude(patient, b.amplitude))
            p = patient_plan(patient, b, design)
            sized = check_sizing(patient, b, p, motor, pwm_limit_duty)
        except PathRefused as exc:
            row.update(ok=False, reason=str(exc))
        else:
            row.update(ok=True, reason="", path_length_mm=p.path.length_mm if p.path else None,
                       motor=sized["motor"]["name"], sizing_verdict=sized["verdict"],
                       joint_verdicts={j["joint"]: j["verdict"] for j in sized["joints"]},
                       peak_speed_deg_s=max(p.peaks["speed_deg_s"]),
                       peak_accel_deg_s2=max(p.peaks["accel_deg_s2"]),
                       min_singularity_margin_deg=p.peaks["min_singularity_margin_deg"])
        out.append(row)
    return out
