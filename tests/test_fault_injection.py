"""Fault injection in the native simulator: the device reaches its safe state (motors off, a
latched fault naming its cause) within the stated time, and keeps its record.

Every reaction time is MEASURED from tick stamps: the injection tick is the simulator's tick
counter when the stdin ``inject``/``set`` command ran; "motors off" is the first row of the
simulator's ``--truth`` file (the plant's own record of the HAL outputs) with ``enabled = 0``
and both duties 0; the fault tick is the first telemetry frame in FAULT.  Truth row ``n`` is
the tick the core numbers ``n + 1`` (the core counts its first tick as 1).

The trajectory is built here (a rest-to-rest quintic out and back on both joints, 15 degrees
in 1 s each way), not by the planner, so these tests check the safety chain alone.  The
expected limits come from the issue (watchdog <= 100 ms, e-stop within one tick, stall
fault within 20 ms) and from first principles (a following error L reached at speed v
after (L - e0) / v).  ``bench/bench_faults.py`` prints the same scenarios as a table
(docs/safety.md).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fivebar_host.errors import InputError, PlanError
from fivebar_host.planning.fixedpoint import FixedTrajectory
from fivebar_host.link.client import CommandRefused, Device
from fivebar_host.link.clock import SimClock
from fivebar_host.link.config import DeviceConfig
from fivebar_host.link.sim import NativeSim
from fivebar_host.protocol import framing
from fivebar_host.protocol import messages as M
from support.simavr import avr_native_sim
from support.trajectories import CPR, ZERO_DEG, quintic_out_and_back

COUNTS_PER_DEG = CPR / 360.0
FAULT = int(M.State.FAULT)
RUNNING = int(M.State.RUNNING)


@pytest.fixture(scope="module")
def traj() -> dict[str, Any]:
    return quintic_out_and_back()


@pytest.fixture(scope="module")
def fixed(traj) -> FixedTrajectory:
    return FixedTrajectory.from_plan(traj)


# ------------------------------------------------------------------------------------ rig --

@dataclass
class Truth:
    """The simulator's truth file: per tick the HAL outputs as the plant saw them."""

    tick: np.ndarray
    duty: np.ndarray       # (n, 2) firmware duty units
    enabled: np.ndarray    # (n,) 0/1
    theta_deg: np.ndarray  # (n, 2) true link angles

    @classmethod
    def read(cls, path: Path) -> "Truth":
        header = path.open().readline().strip().split(",")
        if "enabled" in header:    # native simulator
            a = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(0, 16, 17, 20, 2, 3), ndmin=2)
            return cls(a[:, 0].astype(np.int64), a[:, 1:3].astype(np.int64), a[:, 3].astype(np.int64), a[:, 4:6])
        # simavr harness: tick,t_s,theta1_rad,theta2_rad,x_mm,z_mm,duty0,duty1,count0,count1 (duty as a
        # fraction of the supply at the H-bridge output, 0 when the driver is in standby), then the
        # power stage's columns by name (i1_A, i2_A, sense1_V, ...: test_power_faults.py)
        a = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(0, 6, 7, 2, 3), ndmin=2)
        duty = np.round(a[:, 1:3] * 1024).astype(np.int64)
        return cls(a[:, 0].astype(np.int64), duty, np.any(duty != 0, axis=1).astype(np.int64),
                   np.degrees(a[:, 3:5]))

    def excursion_deg(self, t0: int, t1: int, joint: int) -> float:
        """Largest |theta - theta(t0)| of a joint over truth ticks t0..t1 (degrees)."""
        sel = (self.tick >= t0) & (self.tick <= t1)
        th = self.theta_deg[sel, joint]
        return float(np.max(np.abs(th - th[0]))) if th.size else float("nan")

    def first_off(self, from_tick: int) -> int | None:
        """First truth tick >= from_tick with the driver disabled and both duties 0."""
        sel = (self.tick >= from_tick) & (self.enabled == 0) & np.all(self.duty == 0, axis=1)
        idx = np.flatnonzero(sel)
        return int(self.tick[idx[0]]) if idx.size else None

    def driven_at(self, tick: int) -> bool:
        i = np.flatnonzero(self.tick == tick)
        return bool(i.size and self.enabled[i[0]] == 1)


class Rig:
    """A lockstep simulator with a truth file, a connected host, configured, zeroed, uploaded."""

    def __init__(self, tmp: Path, fixed: FixedTrajectory, traj: dict[str, Any], *,
                 config: DeviceConfig | None = None, eeprom: Path | None = None,
                 before_connect: list[str] = (), board: str | None = None) -> None:
        self.truth_path = tmp / "truth.csv"
        if board is None:
            self.sim = NativeSim(lockstep=True, truth_file=str(self.truth_path),
                                 eeprom_file=str(eeprom) if eeprom else None)
        else:      # the real AVR firmware in the simavr harness, against the same plant
            extra = ["--truth", str(self.truth_path)]
            if eeprom:
                extra += ["--eeprom", str(eeprom)]
            self.sim = avr_native_sim(board, extra)
        for line in before_connect:
            assert self.sim.command(line).startswith("ok"), line
        # heartbeats 5x faster than the watchdog: a live host never trips it
        self.dev = Device(self.sim.port, SimClock(self.sim, max_step_ticks=5), keep_telemetry=200000,
                          heartbeat_s=0.02)
        self.fixed = fixed
        self.core_offset = -1      # native: core tick n runs in truth row n - 1
        self.config = (config or DeviceConfig(heartbeat_timeout_ms=100)).for_plan(traj)
        self.dev.configure(self.config)
        self.dev.zero()
        self.dev.upload(fixed)

    def start(self, cycles: int = 1) -> int:
        if self.sim.avr_board:
            # the harness's tick minus the firmware's tick counter, measured at a tick boundary
            # (2 on the Uno: the AVR boots first); core tick c runs in truth row c + offset
            import json
            st = json.loads(self.sim.command("stats"))
            self.core_offset = int(st["tick"]) - int(st["fw_ticks"])
        self.dev.arm()
        self.dev.start(cycles)
        return self.sim.tick

    def inject(self, line: str) -> int:
        """Runs a simulator stdin command; returns the tick it took effect at (truth numbering)."""
        reply = self.sim.command(line)
        assert reply.startswith("ok"), f"{line!r}: {reply}"
        return self.sim.tick

    def truth_tick(self, core_tick: int) -> int:
        """The truth row (simulator tick) in which the core's tick ``core_tick`` ran."""
        return int(core_tick) + self.core_offset

    def telemetry(self) -> list[M.Telemetry]:
        return [t for t, _ in self.dev.telemetry_buffer]

    def first_fault_tick(self, after_core_tick: int = 0) -> tuple[int, int] | None:
        """(core tick, fault bits) of the first fault after a core tick: the device's Fault event
        (events are queued until sent, telemetry may drop frames on a slow link), else the
        first telemetry frame in FAULT."""
        for e, _ in self.dev.events:
            if e.kind == int(M.EventKind.FAULT) and e.tick > after_core_tick:
                return int(e.tick), int(e.fault)
        for t in self.telemetry():
            if t.tick > after_core_tick and t.state == FAULT:
                return int(t.tick), int(t.fault)
        return None

    def close(self) -> Truth:
        try:
            self.dev.close()
        finally:
            self.sim.close()
        return Truth.read(self.truth_path)


