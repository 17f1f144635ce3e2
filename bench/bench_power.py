#!/usr/bin/env python3
"""The power stage against the driver's and motor's ratings (native simulator, lockstep).

* the demo's session (paper design, default path at amplitude 0.5, default finger load, 4 cycles,
  no gravity feed-forward, the host's default configuration): RMS and peak motor current per joint
  and the hottest winding, from the simulator's ``--truth`` file (rows with the driver enabled),
  and the measured current (Telemetry.current_mA) against that truth (``current_error_pct_fs``,
  RMS as % of the sense's 35.7 A full scale, tests/support/power.py);
* a locked joint: ``inject stall J 1`` at the fastest point of a 15 degree quintic out and back
  (tests/test_fault_injection.py's scenario): the largest current on that joint until the
  firmware turns the motors off, the time until it is back under the firmware's continuous
  limit (schema ``current_limit_ma``) for good, and the time above the driver's peak rating;
* OVERCURRENT: the clamp keeps a sound motor under the threshold (schema ``current_peak_ma``,
  5.5 A), so the scenario is a failed model: the winding's resistance halved (shorted turns,
  ``set motor_stall_current_A 13``) and the joint locked at the same tick; ticks from the first
  truth row above the threshold to the first row with the motors off;
* a stall during a slow motion: joint 0 locked at the peak of a quintic whose peak speed is
  5, 10, 20 or 40 deg/s (3 phases each, bench/bench_stall.py's ``stall_once``), lock to motors off;
  ``--motor 378:1``: that gearmotor's plant, plan and configuration for this table (the thresholds
  of the stall rule in its counts; ``stall_table_motor`` names it);
* THERMAL: in the simulator a locked joint latches STALL (then FOLLOWING_ERROR/ENCODER) within
  20 ticks, long before any winding model could trip, so the figure is the core's own thermal
  model held at the clamp in tests/cpp/test_power.cpp (its printed line, same C++ code);
* the plant alone (``plant-probe``): a locked rotor at full duty, its current and the time its
  winding takes to reach the limit (``motor_winding_max_C``);
* ``--avr``: ``cpu_load_running``, flash and RAM of the Uno build, from bench/bench_avr.py's
  ``run()`` (a minute or more); without it these print null with the reason.

A figure that was not measured prints null, and ``null_reasons`` says why.

    python3 bench/bench_power.py [--json] [--cycles 4] [--avr] [--speeds 5,10,20,40] [--phases 3] [--motor 378:1]
    fivebar-host bench power --json
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import _paths  # noqa: F401  (tests/ and host/ on sys.path)
import bench_stall  # noqa: E402  (stall_once: the stall scenario of the stall table)
import test_fault_injection as F  # noqa: E402
from support.power import DRIVER_PEAK_A, FULL_SCALE_A, P, current_error, truth_currents  # noqa: E402
from fivebar_host.build import ensure_native_build  # noqa: E402
from fivebar_host.link.client import Device  # noqa: E402
from fivebar_host.link.clock import SimClock  # noqa: E402
from fivebar_host.errors import InputError  # noqa: E402
from fivebar_host.link.config import DeviceConfig  # noqa: E402
from fivebar_host.link.session import run_session, session_plan  # noqa: E402
from fivebar_host.link.sim import NativeSim  # noqa: E402
from fivebar_host.mechanism.design import PAPER_DESIGN  # noqa: E402
from fivebar_host.mechanism.gravity import params_path  # noqa: E402
from fivebar_host.planning.fixedpoint import FixedTrajectory  # noqa: E402
from fivebar_host.protocol import messages as M  # noqa: E402

CONTINUOUS_LIMIT_A = M.CURRENT_LIMIT_MA / 1000.0     # the firmware's clamp (schema [power])
PEAK_THRESHOLD_A = M.CURRENT_PEAK_MA / 1000.0        # OVERCURRENT (schema [power])
SPEEDS_DEG_S = (5.0, 10.0, 20.0, 40.0)


def read_truth(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True)


def session_figures(cycles: int) -> dict[str, Any]:
    """Run the demo's session; current and winding figures from the truth (driver enabled), and
    the measured current against the truth over the frames while RUNNING."""
    design = PAPER_DESIGN
    traj = session_plan(design, cycles).to_json()
    fixed = FixedTrajectory.from_plan(traj)
    cfg = DeviceConfig(gravity_ff=False).for_plan(traj)
    with tempfile.TemporaryDirectory(prefix="fivebar-power-") as d:
        truth_path = Path(d) / "truth.csv"
        with NativeSim(lockstep=True, truth_file=str(truth_path)) as sim:
            with Device(sim.port, SimClock(sim), keep_telemetry=1_000_000) as dev:
                t0, tick0 = time.monotonic(), sim.tick
                res = run_session(dev, fixed=fixed, config=cfg, cycles=cycles, traj=traj, design=design)
                wall_s = time.monotonic() - t0
                sim_s = (sim.tick - tick0) / 1000.0
                tel = [t for t, _ in dev.telemetry_buffer]
        tr = read_truth(truth_path)
        tick, amps = truth_currents(truth_path)
    on = tr["enabled"] == 1
    i = np.column_stack([tr["i1_A"][on], tr["i2_A"][on]])
    w = np.column_stack([tr["winding1_C"], tr["winding2_C"]])
    err = current_error(tel, tick, amps, -1, int(M.State.RUNNING))   # native: core tick c in row c - 1
    return {"session_cycles": cycles, "session_s": float(on.sum()) / 1000.0,
            "session_current_rms_A": np.sqrt(np.mean(i ** 2, axis=0)).round(4).tolist(),
            "session_current_peak_A": np.max(np.abs(i), axis=0).round(4).tolist(),
            "session_share_above_1_2_A": np.mean(np.abs(i) > 1.2, axis=0).round(3).tolist(),
            "winding_temp_max_C": np.max(w, axis=0).round(3).tolist(),
            "session_pwm_limit_duty": cfg.pwm_limit_duty,
            "session_rms_joint_error_deg": [round(float(x), 4) for x in res.tracking["rms_joint_error_deg"]],
            "session_final_state": res.final_state,
            "current_error_pct_fs": None if err["pct_fs"] is None else round(err["pct_fs"], 3),
            "current_error_visible_pct_fs": None if err["visible_pct_fs"] is None else round(err["visible_pct_fs"], 3),
            "current_error_samples": err["n"],
            # wall-clock (machine-dependent, the only such figure): the simulator's speed with the
            # host in the loop, i.e. what a 335 s THERMAL scenario would cost
            "sim_speed_x_realtime": round(sim_s / wall_s, 2) if wall_s > 0 else None}


def _locked_rig(d: Path, joint: int, lines: list[str]) -> tuple[int, F.Truth, dict[str, Any], np.ndarray, np.ndarray]:
    """The quintic out and back, ``lines`` (simulator stdin) run at joint ``joint``'s fastest
    tick, 0.4 s more; (injection tick, truth, status, truth ticks, truth currents (n, 2) A)."""
    traj = F.quintic_out_and_back()
    fixed = FixedTrajectory.from_plan(traj)
    rig = F.Rig(d, fixed, traj, config=DeviceConfig(heartbeat_timeout_ms=100))
    try:
        rig.start()
        rig.dev.wait(0.05)
        k, _ = F.peak_speed_tick(fixed, joint)
        F.run_until(rig, F.running_start_core_tick(rig) - 1 + k)
        t_inj = -1
        for line in lines:
            t_inj = rig.inject(line)
        rig.dev.wait(0.4)
        st = rig.dev.status()
    finally:
        truth = rig.close()
    tick, amps = truth_currents(d / "truth.csv")
    return t_inj, truth, st, tick, amps


def locked_joint(joint: int) -> dict[str, Any]:
    """Lock a joint at the quintic's peak speed: the largest current on it until motors off (A),
    the ms until it is under the continuous limit for good, the ms above the driver's peak."""
    with tempfile.TemporaryDirectory() as d:
        t_inj, truth, st, tick, amps = _locked_rig(Path(d), joint, [f"inject stall {joint} 1"])
    off = truth.first_off(t_inj)
    sel = (tick >= t_inj) & ((tick <= off) if off is not None else True)
    cur = np.abs(amps[sel, joint])
    above = np.flatnonzero(cur > CONTINUOUS_LIMIT_A)
    return {"peak_A": float(cur.max()) if cur.size else None,
            # truth rows are 1 ms: the last row above the limit, counted from the lock's row
            "limit_settle_ms": int(above[-1] + 1) if above.size else 0,
            "above_peak_rating_ms": int(np.count_nonzero(cur > DRIVER_PEAK_A)),
            "motors_off_ms": None if off is None else int(off - t_inj), "fault": st["fault"]}


