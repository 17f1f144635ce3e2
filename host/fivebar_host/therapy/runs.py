"""Running a therapy session on a device, and recovering an interrupted session's log.

:func:`run_program_session` is the whole session on a connected
:class:`~fivebar_host.link.client.Device`: progression (:func:`.sessions.next_amplitudes`) ->
the patient's plans (:func:`plan_session`; refusals here, before any row) -> the ``running`` row
(:func:`.sessions.start_session`) -> one MCAP log (patient and program in its metadata) -> every
block with its rest -> metrics -> the row completed (:func:`.sessions.complete_session`).
:func:`recover_session_log` rebuilds an interrupted session's truncated log.

Split from :mod:`.sessions` (the rows only) so that a program that only reads and writes
records (the browser console, a report) does not import the link and analysis layers.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
import uuid
from dataclasses import dataclass
from types import SimpleNamespace
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from ..errors import DeviceFault, FivebarError, InputError
from ..link.client import state_name
from ..link.config import DeviceConfig
from ..link.session import open_recorder, run_session, tracking_summary
from ..logs.analysis import Session, SessionContext, analyze, paths_from_traj
from ..logs.force import estimate_session_force
from ..logs.rewrite import recover
from ..mechanism.design import PAPER_DESIGN, Design
from ..mechanism.gravity import gravity_duty
from ..mechanism.kinematics import _forward_raw
from ..planning.fixedpoint import FixedTrajectory
from ..protocol import messages as M
from .db import Database
from .finger import PathRefused, check_sizing, patient_finger_k, patient_plan
from .models import Patient, Program, TherapySession
from .patients import get_patient
from .programs import Block, ProgramSpec, get_program, program_spec
from .sessions import (_finite_or_none, _json_default, complete_session, default_logs_dir, get_session,
                       interrupt_session, next_amplitudes, start_session)

__all__ = ["PlannedSession", "plan_session", "device_motor", "choose_motor", "AUTO_MOTOR", "session_config",
           "sim_plant_overrides", "simulated_device", "run_program_session", "block_metrics", "combine_metrics",
           "recover_session_log"]

#: ``plan_session(motor=AUTO_MOTOR)``: the smallest gear ratio of the catalogue whose sizing is
#: "ok" on every block (as ``fivebar-host demo`` picks it); only for a simulated device.
AUTO_MOTOR = "auto"

#: A session log's records wait at most this long in memory (s): a killed host loses at most
#: this plus the telemetry still unread in the port's buffer, within the 1 s the records promise
#: with room for a loaded host.
LOG_FLUSH_S = 0.5
#: The firmware's duty units for the full supply (link/config.py DUTY_FULL).
_DUTY_FULL = 1024.0


def recover_session_log(db: Database, session_id: int) -> dict[str, Any]:
    """Rebuild an interrupted session's truncated log as ``<log>.recovered.mcap`` (every
    complete chunk kept) and record it on the row.  Returns what
    :func:`fivebar_host.logs.rewrite.recover` kept."""
    row = get_session(db, session_id)
    if row.status == "running":
        raise InputError(f"session {session_id} is still running (process {row.owner_pid} on {row.owner_host})")
    src = Path(row.log_path)
    if not src.is_file():
        raise InputError(f"session {session_id}: its log {src} is gone")
    out = src.with_name(src.stem + ".recovered.mcap")
    res = recover(src, out)
    with db.write() as s:
        r = s.get(TherapySession, int(session_id))
        assert r is not None
        r.recovered_log_path = str(out)
        r.metrics = {**(r.metrics or {}), "recovery": json.loads(json.dumps(res, default=_json_default))}
    return {**res, "session": int(session_id), "out": str(out)}


@dataclass
class PlannedSession:
    """What a session will run: the blocks at their amplitudes, their plans and encodings."""

    patient: Patient
    program: Program
    spec: ProgramSpec
    blocks: list[Block]
    reasons: list[str]
    plans: list[Any]
    trajs: list[dict[str, Any]]
    fixed: list[Any]
    #: the gearmotor the blocks were sized for (and their encoder maps use), each block's sizing verdict
    motor: str = "34:1"
    sizing: list[str] = dataclasses.field(default_factory=list)
    #: the finger stiffness the sizing used, N/mm (the patient's, else the plant's default)
    finger_k_N_per_mm: float | None = None

    @property
    def duration_s(self) -> float:
        return sum(b.duration_s for b in self.blocks) + sum(b.rest_s for b in self.blocks[:-1])

    def to_dict(self) -> dict[str, Any]:
        return {"patient": self.patient.pseudonym, "program": self.program.name,
                "program_sha256": self.program.sha256, "duration_s": self.duration_s, "motor": self.motor,
                "finger_k_N_per_mm": self.finger_k_N_per_mm,
                "blocks": [{"amplitude": b.amplitude, "why": r, "cycle_s": b.cycle_s,
                            "repetitions": b.repetitions, "rest_s": b.rest_s,
                            "segments": len(f.segments), "crc16": f"0x{f.crc16:04X}", "sizing": v}
                           for b, r, f, v in zip(self.blocks, self.reasons, self.fixed, self.sizing)]}


def device_motor(config: DeviceConfig) -> str:
    """The catalogue gearmotor of a device configuration: the one whose encoder gives its counts
    per link revolution (:meth:`DeviceConfig.for_motor` sets them); a one-line error else."""
    from ..mechanism.motors import motor_by_counts

    m = motor_by_counts(config.counts_per_rev)
    if m is None:
        raise InputError(f"device config: {config.counts_per_rev:g} counts per revolution are no gearmotor "
                         "of the catalogue: the plans cannot be sized")
    return m.name


def choose_motor(patient: Patient, blocks: Sequence[Block], plans: Sequence[Any],
                 pwm_limit_duty: float | None = None) -> str:
    """The smallest gear ratio of the catalogue whose actuator sizing is "ok" on every block's
    plan with the patient's finger stiffness (else the smallest with no rating "over", i.e.
    "marginal"); PathRefused, one line, when every ratio is over a rating on some block."""
    from ..link.config import sizing_limits
    from ..mechanism.motors import motor_names
    from ..planning.sizing import size_plan

    lim = sizing_limits()
    if pwm_limit_duty is not None:
        lim["pwm_limit_duty"] = float(pwm_limit_duty)
    k = patient_finger_k(patient)
    verdicts: list[dict[str, str]] = []
    for p in plans:
        r = size_plan(p, finger_k_N_per_mm=k, **lim)
        verdicts.append({a["motor"]: a["verdict"] for a in r["alternatives"]})
    names = motor_names()
    for accept in (("ok",), ("ok", "marginal")):
        for n in names:
            if all(v[n] in accept for v in verdicts):
                return n
    worst = next(i for i, v in enumerate(verdicts, start=1) if all(x == "over" for x in v.values()))
    b = blocks[worst - 1]
    raise PathRefused(f"block {worst}: patient {patient.pseudonym}: the plan at amplitude {b.amplitude:g}, cycle "
                      f"{b.cycle_s:g} s is over a rating with every gearmotor of the catalogue "
                      f"({names[0]} .. {names[-1]}): no motor can drive it")


def _with_motor(p: Any, motor: str) -> Any:
    """Plan ``p`` with the encoder map of catalogue gearmotor ``motor`` (its counts per link
    revolution): the setpoints, the device configuration and the metrics then use that map."""
    from ..mechanism.motors import motor as catalogue_motor

    cpr = catalogue_motor(motor).counts_per_rev
    if abs(float(p.encoder.counts_per_rev) - cpr) <= 0.01:
        return p
    return dataclasses.replace(p, encoder=dataclasses.replace(p.encoder, counts_per_rev=cpr))


def plan_session(db: Database, pseudonym: str, program_name: str, *, design: Design = PAPER_DESIGN,
                 gravity_ff: bool = False, config: DeviceConfig | None = None,
                 motor: str | None = None) -> PlannedSession:
    """Progression, then the patient's plan of every block and its actuator sizing with the
    device's gearmotor and duty limit, and the patient's finger stiffness.

    ``motor``: None, the gearmotor of ``config``'s counts per revolution (:func:`device_motor`;
    default config: the paper's 34:1); a catalogue name ('227.1:1'); or :data:`AUTO_MOTOR`, the
    smallest ratio that passes the sizing of every block (:func:`choose_motor`).  The plans'
    encoder maps are that motor's, so the session's device configuration
    (:func:`session_config`) gets its counts per revolution and velocity feed-forward.
    PathRefused, one line, names the block that cannot run: beyond the ROM, out of the
    workspace, refused by the planner, or past a motor rating (the joint and the rating named)."""
    from ..mechanism.motors import motor as catalogue_motor, plant_overrides

    base = config if config is not None else DeviceConfig()
    auto = isinstance(motor, str) and motor.strip().lower() == AUTO_MOTOR
    name = device_motor(base) if motor is None else (None if auto else catalogue_motor(motor).name)
    patient = get_patient(db, pseudonym)
    program = get_program(db, program_name)
    spec = program_spec(program)
    amps = next_amplitudes(db, patient, program, spec)
    blocks = [dataclasses.replace(b, amplitude=a) for b, (a, _) in zip(spec.blocks, amps)]
    plans: list[Any] = []
    for i, b in enumerate(blocks, start=1):
        try:
            plans.append(patient_plan(patient, b, design))
        except PathRefused as exc:
            raise PathRefused(f"block {i}: {exc}") from None
    if name is None:
        name = choose_motor(patient, blocks, plans, base.pwm_limit_duty)
    plans = [_with_motor(p, name) for p in plans]
    gravity = None
    if gravity_ff:   # the feed-forward of the motor's torque constant
        from ..mechanism.gravity import load_plant_params

        prm = load_plant_params(overrides=plant_overrides(name))
        gravity = lambda th: gravity_duty(design, th, prm)  # noqa: E731
    trajs, fixed, sizing = [], [], []
    for i, (b, p) in enumerate(zip(blocks, plans), start=1):
        try:
            sized = check_sizing(patient, b, p, name, base.pwm_limit_duty)
        except PathRefused as exc:
            raise PathRefused(f"block {i}: {exc}") from None
        sizing.append(sized["verdict"])
        traj = p.to_json()
        try:
            fx = FixedTrajectory.from_plan(traj, gravity_duty=gravity)
        except FivebarError as exc:
            raise PathRefused(f"block {i}: patient {pseudonym}: the plan cannot be encoded: {exc}") from None
        trajs.append(traj)
        fixed.append(fx)
    return PlannedSession(patient, program, spec, blocks, [r for _, r in amps], plans, trajs, fixed,
                          motor=name, sizing=sizing, finger_k_N_per_mm=patient_finger_k(patient))


def sim_plant_overrides(planned: PlannedSession, design: Design = PAPER_DESIGN) -> dict[str, float]:
    """The simulated plant of a session: ``design``'s links, stops covering every block's joint
    range (:func:`fivebar_host.link.fullmotion.plant_overrides_for`), the session's gearmotor
    and the patient's finger stiffness (N/mm) -- the plant the sizing checked."""
    from ..link.fullmotion import plant_overrides_for

    out: dict[str, float] = {}
    for traj in planned.trajs:
        for k, v in plant_overrides_for(design, traj, planned.motor).items():
            if k.endswith("_min_deg") and k in out:
                out[k] = min(out[k], v)
            elif k.endswith("_max_deg") and k in out:
                out[k] = max(out[k], v)
            else:
                out[k] = v
    if planned.finger_k_N_per_mm is not None:
        out["finger_k_N_per_mm"] = float(planned.finger_k_N_per_mm)
    return out


