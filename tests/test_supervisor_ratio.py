"""The supervisor's stall / hold thresholds follow the encoder's resolution (Configure's
stall_travel and hold_error, host/fivebar_host/link/config.py ``DeviceConfig.stall_counts``).

With the firmware's former fixed 3 counts (0.66 deg with the 34:1 gearmotor, 0.13 deg with
172:1) a healthy joint tripped FOLLOWING_ERROR + ENCODER at the whole motion's end pose: it
sticks there (static friction) while the integrator winds the duty past 400 and the setpoint
starts back, and 3 fine counts of travel come before the break-away.  The paper's 4-cycle demo
session with 172:1 tripped that way in its 4th cycle (after 35,750 of 40,000 ticks); with more
of the motor's loss torque as Coulomb friction (plant ``motor_coulomb_fraction`` 0.8 instead of
0.5) the first cycle already does (after ~4,600 ticks), which is the short scenario here.  The
same angle in the motor's counts (0.66 deg = 15 counts with 172:1) runs it clean, and a real
stall at a high ratio still trips within the travel's time.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

import test_fault_injection as F
from fivebar_host.errors import InputError
from fivebar_host.link.client import DeviceFault
from fivebar_host.link.config import DeviceConfig
from fivebar_host.link.fullmotion import run_in_sim
from fivebar_host.mechanism.design import PAPER_DESIGN
from fivebar_host.mechanism.motors import motor as catalogue_motor, plant_overrides
from fivebar_host.planning.fixedpoint import FixedTrajectory
from fivebar_host.planning.planner import plan

STICKY = {"motor_coulomb_fraction": 0.8}   # the end pose's stick lasts longer (module docstring)


def test_thresholds_the_firmware_cannot_take_are_one_line_errors() -> None:
    # 499:1: 66.5 counts/deg; 2 deg of travel is 133 counts (the firmware takes 1..127)
    with pytest.raises(InputError, match="stall_travel_deg 2 = 133 counts .* at most 127"):
        DeviceConfig(stall_travel_deg=2.0).for_motor("499:1").to_fields()
    with pytest.raises(InputError, match="hold_error_deg 4 = 266 counts .* at most 255"):
        DeviceConfig(hold_error_deg=4.0).for_motor("499:1").to_fields()
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="stall_travel_deg must be finite and > 0"):
            DeviceConfig(stall_travel_deg=bad).validate()


@pytest.fixture(scope="module")
def one_cycle():
    return plan(PAPER_DESIGN, cycles=1)


def test_the_thresholds_are_the_34_1_angles_in_the_motors_counts() -> None:
    # counts/deg = 48 * ratio / 360: 34.014:1 4.535, 172:1 (171.79) 22.905, 378:1 50.4
    assert DeviceConfig().stall_counts() == (3, 8)                      # 2.99, 8.16 counts
    assert DeviceConfig().for_motor("172:1").stall_counts() == (15, 41)  # 15.1, 41.2
    assert DeviceConfig().for_motor("378:1").stall_counts() == (33, 91)  # 33.3, 90.7
    f = DeviceConfig().for_motor("378:1").to_fields()
    assert f["stall_travel"] == [33, 33] and f["hold_error"] == [91, 91]


def test_a_high_ratio_joint_at_the_end_pose_does_not_false_trip(one_cycle) -> None:
    # the former thresholds, 3 and 8 counts, sent at 172:1 (0.13 and 0.35 deg): the false trip
    old = DeviceConfig(stall_travel_deg=3 / 22.905, hold_error_deg=8 / 22.905)
    assert old.for_motor("172:1").stall_counts() == (3, 8)
    with pytest.raises(DeviceFault, match=r"FOLLOWING_ERROR,ENCODER \(joint 0"):
        run_in_sim(PAPER_DESIGN, one_cycle, 1, config=old, motor="172:1", plant_extra=STICKY)
    # the same angles as the 34:1's in the 172:1's counts: the whole cycle, no fault
    run = run_in_sim(PAPER_DESIGN, one_cycle, 1, motor="172:1", plant_extra=STICKY)
    assert run.config.stall_counts() == (15, 41)
    assert run.result.final_state == "DISARMED" and run.result.tracking["ticks"] == 10000, run.result


def _locked(motor: str, speed_deg_s: float) -> dict:
    """Joint 0 locked (``inject stall 0 1``) at the peak of a rest-to-rest quintic of peak speed
    ``speed_deg_s`` on the plant of gearmotor ``motor``, plan and configuration in its counts."""
    m = catalogue_motor(motor)
    traj = F.quintic_out_and_back(amplitude_deg=-speed_deg_s * 1.5 / 1.875, half_s=1.5)
    traj["encoder"] = {**traj["encoder"], "counts_per_rev": m.counts_per_rev}
    fixed = FixedTrajectory.from_plan(traj)
    with tempfile.TemporaryDirectory() as d:
        rig = F.Rig(Path(d), fixed, traj, config=DeviceConfig(heartbeat_timeout_ms=100),
                    before_connect=[f"set {k} {v!r}" for k, v in plant_overrides(m).items()])
        try:
            rig.start()
            rig.dev.wait(0.05)
            k, v = F.peak_speed_tick(fixed)
            F.run_until(rig, F.running_start_core_tick(rig) - 1 + k)
            t_inj = rig.inject("inject stall 0 1")
            rig.dev.wait(0.3)
            st = rig.dev.status()
            stall_travel = rig.config.stall_counts()[0]
        finally:
            truth = rig.close()
    off = truth.first_off(t_inj)
    return {"fault": st["fault"], "joint": st["fault_joint"], "off_ms": None if off is None else off - t_inj,
            "counts_per_ms": v, "stall_travel": stall_travel}


@pytest.mark.parametrize("speed_deg_s", [10.0, 40.0])
def test_a_real_stall_at_378_1_still_trips(speed_deg_s) -> None:
    r = _locked("378:1", speed_deg_s)
    assert r["stall_travel"] == 33
    assert sorted(r["fault"]) == ["ENCODER", "FOLLOWING_ERROR"] and r["joint"] == 0, r
    # the setpoint must travel stall_travel counts from the last count (at most that long after
    # the lock at the lock's speed; the speed falls a little after the peak), plus 5 ticks for
    # the rounded-error test and the fault tick (bench_power measured 65 ms at 10 and 16 ms at
    # 40 deg/s against bounds of 65.5 and 16.4 ms)
    bound_ms = r["stall_travel"] / r["counts_per_ms"] + 5.0
    assert r["off_ms"] is not None and r["off_ms"] <= bound_ms, (r, bound_ms)
