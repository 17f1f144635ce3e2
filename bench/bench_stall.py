#!/usr/bin/env python3
"""Stall reaction time against joint speed (native simulator, lockstep): docs/safety.md H-STALL.

Joint 0 is locked (``inject stall 0 1``) at the fastest point of a rest-to-rest quintic out and
back (tests/test_fault_injection.py's scenario, with the default 8 degree following-error
limit, so only the supervisor's stall rule can be fast), at several tick offsets from the
peak (the phase of the last encoder count at the stall varies).  Reaction = first Fault event
tick - injection tick, from the simulator's tick stamps; "motors off" from its truth file.

The encoder gives 48 * 34.014 / 360 = 4.535 counts per degree at the joint: a joint moving at
v counts/s shows a count change only every 1/v s, so no count-based rule can tell a stall from
motion within 20 ms below 50 counts/s = 11.0 deg/s.

    python3 bench/bench_stall.py [--json] [--offsets N] [--motor 378:1] [--clean]

With ``--motor`` the plant is that gearmotor of the catalogue and the plan and the configuration
are in its counts (the stall / hold thresholds too: 0.66 / 1.8 deg in counts).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import _paths  # noqa: F401  (tests/ and host/ on sys.path)
import test_fault_injection as F  # noqa: E402  (the fault scenarios the tests assert)
from fivebar_host.planning.fixedpoint import FixedTrajectory  # noqa: E402
from fivebar_host.link.config import DeviceConfig  # noqa: E402
from fivebar_host.errors import InputError, PlanError  # noqa: E402

# (amplitude deg, half period s): peak speed 1.875 * |A| / T deg/s
MOTIONS = [(-6.0, 2.0), (-9.0, 2.0), (-12.0, 2.0), (-12.0, 1.5), (-12.0, 1.0), (-15.0, 1.0),
           (-15.0, 0.7), (-15.0, 0.5), (-15.0, 0.3), (-30.0, 0.5)]
# without a stall these all end in HOLD on the default configuration (the larger, faster ones
# of the stall table, e.g. 30 deg in 0.5 s, fault later in the motion anyway: the plant cannot follow)
CLEAN = [(-3.0, 2.0), (-6.0, 2.0), (-9.0, 2.0), (-12.0, 2.0), (-12.0, 1.5), (-12.0, 1.0), (-15.0, 1.0),
         (-15.0, 0.7), (-15.0, 0.5), (-15.0, 0.3)]


def for_motor(traj: dict, motor: str | None) -> tuple[dict, list[str], float]:
    """(traj in ``motor``'s encoder counts, the simulator commands that make the plant that
    gearmotor, counts per degree); None: the plant's own 34:1.  The Rig's configuration follows
    the traj's counts (DeviceConfig.for_plan -> for_motor): gains per degree, the stall / hold
    thresholds in the motor's counts."""
    if motor is None:
        return traj, [], F.COUNTS_PER_DEG
    from fivebar_host.mechanism.motors import motor as catalogue_motor, plant_overrides

    m = catalogue_motor(motor)
    traj = {**traj, "encoder": {**traj["encoder"], "counts_per_rev": m.counts_per_rev}}
    return traj, [f"set {k} {v!r}" for k, v in plant_overrides(m).items()], m.counts_per_rev / 360.0


def stall_once(tmp: Path, fixed, traj, offset: int, ferr_limit_deg: float, board: str | None,
               before_connect: list[str] = ()) -> dict:
    rig = F.Rig(tmp, fixed, traj, config=DeviceConfig(heartbeat_timeout_ms=100, ferr_limit_deg=ferr_limit_deg),
                board=board, before_connect=list(before_connect))
    try:
        rig.start()
        rig.dev.wait(0.05)
        k, v = F.peak_speed_tick(fixed)
        start = F.running_start_core_tick(rig) - 1
        F.run_until(rig, start + k + offset)
        t_inj = rig.inject("inject stall 0 1")
        rig.dev.wait(0.3)
        fault = rig.first_fault_tick(t_inj)
        st = rig.dev.status()
    finally:
        truth = rig.close()
    off = truth.first_off(t_inj)
    return {"speed_counts_per_tick": v, "fault": st["fault"], "fault_joint": st["fault_joint"],
            "reaction_ms": None if fault is None else rig.truth_tick(fault[0]) - t_inj,
            "motors_off_ms": None if off is None else off - t_inj}