@contextlib.contextmanager
def simulated_device(planned: PlannedSession, design: Design = PAPER_DESIGN, *, lockstep: bool = True,
                     work_dir: str | Path | None = None) -> Iterator[Any]:
    """The native simulator set up as the session's device (:func:`sim_plant_overrides`; the
    links at the first block's start pose, as a user lines them up before zeroing), connected:
    yields the :class:`~fivebar_host.link.client.Device`."""
    import tempfile

    from ..link.client import Device
    from ..link.clock import SimClock, WallClock
    from ..link.sim import NativeSim

    overrides = sim_plant_overrides(planned, design)
    with tempfile.TemporaryDirectory(prefix="fivebar-therapy-sim-", dir=work_dir) as tmp:
        plant = Path(tmp) / "plant.json"
        plant.write_text(json.dumps(overrides))
        with NativeSim(lockstep=lockstep, extra_args=["--plant", str(plant)]) as sim:
            start = planned.plans[0].knots_deg[:, 0]
            reply = sim.command(f"pose {start[0]:.6f} {start[1]:.6f}")
            if not reply.startswith("ok"):
                raise FivebarError(f"simulator: cannot place the links at the session's start pose: {reply}")
            with Device(sim.port, SimClock(sim) if lockstep else WallClock()) as dev:
                yield dev