def peak_speed_tick(fixed: FixedTrajectory, joint: int = 0) -> tuple[int, float]:
    """(tick index within the run, counts/tick) of the fastest setpoint step of a joint."""
    sp = fixed.predict_setpoints(1)[:, joint].astype(np.float64) / 65536.0
    v = np.diff(sp)
    k = int(np.argmax(np.abs(v)))
    return k, float(abs(v[k]))


def run_until(rig: Rig, truth_tick: int) -> None:
    """Step the simulator (with host polling and heartbeats) up to a truth tick."""
    while rig.sim.tick < truth_tick - 10:
        rig.dev.poll(0.005)
    if rig.sim.tick < truth_tick:
        rig.sim.step(truth_tick - rig.sim.tick)
        rig.dev.poll(0.0)


def running_start_core_tick(rig: Rig) -> int:
    # (the first RUNNING tick reaches the host in the next TelemetryBatch: up to 8 ticks on)
    for _ in range(10):
        for t in rig.telemetry():
            if t.state == RUNNING:
                return int(t.tick)
        rig.dev.wait(0.005)
    raise AssertionError("the device never reported RUNNING")


# ----------------------------------------------------------------------------- scenarios --
# Each returns a dict of measured numbers; the tests assert them, bench_faults.py prints them.

def scenario_heartbeat_loss(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    rig = Rig(tmp, fixed, traj, config=DeviceConfig(heartbeat_timeout_ms=100), board=board)
    try:
        rig.start()
        rig.dev.wait(0.3)
        rig.dev.command(M.Heartbeat(host_time_ms=1))       # the last frame the host ever sends
        last_sent = rig.sim.tick
        rig.sim.step(400)                                  # the host goes silent
        rig.dev.drain()
        fault = rig.first_fault_tick()
        st = rig.dev.status()
    finally:
        truth = rig.close()
    off = truth.first_off(last_sent)
    end = int(truth.tick[-1])
    return {"last_heartbeat_tick": last_sent, "motors_off_tick": off,
            "fall_after_off_deg": [truth.excursion_deg(off, end, j) for j in (0, 1)] if off else None,
            "fall_window_ms": end - off if off else None,
            "reaction_ms": None if off is None else off - last_sent,
            "fault_tick": fault and fault[0] - 1, "fault": st["fault"], "state": st["state"]}


def scenario_estop_pin(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        rig.start()
        k, _ = peak_speed_tick(fixed)
        run_until(rig, rig.sim.tick + k)
        driven_before = rig.sim.tick - 1
        t_inj = rig.inject("inject estop 1")
        rig.sim.step(20)
        rig.dev.poll(0.0)
        rig.dev.drain()
        with pytest.raises(CommandRefused, match="FAULT_ACTIVE"):
            rig.dev.clear_fault()                          # the button is still pressed
        rig.inject("inject estop 0")
        rig.dev.clear_fault()
        st = rig.dev.status()
        fault = rig.first_fault_tick()
    finally:
        truth = rig.close()
    off = truth.first_off(t_inj)
    return {"inject_tick": t_inj, "driven_before": truth.driven_at(driven_before), "motors_off_tick": off,
            "reaction_ticks": None if off is None else off - t_inj,
            "fault_bits": fault and fault[1], "state_after_clear": st["state"]}


def scenario_estop_command(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        rig.start()
        rig.dev.wait(0.4)
        t_send = rig.sim.tick
        rig.dev.estop()
        st = rig.dev.status()
    finally:
        truth = rig.close()
    off = truth.first_off(t_send)
    return {"send_tick": t_send, "motors_off_tick": off, "reaction_ticks": None if off is None else off - t_send,
            "fault": st["fault"], "state": st["state"], "baud": int(rig.dev.info.baud)}


def estop_reaction_bound_ticks(board: str | None, baud: int) -> int:
    """Ticks from the host's write of an EStop to the first truth row with the motors off.

    Native: 0 (no modelled UART; the poll after the write decodes it).  simavr: the wire time
    of a Heartbeat frame that may precede it plus the EStop frame itself (8N1: 10 bits a byte),
    plus at most one tick in which the main loop is held off (the tick ISR, a poll step in
    progress), rounded up to whole ticks (docs/safety.md, H-ESTOP-CMD)."""
    if board is None:
        return 0
    wire_bytes = len(framing.encode_frame(M.Heartbeat.ID, 0, M.Heartbeat(host_time_ms=0).pack())) + \
        len(framing.encode_frame(M.EStop.ID, 0, M.EStop().pack()))
    wire_ms = wire_bytes * 10 / baud * 1000.0
    return math.ceil(wire_ms + 1.0)


def scenario_stall(tmp: Path, fixed, traj, ferr_limit_deg: float, board: str | None = None) -> dict[str, Any]:
    rig = Rig(tmp, fixed, traj, config=DeviceConfig(heartbeat_timeout_ms=100, ferr_limit_deg=ferr_limit_deg), board=board)
    try:
        rig.start()
        rig.dev.wait(0.05)
        k, v = peak_speed_tick(fixed)
        start = running_start_core_tick(rig) - 1          # truth numbering
        run_until(rig, start + k)
        t_inj = rig.inject("inject stall 0 1")
        rig.dev.wait(0.45)                                 # the host stays alive (heartbeats)
        fault = rig.first_fault_tick(t_inj)
        st = rig.dev.status()
    finally:
        truth = rig.close()
    off = truth.first_off(t_inj)
    return {"inject_tick": t_inj, "speed_counts_per_tick": v, "ferr_limit_deg": ferr_limit_deg,
            "fault_tick": fault and fault[0] - 1, "fault": st["fault"], "fault_joint": st["fault_joint"],
            "reaction_ms": None if fault is None else fault[0] - 1 - t_inj,
            "motors_off_ms": None if off is None else off - t_inj}


def scenario_encoder_cut(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        rig.start()
        rig.dev.wait(0.05)
        k, v = peak_speed_tick(fixed, joint=1)
        start = running_start_core_tick(rig) - 1
        run_until(rig, start + k)
        t_inj = rig.inject("inject encoder_cut 1 1")
        rig.dev.wait(0.6)
        fault = rig.first_fault_tick(t_inj)
        st = rig.dev.status()
        rig.inject("inject encoder_cut 1 0")
        rig.dev.clear_fault()
        st2 = rig.dev.status()
        with pytest.raises(CommandRefused, match="NOT_ZEROED|NOT_AT_START"):
            rig.dev.arm()                                  # a lost count must not be trusted
    finally:
        truth = rig.close()
    off = truth.first_off(t_inj)
    # what the link did while its encoder was blind: the planned motion over the same time
    planned = abs(float(np.diff(fixed.predict_setpoints(1)[:, 1].astype(float))[k:k + (off or t_inj) - t_inj].sum())
                  / 65536.0 / COUNTS_PER_DEG) if off else None
    return {"inject_tick": t_inj, "fault": st["fault"], "fault_joint": st["fault_joint"],
            "reaction_ms": None if fault is None else rig.truth_tick(fault[0]) - t_inj,
            "motors_off_ms": None if off is None else off - t_inj, "zeroed_after_clear": st2["zeroed"],
            "excursion_deg": truth.excursion_deg(t_inj, off or t_inj, 1), "planned_deg": planned}


def scenario_finger_spasticity(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    """The finger's stiffness doubles every 100 ms while the device moves it, as in a spastic catch."""
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        k0 = float(rig.sim.command("get finger_k_N_per_mm").split()[2])
        rig.start()
        rig.dev.wait(0.1)
        k = k0
        t_last = rig.sim.tick
        fault = None
        for _ in range(24):
            k *= 2.0
            t_last = rig.inject(f"set finger_k_N_per_mm {k:.6g}")
            rig.dev.wait(0.1)
            fault = rig.first_fault_tick()
            if fault:
                break
        rig.sim.step(20)
        rig.dev.drain()
        st = rig.dev.status()
        pwm = np.array([t.pwm for t in rig.telemetry()])
    finally:
        truth = rig.close()
    off = truth.first_off(t_last)
    return {"k0_N_per_mm": k0, "k_at_fault_N_per_mm": k, "fault": st["fault"], "state": st["state"],
            "fault_tick": fault and rig.truth_tick(fault[0]), "motors_off_tick": off,
            "off_after_fault_ms": None if (off is None or fault is None) else off - rig.truth_tick(fault[0]),
            "max_abs_pwm": int(np.abs(pwm).max()), "pwm_limit": rig.config.to_fields()["pwm_limit"][0]}


def scenario_imu_absent(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    rig = Rig(tmp, fixed, traj, before_connect=["inject imu_absent 1"], board=board)
    try:
        rig.start()
        rig.dev.wait(0.5)
        st = rig.dev.status()
        tel = rig.telemetry()
    finally:
        rig.close()
    ticks = np.array([t.tick for t in tel])
    flags = np.array([t.flags for t in tel])
    return {"state": st["state"], "imu_errors": st["imu_errors"],
            "imu_ok_frames": int(np.count_nonzero(flags & int(M.Flags.IMU_OK))),
            "telemetry_contiguous": bool(np.all(np.diff(ticks) == 1)), "frames": int(ticks.size)}


def scenario_imu_fails_mid_run(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    """The MPU-6050 stops answering mid-run (NACK: power or wire lost).  A bus the slave holds
    (transfers that never finish) is scenario_i2c_stuck."""
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        rig.start()
        rig.dev.wait(0.3)
        t_inj = rig.inject("inject imu_absent 1")
        rig.dev.wait(0.3)
        st = rig.dev.status()
        lost = [e for e, _ in rig.dev.events if e.kind == int(M.EventKind.IMU_LOST)]
        tel = [t for t in rig.telemetry() if t.tick > t_inj]
    finally:
        rig.close()
    ticks = np.array([t.tick for t in tel])
    fresh_after = [t.tick for t in tel if t.flags & int(M.Flags.IMU_NEW) and t.tick > (lost[0].tick if lost else 0)]
    return {"inject_tick": t_inj, "lost_event_tick": rig.truth_tick(lost[0].tick) if lost else None,
            "reaction_ms": rig.truth_tick(lost[0].tick) - t_inj if lost else None, "state": st["state"],
            "imu_errors": st["imu_errors"], "telemetry_contiguous": bool(np.all(np.diff(ticks) == 1)),
            "frames": int(ticks.size), "fresh_samples_after_loss": len(fresh_after)}


def _sim_stats(rig: Rig) -> dict[str, Any]:
    """The simulator's own counters: the harness's JSON line, or the native key=value line."""
    import json
    line = rig.sim.command("stats")
    if rig.sim.avr_board:
        return json.loads(line)
    return {k: (v if "," in v or "." in v else int(v)) for k, v in (kv.split("=", 1) for kv in line.split()[1:])}


def scenario_i2c_stuck(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    """The IMU's slave holds the I2C bus mid-run (SDA/SCL low: a transfer the firmware starts
    never completes), then lets go.  Expected (firmware/core/src/imu.cpp, hal_avr.cpp): the tick
    never waits for the bus, IMU_LOST names a timeout (value 4) within kImuBusyTicks = 3 ticks,
    telemetry drops FL_IMU_OK / FL_IMU_NEW, a retry (i2c_recover + re-init) every 250 ticks,
    the motion goes on (the IMU is not in the control loop), and after the release IMU_OK
    comes back within one retry period."""
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        rig.start(cycles=2)
        rig.dev.wait(0.3)
        s0 = _sim_stats(rig)
        st0 = rig.dev.status()
        t_inj = rig.inject("inject i2c_stuck 1")
        rig.dev.wait(0.8)
        st_stuck = rig.dev.status()
        s1 = _sim_stats(rig)
        t_rel = rig.inject("inject i2c_stuck 0")
        rig.dev.wait(0.6)
        st_end = rig.dev.status()
        s2 = _sim_stats(rig)
        events = [e for e, _ in rig.dev.events]
        tel = list(rig.telemetry())
    finally:
        rig.close()
    inj_core = t_inj - rig.core_offset
    rel_core = t_rel - rig.core_offset
    lost = [e for e in events if e.kind == int(M.EventKind.IMU_LOST) and e.tick > inj_core]
    back = [e for e in events if e.kind == int(M.EventKind.IMU_OK) and e.tick > rel_core]
    during = [t for t in tel if lost and lost[0].tick < t.tick <= rel_core]
    ticks = np.array([t.tick for t in tel])
    new = np.array([t.tick for t in tel if t.flags & int(M.Flags.IMU_NEW)])
    gaps = np.diff(new) if new.size > 1 else np.zeros(0, np.int64)
    running = [t for t in tel if t.state == RUNNING]
    # the motion went on: setpoints bit-exact with the plan through the whole stuck window
    t0 = running[0].tick
    idx = np.array([t.tick - t0 for t in running])
    sp = np.array([t.sp for t in running], dtype=np.int64)
    pred = fixed.predict_setpoints(2)
    pos = np.array([t.pos for t in running if inj_core < t.tick <= rel_core], dtype=np.float64)
    # the host's record of it: the session log's IMU health names the gap
    from fivebar_host.logs.analysis import analyze_log
    write_log(tmp / "stuck.mcap", tel, traj)
    log_imu = analyze_log(tmp / "stuck.mcap").summary["imu"]
    out = {"inject_tick": t_inj, "release_tick": t_rel,
           "reaction_ms": rig.truth_tick(lost[0].tick) - t_inj if lost else None,
           "lost_value": int(lost[0].value) if lost else None, "lost_events": len(lost),
           "recovery_ms": rig.truth_tick(back[0].tick) - t_rel if back else None,
           "stale_frames_flag_ok": sum(1 for t in during if t.flags & int(M.Flags.IMU_OK)),
           "stale_frames_flag_new": sum(1 for t in during if t.flags & int(M.Flags.IMU_NEW)),
           "stale_frames": len(during), "longest_sample_gap_ticks": int(gaps.max()) if gaps.size else None,
           "imu_errors_during": st_stuck["imu_errors"] - st0["imu_errors"],
           "imu_errors_after": st_end["imu_errors"] - st_stuck["imu_errors"],
           "state_stuck": st_stuck["state"], "state_end": st_end["state"], "fault_end": st_end["fault"],
           "overruns": st_end["overruns"], "tick_cycles_max": st_end["tick_cycles_max"],
           "telemetry_contiguous": bool(np.all(np.diff(ticks) == 1)),
           "telemetry_missing": int(np.sum(np.diff(ticks) - 1)), "tx_dropped": st_end["tx_dropped"],
           "telemetry_gaps": int(np.count_nonzero(np.diff(ticks) > 1)),
           "setpoints_bit_exact": bool(idx.max() < pred.shape[0] and np.array_equal(sp, pred[idx])),
           "moved_while_stuck_counts": float(np.ptp(pos, axis=0).max()) if pos.size else 0.0,
           "fresh_after_release": int(np.count_nonzero(new > rel_core)),
           "log_imu_gaps": log_imu["gaps"], "log_longest_gap_ticks": log_imu["longest_gap_ticks"],
           "log_imu_frozen": log_imu["frozen"]}
    if board is None:
        out["hung_ticks"] = s1["i2c_hung_ticks"] - s0["i2c_hung_ticks"]
        out["recoveries_during"] = s1["i2c_recoveries"] - s0["i2c_recoveries"]
    else:
        out["hung_ticks"] = None
        out["held_twcr_writes"] = s1["i2c_held_writes"] - s0["i2c_held_writes"]
        out["recoveries_during"] = s1["i2c_recoveries"] - s0["i2c_recoveries"]
        out["hal_timeouts_during"] = s1["i2c_timeouts"] - s0["i2c_timeouts"]
        out["avr_tick_cycles_max"] = s2["tick_cycles_max"]
        out["avr_tick_reentries"] = s2["tick_reentries"]
    return out


def scenario_encoder_noise(tmp: Path, fixed, traj, rate_per_s: float = 100.0, joint: int = 0,
                           board: str | None = None) -> dict[str, Any]:
    """Noise on one encoder's lines mid-run: ``rate_per_s`` impossible transitions (both lines at
    once) per second plus single-line glitches (inject encoder_noise J RATE).  The contract
    (supervisor): >= 100 impossible transitions/s on a joint latch ENCODER naming that joint
    within 50 ms, motors off in that tick."""
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        rig.start()
        rig.dev.wait(0.3)
        s0 = _sim_stats(rig)
        t_inj = rig.inject(f"inject encoder_noise {joint} {rate_per_s:g}")
        rig.dev.wait(0.2)
        s1 = _sim_stats(rig)
        rig.inject(f"inject encoder_noise {joint} 0")
        fault = rig.first_fault_tick(t_inj - rig.core_offset)
        st = rig.dev.status()
    finally:
        truth = rig.close()
    off = truth.first_off(t_inj)
    if board is None:
        injected = s1[f"enc_noise{joint}"] - s0[f"enc_noise{joint}"]
        counted = (s1[f"enc_errors{joint}"] - s0[f"enc_errors{joint}"]) & 0xFF
        other = (s1[f"enc_errors{1 - joint}"] - s0[f"enc_errors{1 - joint}"]) & 0xFF
    else:
        injected = s1["noise_impossible"][joint] - s0["noise_impossible"][joint]
        counted = (s1["enc_errors"][joint] - s0["enc_errors"][joint]) & 0xFF
        other = (s1["enc_errors"][1 - joint] - s0["enc_errors"][1 - joint]) & 0xFF
    return {"inject_tick": t_inj, "rate_per_s": rate_per_s, "joint": joint,
            "injected_impossible": injected, "counted_by_hal": counted, "counted_other_joint": other,
            "window_ticks": int(s1["tick"]) - int(s0["tick"]),
            "fault": st["fault"], "fault_joint": st["fault_joint"], "state": st["state"],
            "reaction_ms": None if fault is None else rig.truth_tick(fault[0]) - t_inj,
            "motors_off_ms": None if off is None else off - t_inj}


def scenario_imu_frozen(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    """The MPU-6050's data registers stop updating mid-run (inject imu_stuck: it still answers,
    with the same 14 bytes).  The firmware sees fresh samples; the host's analysis must flag the
    bit-identical run.  Returns the analysis of the recorded log and of the CLI's --json."""
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        rig.start()
        rig.dev.wait(0.4)
        t_inj = rig.inject("inject imu_stuck 1")
        rig.dev.wait(0.3)
        t_rel = rig.inject("inject imu_stuck 0")
        rig.dev.wait(0.5)
        tel = list(rig.telemetry())
    finally:
        rig.close()
    log = tmp / "frozen.mcap"
    write_log(log, tel, traj)
    from fivebar_host.logs.analysis import analyze_log
    imu = analyze_log(log).summary["imu"]
    return {"inject_tick": t_inj, "release_tick": t_rel, "inject_core_tick": t_inj - rig.core_offset,
            "release_core_tick": t_rel - rig.core_offset, "imu": imu, "log": str(log)}


def write_log(path: Path, tel: list[M.Telemetry], traj: dict[str, Any]) -> None:
    """A session log of the rig's telemetry (the fields the session recorder writes)."""
    import json
    from fivebar_host.link.recorder import Recorder
    names = {int(v): v.name for v in M.State}
    from fivebar_host.mechanism.design import PAPER_DESIGN
    with Recorder(path) as rec:
        # the analysis reads the design from traj.json (the planner writes it; this one is hand-made)
        rec.add_attachment("traj.json", json.dumps({"design": PAPER_DESIGN.to_dict(), **traj}).encode())
        for t in tel:
            rec.add_telemetry({"tick": t.tick, "state": names[t.state], "flags": t.flags, "fault": t.fault,
                               "sp_q16": list(t.sp), "pos_counts": list(t.pos), "pwm": list(t.pwm),
                               "accel_raw": list(t.accel), "gyro_raw": list(t.gyro), "imu_tick": t.imu_tick})


def scenario_bad_frames(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    """While RUNNING, a second writer on the same pty injects bad frames between the host's."""
    import serial

    rig = Rig(tmp, fixed, traj, board=board)
    try:
        rig.start()
        rig.dev.wait(0.1)
        before = rig.dev.status()
        good = framing.encode_frame(M.GetStatus.ID, 7, b"")
        bad_crc = bytearray(framing.encode_frame(M.Heartbeat.ID, 9, M.Heartbeat(host_time_ms=5).pack()))
        bad_crc[-2] ^= 0x01                                   # one bit flipped in the CRC
        truncated = good[:2] + b"\x00"                        # a frame cut off by a reset
        oversized = bytes([0x22]) * 300 + b"\x00"             # longer than MAX_ENCODED
        garbage = bytes([0x55]) * 10 + b"\x00"                # COBS block running past the end
        replay = framing.encode_frame(M.Start.ID, 200, M.Start(cycles=3).pack())   # a stale Start
        out_of_order = framing.encode_frame(M.TrajChunk.ID, 201, M.TrajChunk(offset=96, data=b"\x01" * 8).pack())
        with serial.Serial(rig.sim.port, timeout=0) as inj:
            for blob in (bytes(bad_crc), truncated, oversized, garbage, replay, out_of_order):
                # at most 32 bytes a tick: a burst larger than the Uno's 128 B RX ring would be an
                # overrun (bytes lost, frames merged), a different fault from the one under test.
                # The host stays quiet meanwhile (< 50 ms, well inside the watchdog), so that none
                # of its own frames lands inside an injected one.
                for i in range(0, len(blob), 32):
                    inj.write(blob[i:i + 32])
                    inj.flush()
                    rig.sim.step(1)
                rig.sim.step(4)
            rig.dev.poll(0.0)
        rig.dev.wait(0.2)
        after = rig.dev.status()
        tel = rig.telemetry()
        missing_counted = rig.dev.stats.telemetry_missing
    finally:
        rig.close()
    ticks = np.array([t.tick for t in tel])
    running = [t for t in tel if t.state == RUNNING]
    # setpoints by tick (robust to telemetry frames a slow link dropped, which are counted)
    t0 = running[0].tick
    idx = np.array([t.tick - t0 for t in running])
    sp = np.array([t.sp for t in running], dtype=np.int64)
    pred = fixed.predict_setpoints(1)
    ok = bool(idx.max() < pred.shape[0] and np.array_equal(sp, pred[idx]))
    return {"bad_frames_counted": after["rx_bad_frames"] - before["rx_bad_frames"], "bad_frames_sent": 4,
            "state": after["state"], "fault": after["fault"],
            "telemetry_contiguous": bool(np.all(np.diff(ticks) == 1)),
            "missing_ticks": int(np.sum(np.diff(ticks) - 1)), "missing_counted": missing_counted,
            "setpoints_unchanged": ok, "running_ticks": int(idx.max() + 1)}


def scenario_power_cycle(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    rig = Rig(tmp, fixed, traj, eeprom=tmp / "eeprom.bin", board=board)
    try:
        rig.start()
        rig.dev.wait(1.5)                                   # the EEPROM writer finishes its records
        t_inj = rig.inject("inject power_cycle")
        rig.dev.stats = type(rig.dev.stats)()
        # a host reconnects after the board has booted (it sees the Boot event, or waits as
        # after a DTR reset); an Identify in the very first ticks after the reset loses its
        # IdentifyReply on the Uno build (reported: commands.cpp ignores send()'s result)
        rig.sim.step(20)
        info = rig.dev.connect()
        st = rig.dev.status()
        refused = None
        try:
            rig.dev.arm()
        except CommandRefused as exc:
            refused = exc.code_name
        # zero again at the reference pose: the restored trajectory plays bit for bit
        rig.inject(f"pose {ZERO_DEG[0]} {ZERO_DEG[1]}")
        rig.dev.zero()
        rig.dev.arm()
        rig.dev.start(1)
        rig.dev.wait(0.6)
        tel = list(rig.telemetry())
    finally:
        truth = rig.close()
    off = truth.first_off(t_inj)
    running = [t for t in tel if t.state == RUNNING and t.tick < 1_000_000]
    # the run after the power cycle: ticks restart from 1, take the last RUNNING stretch
    ticks = np.array([t.tick for t in running])
    cut = np.flatnonzero(np.diff(ticks) != 1)
    run2 = running[cut[-1] + 1:] if cut.size else running
    sp = np.array([t.sp for t in run2], dtype=np.int64)
    pred = fixed.predict_setpoints(1)[: sp.shape[0]]
    return {"inject_tick": t_inj, "motors_off_tick": off, "reaction_ticks": None if off is None else off - t_inj,
            "reset_cause": info.reset_cause, "state": st["state"], "zeroed": st["zeroed"],
            "traj_valid": st["traj_valid"], "configured": "CONFIGURED" in st["flags_names"],
            "arm_refused": refused, "restored_setpoints_match": bool(sp.size and np.array_equal(sp, pred)),
            "restored_ticks_checked": int(sp.shape[0])}


def scenario_upload_cut_short(tmp: Path, fixed, traj, board: str | None = None) -> dict[str, Any]:
    rig = Rig(tmp, fixed, traj, board=board)
    try:
        blob = bytearray(fixed.to_blob())
        other = bytes(b ^ 0x5A for b in blob)               # another trajectory's bytes
        crc = framing.crc16(other) if hasattr(framing, "crc16") else _crc16(other)
        n_seg = len(blob) // M.Segment.SIZE
        # 1. cut short: begin, one chunk, then nothing (the host died); then a commit attempt
        begin_when_idle(rig, M.TrajBegin(n_segments=n_seg, total_bytes=len(other), crc16=crc))
        rig.dev.command(M.TrajChunk(offset=0, data=other[:M.CHUNK_BYTES]))
        ack_short, _ = rig.dev.command(M.TrajCommit(), check=False)
        # 2. complete but corrupted in transit: the CRC does not match
        begin_when_idle(rig, M.TrajBegin(n_segments=n_seg, total_bytes=len(other), crc16=crc ^ 1))
        for off in range(0, len(other), M.CHUNK_BYTES):
            rig.dev.command(M.TrajChunk(offset=off, data=other[off:off + M.CHUNK_BYTES]))
        ack_crc, _ = rig.dev.command(M.TrajCommit(), check=False)
        st = rig.dev.status()
        rig.start()
        rig.dev.wait(0.6)
        running = [t for t in rig.telemetry() if t.state == RUNNING]
        gaps = rig.dev.stats.telemetry_gaps
    finally:
        rig.close()
    sp = np.array([t.sp for t in running], dtype=np.int64).reshape(-1, 2)
    # each tick against its own prediction (a counted telemetry gap leaves ticks out, it does
    # not shift the rest); the run starts at the first RUNNING tick received
    k = np.array([t.tick for t in running], dtype=np.int64) - (running[0].tick if running else 0)
    pred = fixed.predict_setpoints(1)
    inside = k < pred.shape[0]
    same = bool(sp.shape[0] > 400 and np.array_equal(sp[inside], pred[k[inside]]))
    return {"commit_short": M.ErrorCode(ack_short.result).name, "commit_bad_crc": M.ErrorCode(ack_crc.result).name,
            "traj_valid": st["traj_valid"], "previous_plays_bit_exact": same,
            "ticks_checked": int(np.count_nonzero(inside)), "telemetry_gaps": gaps,
            "first_mismatch": None if same or not sp.size else
            int(np.argmax(np.any(sp[inside] != pred[k[inside]], axis=1))) if inside.any() else -1}


def begin_when_idle(rig: Rig, msg: Any) -> None:
    """TrajBegin, retried while the device answers BUSY (the AVR build is still writing the
    previous trajectory to EEPROM, 3.3 ms a byte)."""
    for _ in range(100):
        ack, _ = rig.dev.command(msg, check=False)
        if ack.result != M.ErrorCode.BUSY:
            assert ack.result == M.ErrorCode.OK, M.ErrorCode(ack.result).name
            return
        rig.dev.wait(0.05)
    raise AssertionError("device stayed BUSY for 5 s")


def _crc16(data: bytes) -> int:
    from fivebar_host.planning.fixedpoint import crc16_ccitt_false
    return crc16_ccitt_false(data)


_HOST_CHILD = textwrap.dedent("""
    import sys, time
    from fivebar_host.link.client import Device
    from fivebar_host.link.config import DeviceConfig
    from fivebar_host.planning.fixedpoint import FixedTrajectory
    import json
    traj = json.loads(sys.argv[2])
    dev = Device(sys.argv[1], heartbeat_s=0.02)
    dev.configure(DeviceConfig(heartbeat_timeout_ms=100).for_plan(traj))
    dev.zero()
    dev.upload(FixedTrajectory.from_plan(traj))
    dev.arm()
    dev.start(1)
    print("RUNNING", flush=True)
    dev.wait(30.0)
""")


def scenario_host_killed(tmp: Path, fixed, traj) -> dict[str, Any]:
    """A real host process on the real-time simulator, killed with SIGKILL mid-run."""
    import json

    tmp.mkdir(parents=True, exist_ok=True)
    truth_path = tmp / "truth_rt.csv"
    sim = NativeSim(lockstep=False, truth_file=str(truth_path))
    try:
        env = dict(os.environ)
        child = subprocess.Popen([sys.executable, "-c", _HOST_CHILD, sim.port, json.dumps(traj)],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        line = child.stdout.readline().decode().strip()
        assert line == "RUNNING", child.stderr.read().decode()[-2000:]
        time.sleep(0.3)
        before = dict(kv.split("=") for kv in sim.command("state").split()[1:])
        child.send_signal(signal.SIGKILL)
        child.wait()
        kill_tick = int(sim.command("state").split()[1].split("=")[1])
        time.sleep(0.5)
    finally:
        sim.close()
    truth = Truth.read(truth_path)
    off = truth.first_off(kill_tick - 200)
    # motors were on when the host died, and went off within the watchdog after its last frame
    return {"kill_tick": kill_tick, "driven_before_kill": before.get("enabled") == "1",
            "motors_off_tick": off, "off_after_kill_ms": None if off is None else off - kill_tick}


# ---------------------------------------------------------------------------------- tests --
# "native": firmware core + simulated HAL; "simavr-uno": the real AVR firmware (Uno build) in
# simavr harness against the same plant (which has the same injections: encoder cut, finger
# stiffness, IMU absent; the Uno's core tick c runs in the harness's truth row c + 2).

BOARDS = [pytest.param(None, id="native"), pytest.param("uno", id="simavr-uno", marks=pytest.mark.avr)]

@pytest.mark.parametrize("board", BOARDS)
def test_heartbeat_loss_stops_the_motors_within_100_ms(tmp_path, fixed, traj, board):
    r = scenario_heartbeat_loss(tmp_path, fixed, traj, board=board)
    assert r["state"] == "FAULT" and r["fault"] == ["HEARTBEAT"], r
    assert r["reaction_ms"] is not None and r["reaction_ms"] <= 100, r
    assert r["reaction_ms"] >= 90, r      # and not early: the watchdog waits its configured 100 ms


def test_host_process_killed_mid_run_stops_the_motors(tmp_path, fixed, traj):
    # Real time: on a machine saturated by other jobs the live host itself can miss its 100 ms
    # watchdog before the kill (then the motors are off already and nothing is measured);
    # such a run is repeated, up to three times.
    for attempt in range(3):
        r = scenario_host_killed(tmp_path / f"try{attempt}", fixed, traj)
        if r["driven_before_kill"]:
            break
    assert r["driven_before_kill"], r
    # the last heartbeat left at most 20 ms before the kill: off within 100 ms of it
    assert r["off_after_kill_ms"] is not None and r["off_after_kill_ms"] <= 100, r


@pytest.mark.parametrize("board", BOARDS)
def test_estop_pin_sets_pwm_zero_in_the_same_tick(tmp_path, fixed, traj, board):
    r = scenario_estop_pin(tmp_path, fixed, traj, board=board)
    assert r["driven_before"], r
    assert r["reaction_ticks"] is not None and r["reaction_ticks"] <= 1, r
    assert r["fault_bits"] & int(M.Fault.ESTOP), r
    assert r["state_after_clear"] == "DISARMED", r


@pytest.mark.parametrize("board", BOARDS)
def test_estop_command_sets_pwm_zero_at_once(tmp_path, fixed, traj, board):
    r = scenario_estop_command(tmp_path, fixed, traj, board=board)
    assert r["state"] == "FAULT" and "ESTOP" in r["fault"], r
    # the core cuts the PWM in the poll that decodes the frame; simavr: its bytes cross the UART first
    bound = estop_reaction_bound_ticks(board, r["baud"])
    assert r["reaction_ticks"] is not None and r["reaction_ticks"] <= bound, (bound, r)


@pytest.fixture(scope="module")
def fast_traj() -> dict[str, Any]:
    return quintic_out_and_back(amplitude_deg=-30.0, half_s=0.5)   # peak 112 deg/s (0.51 counts/tick)


@pytest.mark.parametrize("board", BOARDS)
def test_stall_raises_following_error_within_20_ms(tmp_path, fast_traj, board):
    # A 1 degree limit (the tracking bound, 4.5 counts) and a stall at the fastest point
    # of a brisk motion: the error grows at v = 0.51 counts/tick, so (L - e0)/v <= 9 ms.
    fixed = FixedTrajectory.from_plan(fast_traj)
    r = scenario_stall(tmp_path, fixed, fast_traj, ferr_limit_deg=1.0, board=board)
    # joint 0 is locked; through the closed chain joint 1's error may cross its limit first
    assert "FOLLOWING_ERROR" in r["fault"] and r["fault_joint"] in (0, 1), r
    assert r["motors_off_ms"] is not None and r["motors_off_ms"] <= 20, r
    if board is None:   # same tick numbering as the core: the fault and the PWM cut coincide
        assert r["reaction_ms"] == r["motors_off_ms"], r


@pytest.mark.parametrize("ferr_limit_deg", [1.0, 8.0])
def test_stall_in_a_slow_motion_trips_when_the_error_reaches_the_limit(tmp_path, fixed, traj, ferr_limit_deg):
    # At 28 deg/s (0.128 counts/tick) a following-error check cannot be faster than (L - e0)/v:
    # 35 ms at 1 degree, 280 ms at DeviceConfig's default 8 degrees (docs/safety.md: H-STALL).
    # The supervisor's stall rule comes first: the setpoint 2 counts away from where the count
    # last changed, the error 2 counts on that side, |duty| > 400 -> FOLLOWING_ERROR + ENCODER
    # (a stall and a cut encoder wire look alike), i.e. within about 3 counts of travel.
    r = scenario_stall(tmp_path, fixed, traj, ferr_limit_deg=ferr_limit_deg)
    assert r["fault_joint"] == 0, r
    v = r["speed_counts_per_tick"]
    assert r["reaction_ms"] is not None, r
    if r["fault"] == ["FOLLOWING_ERROR"]:
        limit = ferr_limit_deg * COUNTS_PER_DEG
        assert (limit - 2.0) / v * 0.8 <= r["reaction_ms"] <= (limit + 2.0) / v + 3, r   # not spurious
    else:   # the stall rule: kEncoderStallTravel (3) counts of travel after the last count,
        # plus up to one count of lag and 3 ticks; the 20 ms figure against speed is a
        # benchmark (bench/bench_stall.py, docs/safety.md H-STALL), not asserted at one phase
        assert sorted(r["fault"]) == ["ENCODER", "FOLLOWING_ERROR"], r
        assert 1 <= r["reaction_ms"] <= 4.0 / v + 3, r
    assert r["motors_off_ms"] == r["reaction_ms"], r


@pytest.mark.parametrize("board", BOARDS)
def test_encoder_wire_cut_latches_a_fault_and_forces_a_new_zero(tmp_path, fixed, traj, board):
    r = scenario_encoder_cut(tmp_path, fixed, traj, board=board)
    assert set(r["fault"]) & {"ENCODER", "FOLLOWING_ERROR"} and r["fault_joint"] == 1, r
    assert r["motors_off_ms"] is not None and r["motors_off_ms"] == r["reaction_ms"], r
    assert r["reaction_ms"] <= 200, r


@pytest.mark.parametrize("board", BOARDS)
def test_spastic_finger_faults_and_never_exceeds_the_pwm_limit(tmp_path, fixed, traj, board):
    r = scenario_finger_spasticity(tmp_path, fixed, traj, board=board)
    assert r["state"] == "FAULT" and r["fault"], r
    # A motion fault must name the cause.  Measured: the Uno build latched ENCODER (high duty,
    # no count: the stiff finger stops the link) at 32x the stiffness, the native build
    # VELOCITY_LIMIT at 64x; which of them trips first depends on the tick at which the
    # host's stiffness steps land, so either is the right reaction.
    # STALL (the current at the clamp with no count) may join them in the same tick.
    assert set(r["fault"]) <= {"ENCODER", "VELOCITY_LIMIT", "FOLLOWING_ERROR", "STALL"}, r
    assert r["off_after_fault_ms"] == 0, r
    assert r["max_abs_pwm"] <= r["pwm_limit"], r


@pytest.mark.parametrize("board", BOARDS)
def test_imu_absent_is_reported_and_never_stalls_the_tick(tmp_path, fixed, traj, board):
    r = scenario_imu_absent(tmp_path, fixed, traj, board=board)
    assert r["state"] == "RUNNING" and r["imu_errors"] > 0 and r["imu_ok_frames"] == 0, r
    assert r["telemetry_contiguous"] and r["frames"] > 400, r


@pytest.mark.parametrize("board", BOARDS)
def test_imu_failing_mid_run_is_reported_within_a_few_ticks(tmp_path, fixed, traj, board):
    r = scenario_imu_fails_mid_run(tmp_path, fixed, traj, board=board)
    # the NACK at the first burst after the failure (one every BATCH_TICKS = 8 ticks), +1 in flight
    assert r["lost_event_tick"] is not None and 0 <= r["reaction_ms"] <= M.BATCH_TICKS + 2, r
    assert r["state"] == "RUNNING" and r["imu_errors"] >= 1 and r["fresh_samples_after_loss"] == 0, r
    assert r["telemetry_contiguous"], r


@pytest.mark.parametrize("board", BOARDS)
def test_stuck_i2c_bus_is_reported_never_stalls_the_tick_and_recovers(tmp_path, fixed, traj, board):
    r = scenario_i2c_stuck(tmp_path, fixed, traj, board=board)
    # named cause (4 = the transfer timed out, not a NACK) within kImuBusyTicks = 3 ticks of the
    # first burst after the injection (one every BATCH_TICKS = 8 ticks), +1 for the one in flight
    assert r["reaction_ms"] is not None and 0 <= r["reaction_ms"] <= M.BATCH_TICKS + 4 and r["lost_value"] == 4, r
    assert r["lost_events"] == 1, r           # one loss reported, the retries only counted
    assert r["stale_frames"] > 700 and r["stale_frames_flag_ok"] == 0 and r["stale_frames_flag_new"] == 0, r
    # the loss, then a retry (i2c_recover + re-init) every 250 ticks while held: 3 more in the
    # 800 ms, each one counted
    assert 3 <= r["imu_errors_during"] <= 5 and 2 <= r["recoveries_during"] <= 4, r
    assert r["longest_sample_gap_ticks"] >= 790, r
    # and the log says so: one gap as long, not mistaken for frozen data
    # (a telemetry gap, counted and bounded below, can also hide the one IMU sample its batch
    # carried: at most one more IMU gap per telemetry gap; with contiguous telemetry exactly one)
    assert 1 <= r["log_imu_gaps"] <= 1 + r["telemetry_gaps"], r
    assert r["log_longest_gap_ticks"] >= 790 and not r["log_imu_frozen"], r
    # the tick never waited for the bus; the motion went on, bit-exact, with no fault.  (The
    # Uno's one batch buffer can lose a record or two to a GetStatus reply mid-run: counted by
    # the device, never silent.)
    assert r["overruns"] == 0, r
    assert r["telemetry_contiguous"] if board is None else r["telemetry_missing"] == r["tx_dropped"] <= 4, r
    assert r["state_stuck"] == "RUNNING" and r["fault_end"] == [] and r["setpoints_bit_exact"], r
    assert r["moved_while_stuck_counts"] > 20, r
    # released: the next retry finds the bus free and IMU_OK comes back
    assert r["recovery_ms"] is not None and r["recovery_ms"] <= 260 and r["fresh_after_release"] > 100 // M.BATCH_TICKS, r
    if board is None:
        assert r["hung_ticks"] >= 9, r       # the started transfers really hung (3 ticks per retry)
    else:
        assert r["held_twcr_writes"] >= 3 and r["avr_tick_cycles_max"] < 16000 and r["avr_tick_reentries"] == 0, r


@pytest.mark.parametrize("board", BOARDS)
def test_encoder_noise_reaches_the_encoder_error_counter(tmp_path, fixed, traj, board):
    """The injection itself: impossible transitions reach hal::encoder_errors of that joint only
    (on simavr through the real pin-change ISR)."""
    r = scenario_encoder_noise(tmp_path, fixed, traj, rate_per_s=100.0, board=board)
    expected = r["rate_per_s"] * r["window_ticks"] / 1000.0
    # +- one pair (simavr) or one tick's rounding (native): where the window cuts the pattern
    assert abs(r["injected_impossible"] - expected) <= 3, str(r)
    assert r["counted_by_hal"] == r["injected_impossible"] % 256 and r["counted_other_joint"] == 0, str(r)


@pytest.mark.parametrize("board", BOARDS)
def test_encoder_noise_latches_an_encoder_fault_within_50_ms(tmp_path, fixed, traj, board):
    """Contract of the supervisor's encoder-noise rule: >= 100 impossible transitions/s on one joint
    latch ENCODER naming that joint within 50 ms, motors off in the fault tick (the supervisor
    counts hal::encoder_errors)."""
    r = scenario_encoder_noise(tmp_path, fixed, traj, rate_per_s=100.0, joint=0, board=board)
    assert r["state"] == "FAULT" and "ENCODER" in r["fault"] and r["fault_joint"] == 0, r
    assert r["reaction_ms"] is not None and 0 <= r["reaction_ms"] <= 50, r
    assert r["motors_off_ms"] is not None and r["motors_off_ms"] <= r["reaction_ms"] + 1, r


@pytest.mark.parametrize("board", BOARDS)
def test_frozen_imu_data_are_flagged_by_the_analysis(tmp_path, fixed, traj, board, capsys):
    import json
    from fivebar_host.cli.main import main
    r = scenario_imu_frozen(tmp_path, fixed, traj, board=board)
    imu = r["imu"]
    # one frozen run, covering the 300 ms of the injection at one sample every BATCH_TICKS = 8
    # ticks (125 Hz): 37 or 38 samples, and the last live one (which the frozen registers
    # repeat) and the transfer in flight may add one each
    assert imu["frozen"] and imu["frozen_runs"] == 1 and not imu["reliable"], imu
    assert 295 // M.BATCH_TICKS <= imu["longest_frozen_samples"] <= 303 // M.BATCH_TICKS + 2, imu
    # the first frozen sample: the first burst after the injection, at most 8 ticks on
    assert abs(imu["first_frozen_tick"] - r["inject_core_tick"]) <= M.BATCH_TICKS + 3, (imu, r)
    assert imu["gaps"] == 0, imu             # frozen is not lost: a sample every 8 ticks
    assert main(["analyze", r["log"], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["imu"]["frozen"] and out["imu"]["frozen_runs"] == 1, out["imu"]


@pytest.mark.parametrize("board", BOARDS)
def test_session_summary_reports_frozen_imu_data(tmp_path, fixed, traj, board):
    """run_session's result (what `fivebar-host run/demo --json` print) carries the IMU health:
    live data are clean, 300 ms of imu_stuck during the run are one frozen run."""
    from fivebar_host.link.session import run_session
    if board is None:
        sim = NativeSim(lockstep=True)
    else:
        sim = avr_native_sim(board)
    marks: dict[str, int] = {}

    def progress(done: int, total: int, rms) -> None:
        if done >= 300 and "on" not in marks:
            marks["on"] = done
            assert sim.command("inject imu_stuck 1") == "ok"
        elif done >= 600 and "off" not in marks:
            marks["off"] = done
            assert sim.command("inject imu_stuck 0") == "ok"

    try:
        dev = Device(sim.port, SimClock(sim, max_step_ticks=5), heartbeat_s=0.02)
        cfg = DeviceConfig(heartbeat_timeout_ms=100).for_plan(traj)
        res = run_session(dev, fixed=fixed, config=cfg, cycles=1, traj=traj, progress=progress)
        dev.close()
    finally:
        sim.close()
    imu = res.to_dict()["imu"]
    held = marks["off"] - marks["on"]      # running ticks between the two injections
    assert imu["frozen"] and imu["frozen_runs"] == 1, imu
    # one sample every BATCH_TICKS = 8 ticks (125 Hz)
    assert abs(imu["longest_frozen_samples"] - held / M.BATCH_TICKS) <= 3 and imu["gaps"] == 0, (imu, marks)


def test_imu_health_counts_frozen_runs_and_gaps():
    """imu_health on hand-made samples: noise never repeats, a held value does, a gap is a gap."""
    from fivebar_host.logs.analysis import imu_health
    rng = np.random.default_rng(3)
    n = 400
    acc = rng.normal(0, 50, (n, 3)).round()
    gyr = rng.normal(0, 7, (n, 3)).round()
    ticks = np.arange(n) + 1000
    h = imu_health(ticks, acc, gyr)
    assert not h["frozen"] and h["frozen_runs"] == 0 and h["gaps"] == 0, h
    acc[100:140] = acc[100]
    gyr[100:140] = gyr[100]                  # 40 identical samples from tick 1100
    acc[300:303] = acc[300]
    gyr[300:303] = gyr[300]                  # 3: below the threshold of 5
    ticks[200:] += 50                        # 50 ticks without a sample
    h = imu_health(ticks, acc, gyr)
    assert h["frozen_runs"] == 1 and h["longest_frozen_samples"] == 40 and h["first_frozen_tick"] == 1100, h
    assert h["gaps"] == 1 and h["gap_ticks"] == 50 and h["longest_gap_ticks"] == 50, h


@pytest.mark.parametrize("board", BOARDS)
def test_bad_frames_while_running_are_dropped_counted_and_the_run_carries_on(tmp_path, fixed, traj, board):
    r = scenario_bad_frames(tmp_path, fixed, traj, board=board)
    assert r["bad_frames_counted"] == r["bad_frames_sent"], r
    assert r["state"] == "RUNNING" and r["fault"] == [], r
    assert r["setpoints_unchanged"] and r["running_ticks"] > 300, r
    # telemetry the link could not carry is counted, never silent (the Uno drops some while
    # it answers the injected frames; the native build's bigger buffers keep every one)
    assert r["missing_counted"] >= r["missing_ticks"], r
    if board is None:
        assert r["telemetry_contiguous"], r


@pytest.mark.parametrize("board", BOARDS)
def test_power_cycle_mid_run_comes_up_disarmed_unzeroed_with_the_trajectory_restored(tmp_path, fixed, traj, board):
    r = scenario_power_cycle(tmp_path, fixed, traj, board=board)
    assert r["reaction_ticks"] is not None and r["reaction_ticks"] <= 1, r
    assert r["state"] == "DISARMED" and r["zeroed"] == 0 and r["arm_refused"] == "NOT_ZEROED", r
    assert r["traj_valid"] == 1 and r["configured"], r
    assert r["restored_setpoints_match"] and r["restored_ticks_checked"] > 400, r


@pytest.mark.parametrize("board", BOARDS)
def test_upload_cut_short_leaves_the_previous_trajectory_intact(tmp_path, fixed, traj, board):
    r = scenario_upload_cut_short(tmp_path, fixed, traj, board=board)
    assert r["commit_short"] == "BAD_LENGTH" and r["commit_bad_crc"] == "BAD_CRC", r
    assert r["traj_valid"] == 1 and r["previous_plays_bit_exact"], r


# --- bad trajectory files: refused by the host before anything reaches the device ----------

def _bad_traj(kind: str) -> dict[str, Any]:
    t = quintic_out_and_back()
    if kind == "nan":
        t["joints"][0]["segments"][0]["coeffs_deg"][3] = float("nan")
    elif kind == "version":
        t["version"] = 2
    elif kind == "format":
        t["format"] = "something-else"
    elif kind == "fractional_ticks":
        for j in t["joints"]:
            j["segments"][0]["duration_s"] = 1.0004
    elif kind == "huge":
        t["joints"][0]["segments"][0]["coeffs_deg"][5] = 1e12    # a coefficient that fits no int32
    return t


@pytest.mark.parametrize("kind,error", [("nan", InputError), ("version", InputError), ("format", InputError),
                                        ("fractional_ticks", PlanError), ("huge", PlanError)])
def test_bad_trajectory_is_refused_before_upload(kind, error):
    with pytest.raises(error) as exc:
        FixedTrajectory.from_plan(_bad_traj(kind))
    assert "\n" not in str(exc.value) and str(exc.value)