def overcurrent() -> dict[str, Any]:
    """Shorted turns (half the winding resistance) and joint 0 locked in the same tick: ticks
    from the first truth row above the OVERCURRENT threshold to the first row with the motors
    off, the rows above it, the fault, the largest current (A)."""
    with tempfile.TemporaryDirectory() as d:
        t_inj, truth, st, tick, amps = _locked_rig(
            Path(d), 0, [f"set motor_stall_current_A {2 * P['motor_stall_current_A']:g}", "inject stall 0 1"])
    after = tick >= t_inj
    peak = np.abs(amps[after]).max(axis=1)
    over = tick[after][peak > PEAK_THRESHOLD_A]
    off = truth.first_off(t_inj)
    reaction = None if (off is None or not over.size) else int(off - over[0])
    return {"overcurrent_reaction_ticks": reaction, "overcurrent_rows_above_threshold": int(over.size),
            "overcurrent_fault": st["fault"], "overcurrent_peak_A": round(float(peak.max()), 4),
            "overcurrent_threshold_A": PEAK_THRESHOLD_A}


def slow_stall(speeds_deg_s: tuple[float, ...], phases: int, motor: str | None = None) -> dict[str, Any]:
    """Joint 0 locked at the peak of a quintic (half 1.5 s, 0.75 s from 30 deg/s) whose peak speed
    is each of ``speeds_deg_s``, at ``phases`` tick offsets (0, 3, 6...) from the peak; lock to
    motors off in ms, the worst phase per speed.  ``motor``: the plant, plan and configuration of
    that catalogue gearmotor (bench_stall.for_motor; None: the plant's 34:1)."""
    table = []
    for v in speeds_deg_s:
        half_s = 1.5 if v < 30.0 else 0.75
        traj, lines, cpd = bench_stall.for_motor(
            F.quintic_out_and_back(amplitude_deg=-v * half_s / 1.875, half_s=half_s), motor)
        fixed = FixedTrajectory.from_plan(traj)
        runs = []
        for off in range(phases):
            with tempfile.TemporaryDirectory() as d:
                runs.append(bench_stall.stall_once(Path(d), fixed, traj, off * 3, DeviceConfig().ferr_limit_deg, None,
                                                   lines))
        offs = [r["motors_off_ms"] for r in runs]
        table.append({"deg_s": round(runs[0]["speed_counts_per_tick"] * 1000 / cpd, 2),
                      "motors_off_ms": offs, "worst_ms": None if None in offs else max(offs),
                      "faults": sorted({",".join(r["fault"]) for r in runs})})
    ten = [r for r, v in zip(table, speeds_deg_s) if v == 10.0]
    return {"slow_stall_reaction_ms": ten[0]["worst_ms"] if ten else None, "stall_reaction_ms_by_speed": table}