# -- metrics ------------------------------------------------------------------------------------

def block_metrics(planned: PlannedSession, i: int, res: Any, config: DeviceConfig,
                  rest_before: Any = None) -> dict[str, Any]:
    """The metrics of block ``i`` (0-based) of ``planned`` from its run.

    ``res``: what ran, with ``res.telemetry`` (a :class:`fivebar_host.link.session` telemetry
    log in memory, or None: nothing ran) and ``res.device`` (the device's Identify fields, for
    its tick rate); ``config``: the session's device configuration (its encoder map).  Returns
    a JSON-ready dict: ``block`` (1-based), ``ticks`` (running ticks), ``tracking`` and
    ``tracking_rms_mm`` (path RMS error, mm), ``effort_rms_duty`` (RMS duty of the busier joint,
    share of the supply) and per joint, ``current_rms_mA``, ``rom_share`` / ``rom_mcp_deg`` /
    ``rom_pip_deg`` (the range of motion reached), ``zeta_rms_deg`` with ``zeta_note``, and
    ``force_mean_n`` / ``force_max_n`` / ``force_rms_n`` (fingertip force, N) with
    ``force_note``.  :func:`combine_metrics` makes the session's from these.

    ``rest_before``: the previous block's telemetry log (the rest before this block is recorded
    there).  Its samples after its last RUNNING tick are put before this block's for the IMU
    analysis: the gyro bias is estimated on the still samples before the run, and without the
    rest a later block has only the ~0.4 s between its upload and its start, and its zeta error
    grew from 9 deg in its first 10-s cycle to 30 deg in its 20th (84 deg mean over 60 cycles)."""
    b = planned.blocks[i]
    patient = planned.patient
    log = res.telemetry
    run = log.running() if log is not None else np.zeros(0, int)
    out: dict[str, Any] = {"block": i + 1, "ran": True, "faulted": False, "amplitude": b.amplitude,
                           "cycle_s": b.cycle_s, "repetitions": b.repetitions, "ticks": int(run.size)}
    if run.size == 0:
        return out
    tracking = tracking_summary(log["sp_q16"][run], log["pos_counts"][run], config,
                                planned.plans[i].design.geometry)
    if "rms_joint_error_deg" in tracking:
        pred = planned.fixed[i].predict_setpoints(b.repetitions)
        n = min(pred.shape[0], run.size)
        tracking["setpoint_mismatch_ticks"] = int(np.count_nonzero(np.any(pred[:n] != log["sp_q16"][run[:n]], axis=1))) \
            + abs(pred.shape[0] - run.size)
    out["tracking"] = tracking
    out["tracking_rms_mm"] = tracking.get("path_rms_mm")
    duty = log["pwm"][run].astype(float) / _DUTY_FULL
    out["effort_rms_duty_per_joint"] = np.sqrt(np.mean(duty ** 2, axis=0)).tolist()
    out["effort_rms_duty"] = float(max(out["effort_rms_duty_per_joint"]))
    cur = log["current_mA"][run].astype(float)
    out["current_rms_mA"] = np.sqrt(np.mean(cur ** 2, axis=0)).tolist()
    # achieved range of motion: the measured end effector's nearest point on the block's path
    # (dense, with its phase) gives how far along the ROM the finger got
    enc = planned.plans[i].encoder
    th = np.radians(enc.to_deg(log["pos_counts"][run].T.astype(float)))
    x, z, ok = _forward_raw(planned.plans[i].design.geometry, th[0], th[1], 1)
    path = planned.plans[i].path
    if path is not None and np.count_nonzero(ok) >= 2:
        from scipy.spatial import cKDTree

        ph = np.linspace(0.0, 1.0, 2001)
        px, pz = path.at_phase(ph)
        _, k = cKDTree(np.column_stack([px, pz])).query(np.column_stack([x[ok], z[ok]]))
        reach = float(ph[np.max(k)] - ph[np.min(k)])        # share of the block's excursion
        share = b.amplitude * reach
        out["rom_share"] = share
        out["rom_mcp_deg"] = share * (patient.mcp_flex_deg - patient.mcp_ext_deg)
        out["rom_pip_deg"] = share * (patient.pip_flex_deg - patient.pip_ext_deg)
    sess = _memory_session(planned, i, res, config, rest_before)
    out["zeta_rms_deg"], out["zeta_note"] = _zeta(sess)
    out.update(_force(sess))
    return out