def clean_run(tmp: Path, fixed, traj, ferr_limit_deg: float, board: str | None,
              before_connect: list[str] = ()) -> dict:
    """The whole motion without a stall: any fault is a false trip."""
    rig = F.Rig(tmp, fixed, traj, config=DeviceConfig(heartbeat_timeout_ms=100, ferr_limit_deg=ferr_limit_deg),
                board=board, before_connect=list(before_connect))
    try:
        rig.start(int(traj["cycles"]))
        rig.dev.wait(float(traj["cycle_s"]) * int(traj["cycles"]) + 0.3)
        fault = rig.first_fault_tick()
        st = rig.dev.status()
    finally:
        rig.close()
    return {"state": st["state"], "fault": st["fault"], "fault_tick": fault and fault[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 epilog="example: python3 bench/bench_stall.py --json")
    ap.add_argument("--json", action="store_true", help="print the measurements as JSON")
    ap.add_argument("--offsets", type=int, default=5, help="injection ticks after the peak (0..N-1)")
    ap.add_argument("--ferr-limit-deg", type=float, default=8.0)
    ap.add_argument("--board", default=None, help="uno: the real AVR firmware in simavr")
    ap.add_argument("--clean", action="store_true", help="no stall: every motion (both signs) must end without a fault")
    ap.add_argument("--motor", default=None, help="gearmotor of the Pololu 25D line (plant and encoder), e.g. 378:1")
    args = ap.parse_args(argv)
    try:
        for_motor(F.quintic_out_and_back(), args.motor)
    except InputError as exc:
        print(f"bench_stall: {exc}", file=sys.stderr)
        return 2
    rows = []
    if args.clean:
        bad = 0
        for amp, half in CLEAN:
            for sign in (1.0, -1.0):
                traj, lines, _ = for_motor(F.quintic_out_and_back(amplitude_deg=sign * amp, half_s=half, cycles=2),
                                           args.motor)
                try:
                    fixed = FixedTrajectory.from_plan(traj)
                except PlanError as exc:   # a fine encoder's fast motion: its differences overflow int32
                    rows.append({"amplitude_deg": sign * amp, "half_s": half, "skipped": str(exc)})
                    continue
                with tempfile.TemporaryDirectory() as d:
                    r = clean_run(Path(d), fixed, traj, args.ferr_limit_deg, args.board, lines)
                r.update(amplitude_deg=sign * amp, half_s=half)
                bad += bool(r["fault"])
                rows.append(r)
                if not args.json:
                    print(r, flush=True)
        if args.json:
            print(json.dumps(rows, indent=2))
        print(f"{bad} of {len(rows)} clean motions faulted")
        return 1 if bad else 0
    stall_travel = DeviceConfig().for_plan(for_motor(F.quintic_out_and_back(), args.motor)[0]).stall_counts()[0]
    for amp, half in MOTIONS:
        traj, lines, cpd = for_motor(F.quintic_out_and_back(amplitude_deg=amp, half_s=half), args.motor)
        try:
            fixed = FixedTrajectory.from_plan(traj)
        except PlanError as exc:   # a fine encoder's fast motion: its differences overflow int32
            rows.append({"peak_deg_s": round(1.875 * abs(amp) / half, 1), "skipped": str(exc)})
            continue
        runs = []
        for off in range(args.offsets):
            with tempfile.TemporaryDirectory() as d:
                runs.append(stall_once(Path(d), fixed, traj, off * 3, args.ferr_limit_deg, args.board, lines))
        v = runs[0]["speed_counts_per_tick"]
        react = [r["reaction_ms"] for r in runs]
        rows.append({"peak_deg_s": round(v * 1000 / cpd, 1), "counts_per_s": round(v * 1000, 1),
                     "reaction_ms": react, "motors_off_ms": [r["motors_off_ms"] for r in runs],
                     "faults": sorted({",".join(r["fault"]) for r in runs}),
                     "joints": sorted({r["fault_joint"] for r in runs}),
                     "travel_bound_ms": round(stall_travel / v, 1)})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"{'deg/s':>6} {'counts/s':>8}  reaction ms (offsets 0,3,6..)     max  {stall_travel} counts/v  faults")
        for r in rows:
            if "skipped" in r:
                print(f"{r['peak_deg_s']:>6}  skipped: {r['skipped']}")
                continue
            rs = [x for x in r["reaction_ms"] if x is not None]
            print(f"{r['peak_deg_s']:>6} {r['counts_per_s']:>8}  {str(r['reaction_ms']):<30} "
                  f"{max(rs) if rs else None!s:>4}  {r['travel_bound_ms']:>9}  {r['faults']} joint {r['joints']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