def thermal_cpp() -> dict[str, Any]:
    """tests/cpp/test_power's THERMAL line: seconds at the clamp to THERMAL, the plant's winding
    model's temperature then (C), and the derate's start (s)."""
    exe = ensure_native_build("test_power") / "tests" / "cpp" / "test_power"
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300)
    m = re.search(r"THERMAL after ([\d.]+) s at the limit, the winding at ([\d.]+) C; derate from ([\d.]+) s",
                  out.stdout)
    if out.returncode != 0 or not m:
        return {"thermal_fault_s": None, "thermal_winding_at_trip_C": None, "thermal_derate_from_s": None}
    return {"thermal_fault_s": float(m.group(1)), "thermal_winding_at_trip_C": float(m.group(2)),
            "thermal_derate_from_s": float(m.group(3)),
            "thermal_source": "tests/cpp/test_power (test_thermal_derates_then_latches): the core's Power "
                              "class at the clamp, a count every tick, against the plant's two-node winding"}


def probe(lines: list[str]) -> list[str]:
    exe = ensure_native_build("plant-probe") / "plant" / "plant-probe"
    out = subprocess.run([str(exe)], input="\n".join(lines) + "\nquit\n", capture_output=True,
                         text=True, timeout=300, check=True)
    return out.stdout.splitlines()