class _Joined:
    """Telemetry arrays of ``before``'s samples after its last RUNNING tick, then ``log``'s."""

    def __init__(self, before: Any, log: Any) -> None:
        run = before.running()
        self._start = int(run[-1]) + 1 if run.size else 0
        self._before, self._log = before, log

    def __getitem__(self, key: str) -> np.ndarray:
        return np.concatenate([self._before[key][self._start:], self._log[key]])


def _memory_session(planned: PlannedSession, i: int, res: Any, config: Any, rest_before: Any = None) -> Session:
    """Block ``i``'s telemetry (in memory, after ``rest_before``'s rest samples if given) as the
    analysis layer's :class:`Session`."""
    log = res.telemetry if rest_before is None else _Joined(rest_before, res.telemetry)
    traj = planned.trajs[i]
    plan, planned_xz, desired = paths_from_traj(traj, planned.plans[i].design)
    ctx = SessionContext(planned.plans[i].design.geometry, planned.plans[i].encoder,
                         int(res.device.get("tick_hz", 1000) or 1000), float(traj["cycle_s"]),
                         int(traj["cycles"]), traj, planned.plans[i].design.to_dict(), planned_xz,
                         desired, plan)
    names = np.array([state_name(int(v)) for v in range(8)])
    st = log["state"].astype(int)
    return Session(path=Path("<memory>"), ctx=ctx, tick=log["tick"].astype(np.int64),
                   running=st == int(M.State.RUNNING), state=names[np.clip(st, 0, 7)],
                   sp_counts=log["sp_q16"].astype(float) / 65536.0, pos_counts=log["pos_counts"].astype(float),
                   pwm=log["pwm"].astype(float), accel_raw=log["accel"].astype(float),
                   gyro_raw=log["gyro"].astype(float), imu_tick=log["imu_tick"].astype(np.int64),
                   current_mA=log["current_mA"].astype(float),
                   motor_sign=tuple(int(v) for v in config.motor_sign))


def _zeta(sess: Session) -> tuple[float | None, str]:
    """Mean per-cycle RMS error of the IMU's zeta_y against the theoretical zeta_yT, deg."""
    try:
        a = analyze(sess)
    except FivebarError as exc:
        return None, f"zeta not computed: {exc}"
    z = [v for v in a.summary.get("zeta_rms_error_deg", []) if v is not None and math.isfinite(v)]
    if not z:
        return None, "zeta not computed: no complete cycle"
    note = "" if a.summary["imu"]["reliable"] else "IMU not reliable: " + "; ".join(a.summary["warnings"])
    return float(np.mean(z)), note


def _force(sess: Session) -> dict[str, Any]:
    """The fingertip force (:func:`fivebar_host.logs.force.estimate_session_force`, from the
    measured currents) over the block's running ticks: mean and peak of |F|, N."""
    try:
        est = estimate_session_force(sess)
    except FivebarError as exc:
        return {"force_mean_n": None, "force_note": f"force not estimated: {exc}"}
    ok = est.valid & sess.running
    if not np.any(ok):
        return {"force_mean_n": None, "force_note": "force not estimated: no valid running sample"}
    mag = est.magnitude_N[ok]
    return {"force_mean_n": float(np.mean(mag)), "force_max_n": float(np.max(mag)),
            "force_rms_n": float(np.sqrt(np.mean(mag ** 2))), "force_samples": int(mag.size),
            "force_note": ""}