def plant_stall(params: dict[str, float]) -> dict[str, Any]:
    """Locked rotor at full duty (the host's default duty limit is 100 %), per joint: the
    current 1 ms after the lock (cold winding) and the seconds until the winding limit."""
    limit_C = params["motor_winding_max_C"]
    base = ["set park_at_reset 0", "set gravity_on 0", "set finger_k 0", "reset 153.55 83.07",
            "lock 0 1", "lock 1 1", "enable 1", "duty 1 -1", "step 0.001 1", "power"]
    lines = list(base)
    for _ in range(600):                       # 60 s in 0.1 s steps
        lines += ["step 0.001 100", "power"]
    rows = [dict(tok.split("=", 1) for tok in a.split()[1:]) for a in probe(lines) if a.startswith("power")]
    cold = [abs(float(rows[0]["i1_A"])), abs(float(rows[0]["i2_A"]))]
    t_lim: list[float | None] = []
    for j in (1, 2):
        hit = [float(r["t_s"]) for r in rows if float(r[f"winding{j}_C"]) >= limit_C]
        t_lim.append(round(hit[0], 1) if hit else None)
    return {"stall_current_full_duty_A": [round(c, 4) for c in cold], "stall_time_to_winding_limit_s": t_lim}


def time_to_limit_at(current_A: float, params: dict[str, float]) -> float | None:
    """Seconds until a winding, starting at ambient, reaches its limit at a constant current
    (the session's RMS current held: the same I^2 R heating on average); None within 2 h."""
    ans = probe([f"thermal_run {current_A} 7200 0.01 1"])
    line = next(a for a in ans if a.startswith("thermal"))
    for tok in line.split()[1:]:
        t, w, _ = (float(x) for x in tok.split(":"))
        if w >= params["motor_winding_max_C"]:
            return t
    return None


def avr_figures() -> dict[str, Any]:
    """The Uno build with current sampling: bench/bench_avr.py's run() (load while RUNNING)."""
    import bench_avr

    r = bench_avr.run(board="uno")
    return {k: r.get(k) for k in ("cpu_load_running", "flash_bytes", "flash_pct", "ram_bytes", "ram_pct")}


def _parse_speeds(text: str) -> tuple[float, ...]:
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if not v or any(not (1.0 <= x <= 120.0) for x in v):
        raise ValueError(f"--speeds takes comma-separated speeds in 1..120 deg/s, got {text!r}")
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 epilog="example: python3 bench/bench_power.py --json --avr")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--cycles", type=int, default=4, help="session cycles (default 4, as the demo)")
    ap.add_argument("--speeds", default=",".join(f"{v:g}" for v in SPEEDS_DEG_S),
                    help="peak speeds of the stall table, deg/s (default 5,10,20,40)")
    ap.add_argument("--phases", type=int, default=3, help="stall phases per speed (default 3)")
    ap.add_argument("--avr", action="store_true", help="also the Uno's cpu_load_running (bench_avr.run, slow)")
    ap.add_argument("--motor", default=None,
                    help="gearmotor of the stall table (plant, plan and configuration in its counts), "
                         "e.g. 378:1; default the plant's 34:1 (the other figures are always the plant's)")
    args = ap.parse_args(argv)
    if args.motor is not None:
        try:
            bench_stall.for_motor(F.quintic_out_and_back(), args.motor)
        except InputError as exc:
            print(f"bench_power: {exc}", file=sys.stderr)
            return 2
    if args.cycles < 1 or args.phases < 1:
        print("bench_power: --cycles and --phases must be at least 1", file=sys.stderr)
        return 2
    try:
        speeds = _parse_speeds(args.speeds)
    except ValueError as exc:
        print(f"bench_power: {exc}", file=sys.stderr)
        return 2
    raw = json.loads(params_path().read_text())
    prm = {k: float(v["value"]) for k, v in raw["params"].items()}
    out: dict[str, Any] = {"driver": raw.get("driver", "?"), "driver_continuous_A": prm["driver_continuous_A"],
                           "driver_peak_A": prm["driver_peak_A"],
                           "driver_current_limit_A": prm["driver_current_limit_A"],
                           "firmware_current_limit_A": CONTINUOUS_LIMIT_A,
                           "sense_mA_per_count": round(prm["adc_vref_V"] / 2 ** prm["adc_bits"]
                                                       / prm["sense_V_per_A"] * 1e3, 2),
                           "sense_full_scale_A": round(FULL_SCALE_A, 2),
                           "winding_limit_C": prm["motor_winding_max_C"]}
    reasons: dict[str, str] = {}     # why a figure is null
    notes: dict[str, str] = {}       # where a figure comes from, when not from the simulator
    out.update(session_figures(args.cycles))
    if out["current_error_pct_fs"] is None:
        reasons["current_error_pct_fs"] = "no telemetry frame while RUNNING matched a truth row"
    out["session_rms_pct_of_continuous"] = [round(100 * x / prm["driver_continuous_A"], 1)
                                            for x in out["session_current_rms_A"]]
    out["session_time_to_winding_limit_s"] = [time_to_limit_at(i, prm) for i in out["session_current_rms_A"]]
    locked = [locked_joint(j) for j in (0, 1)]
    out["stall_current_A"] = [None if x["peak_A"] is None else round(x["peak_A"], 4) for x in locked]
    out["locked_joint_current_A"] = out["stall_current_A"]
    out["limit_settle_ms"] = [x["limit_settle_ms"] for x in locked]
    out["above_peak_rating_ms"] = [x["above_peak_rating_ms"] for x in locked]
    out["stall_motors_off_ms"] = [x["motors_off_ms"] for x in locked]
    out["stall_fault"] = [x["fault"] for x in locked]
    out.update(overcurrent())
    if out["overcurrent_reaction_ticks"] is None:
        reasons["overcurrent_reaction_ticks"] = ("the current never exceeded the threshold or the motors "
                                                 "stayed on in the scenario")
    out["stall_table_motor"] = args.motor or "34:1"
    out.update(slow_stall(speeds, args.phases, args.motor))
    if out["slow_stall_reaction_ms"] is None:
        reasons["slow_stall_reaction_ms"] = ("10 deg/s not in --speeds" if 10.0 not in speeds
                                             else "the motors stayed on for 0.3 s after the lock")
    out.update(thermal_cpp())
    if out["thermal_fault_s"] is None:
        reasons["thermal_fault_s"] = "tests/cpp/test_power failed or printed no THERMAL line"
    else:
        notes["thermal_fault_s"] = (
            "from the C++ model test, not the simulator: a locked joint in the simulator latches STALL "
            "within 20 ticks, so no scenario there holds the clamp until THERMAL")
    if args.avr:
        out.update(avr_figures())
        if out["cpu_load_running"] is None:
            reasons["cpu_load_running"] = "bench_avr.run() saw no load samples while RUNNING"
    else:
        for k in ("cpu_load_running", "flash_bytes", "flash_pct", "ram_bytes", "ram_pct"):
            out[k] = None
        reasons["cpu_load_running"] = "not run: pass --avr (bench/bench_avr.py's run(), a minute or more)"
    out.update(plant_stall(prm))
    out["null_reasons"] = reasons
    out["notes"] = notes
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for k, v in out.items():
        if k not in ("null_reasons", "notes"):
            print(f"{k:34s} {v}")
    for title, d in (("null", reasons), ("notes", notes)):
        for k, why in d.items():
            print(f"{title}: {k}: {why}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