def combine_metrics(blocks: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Session metrics from its blocks: ROM the largest reached, the RMS values combined over
    every running tick (sqrt of the tick-weighted mean square), force and zeta tick-weighted."""
    out: dict[str, Any] = {}
    ran = [b for b in blocks if b.get("ticks")]
    for key in ("rom_mcp_deg", "rom_pip_deg", "rom_share"):
        vals = [b[key] for b in ran if _finite_or_none(b.get(key)) is not None]
        out[key] = max(vals) if vals else None
    for key in ("tracking_rms_mm", "effort_rms_duty", "zeta_rms_deg"):
        pairs = [(b["ticks"], b[key]) for b in ran if _finite_or_none(b.get(key)) is not None]
        n = sum(p[0] for p in pairs)
        out[key] = math.sqrt(sum(w * v * v for w, v in pairs) / n) if n else None
    pairs = [(b["ticks"], b["force_mean_n"]) for b in ran if _finite_or_none(b.get("force_mean_n")) is not None]
    n = sum(p[0] for p in pairs)
    out["force_mean_n"] = sum(w * v for w, v in pairs) / n if n else None
    out["running_ticks"] = sum(int(b.get("ticks", 0)) for b in blocks)
    return out


def session_config(planned: PlannedSession, base: DeviceConfig) -> DeviceConfig:
    """One device configuration for every block (the device is configured once, at the start):
    the plans' common encoder map and soft limits covering every block's joint range."""
    cfgs = [base.for_plan(t) for t in planned.trajs]
    zero = {tuple(round(v, 6) for v in c.zero_deg) for c in cfgs}
    if len(zero) != 1:
        raise PathRefused("the blocks' plans start at different poses (encoder zero "
                          f"{sorted(zero)}): one session needs one start pose")
    lo = tuple(min(c.soft_min_deg[j] for c in cfgs) for j in range(2))
    hi = tuple(max(c.soft_max_deg[j] for c in cfgs) for j in range(2))
    out = dataclasses.replace(cfgs[0], soft_min_deg=lo, soft_max_deg=hi)
    out.validate()
    return out


# -- running ------------------------------------------------------------------------------------

def run_program_session(db: Database, pseudonym: str, program_name: str, device: Any, *,
                        design: Design = PAPER_DESIGN, logs_dir: str | Path | None = None,
                        gravity_ff: bool = False, config_kwargs: Mapping[str, Any] | None = None,
                        say: Callable[[str], None] | None = None,
                        planned: PlannedSession | None = None, motor: str | None = None) -> TherapySession:
    """Run the program for the patient on ``device`` (connected; real time or lockstep) and
    store the session.  Returns the finished row (completed or faulted).

    Order: plan every block (refusals here, before any row) -> write the ``running`` row ->
    open the log (patient and program in its metadata) -> each block: configure, zero (first
    block), upload, run its cycles; rest -> metrics -> the row completed.  A device fault ends
    the session as ``faulted`` (returned; the next session backs off).  Anything else (Ctrl-C, a
    lost link) marks it ``interrupted`` and is raised again.  ``motor``: the device's gearmotor
    (:func:`plan_session`; default the configuration's, the paper's 34:1) when ``planned`` is
    not given."""
    say = say or (lambda _m: None)
    base = DeviceConfig(gravity_ff=gravity_ff, **dict(config_kwargs or {}))
    planned = planned or plan_session(db, pseudonym, program_name, design=design, gravity_ff=gravity_ff,
                                      config=base, motor=motor)
    # the device configuration is checked before anything is written
    cfg = session_config(planned, base)
    root = Path(logs_dir) if logs_dir is not None else default_logs_dir(db)
    log_path = (root / pseudonym / f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-"
                f"{uuid.uuid4().hex[:8]}.mcap").resolve()
    info = device.info.to_dict() if getattr(device, "info", None) else {}
    port = str(getattr(device, "port", "") or "")
    dev_meta = {**info, "port": port}
    device_id = f"{info.get('board', '?')}@{port}" if port else str(info.get("board", "?"))
    row = start_session(db, pseudonym, program_name, log_path=log_path, device=dev_meta,
                        device_id=device_id, amplitude_scale=planned.blocks[0].amplitude /
                        planned.spec.blocks[0].amplitude, plan=planned.to_dict())
    sid = row.id
    say(f"session {sid}: patient {pseudonym}, program {program_name}, {len(planned.blocks)} blocks, "
        f"{planned.duration_s:.0f} s, motor {planned.motor} (sizing {', '.join(planned.sizing)}); log {log_path}")
    blocks_m: list[dict[str, Any]] = [{"block": i + 1, "ran": False, "amplitude": b.amplitude}
                                      for i, b in enumerate(planned.blocks)]
    rec = None
    try:
        rec = open_recorder(log_path, planned.trajs[0], flush_interval_s=LOG_FLUSH_S)
        rec.add_metadata("fivebar.therapy", {
            "session_id": str(sid), "patient": pseudonym, "hand": planned.patient.hand,
            "finger": planned.patient.finger, "program": program_name,
            "program_sha256": planned.program.sha256, "design": design.name,
            "blocks": json.dumps(planned.to_dict()["blocks"])})
        rec.add_attachment("program.toml", planned.program.toml_text.encode(), media_type="application/toml")
        fault: DeviceFault | None = None
        last = len(planned.blocks) - 1
        # the metrics are computed after the last block: between blocks a real-time device must
        # be read (and sent heartbeats) continuously, or its watchdog latches HEARTBEAT
        results: list[tuple[int, Any, str]] = []
        for i, b in enumerate(planned.blocks):
            traj, fixed = planned.trajs[i], planned.fixed[i]
            if i:
                rec.add_attachment(f"block-{i + 1}-traj.json", json.dumps(traj).encode())
            say(f"block {i + 1}/{len(planned.blocks)}: amplitude {b.amplitude:.3g} of the ROM, "
                f"{b.repetitions} x {b.cycle_s:g} s")
            # the motors stay on from the first block to the last: the device holds the start
            # pose through the rests (with the motors off the links would sag out of the start
            # tolerance, and only the reference pose can be zeroed again)
            try:
                res = run_session(device, fixed=fixed, config=cfg, cycles=b.repetitions,
                                  traj=traj if i == 0 else None, design=design, recorder=rec,
                                  zero=(i == 0), upload=True, configure=(i == 0), arm=(i == 0),
                                  disarm=(i == last), summarize=False)
            except DeviceFault as exc:
                fault = exc
                # the block's telemetry up to the fault: its metrics too (what it reached)
                tel = getattr(exc, "telemetry", None)
                if tel is not None and tel.running().size:
                    results.append((i, SimpleNamespace(telemetry=tel, device=info), str(exc)))
                else:
                    blocks_m[i].update(ran=True, faulted=True, fault=str(exc), ticks=0)
                break
            results.append((i, res, ""))
            if i < last and b.rest_s > 0:
                say(f"rest {b.rest_s:g} s")
                device.wait(b.rest_s)
        for n, (i, res, fault_line) in enumerate(results):
            # the rest before block i is in block i-1's telemetry (read while waiting)
            prev = results[n - 1][1].telemetry if n and results[n - 1][0] == i - 1 else None
            blocks_m[i] = block_metrics(planned, i, res, cfg, rest_before=prev)
            if fault_line:
                blocks_m[i].update(faulted=True, fault=fault_line)
        summary = rec.close({"therapy_session": sid})
        rec = None
        metrics = {**combine_metrics(blocks_m), "blocks": blocks_m, "recorder": summary}
        if fault is not None:
            return complete_session(db, sid, status="faulted", metrics=metrics, error=str(fault))
        return complete_session(db, sid, status="completed", metrics=metrics)
    except BaseException as exc:
        for stop in (device.stop, device.disarm):   # the motors off before leaving (best effort)
            try:
                stop()
            except Exception:  # noqa: BLE001 - already leaving on another error
                pass
        if rec is not None:
            try:
                rec.close({"therapy_session": sid, "interrupted": True})
            except Exception:  # noqa: BLE001 - the log is recoverable anyway
                pass
        why = str(exc) if isinstance(exc, FivebarError) else (type(exc).__name__ + (f": {exc}" if str(exc) else ""))
        try:
            interrupt_session(db, sid, why)
        except Exception:  # noqa: BLE001 - reconcile_interrupted marks it later
            pass
        raise
