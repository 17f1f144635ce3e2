"""Homing against the plant's mechanical stops, on both simulators.

The device homes each joint itself (state HOMING, firmware/core/src/homing.cpp); the host
(fivebar_host.link.homing) only sends the stop's count and the limits.  The check is against
the plant's truth: after homing, the count the device reads must be the plant's true link
angle through the encoder map, within 1 count (the encoder's quantization is half a count, the
stop angle's rounding to a count 0.11 count, the stop's give under the 2 A push 0.1 count), and
the same from every start pose.  bench/bench_homing.py does 20 homings from random poses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fivebar_host.errors import InputError
from fivebar_host.link.client import CommandRefused, Device
from fivebar_host.link.clock import SimClock
from fivebar_host.link.config import DeviceConfig
from fivebar_host.link.homing import HomingError, HomingParams, home, home_message
from fivebar_host.link.sim import NativeSim
from fivebar_host.mechanism.design import PAPER_DESIGN
from fivebar_host.mechanism.stops import HomingStops, default_stops, load_stops
from fivebar_host.protocol import messages as M

CFG = DeviceConfig()
TOL_COUNTS = 1.0
#: the tests home at twice the default speed (the same mechanism in half the simulated time;
#: the bench measures the default)
FAST = HomingParams(speed_deg_s=10.0)


def random_poses(n: int, seed: int) -> list[tuple[float, float]]:
    """Start poses spread over the working range: the design's start/end box, jittered."""
    from fivebar_host.mechanism.dynamics import chain_pose
    rng = np.random.default_rng(seed)
    (a1, a2), (b1, b2) = PAPER_DESIGN.start_deg, PAPER_DESIGN.end_deg
    out = []
    while len(out) < n:
        u = rng.uniform(0.05, 0.95)
        p = (a1 + u * (b1 - a1) + rng.uniform(-5, 5), a2 + u * (b2 - a2) + rng.uniform(-5, 5))
        k = chain_pose(PAPER_DESIGN, np.radians(p))
        # away from the stretched singular boundary (|BD| = 2 L2), where the chain cannot move
        if np.hypot(*(k.D - k.B)[0]) * 1e3 <= 2 * PAPER_DESIGN.L2_mm - 10.0:
            out.append(p)
    return out


def zero_error(sim: NativeSim, pose: tuple[float, float], pos: list[int]) -> np.ndarray:
    """The device's count minus the count its encoder map gives the plant's true angle, at the
    same encoder count: the error of the zero that homing set (the final pose's quantization
    left out: the plant's raw count since ``pose`` names the angle band exactly)."""
    st = dict(kv.split("=", 1) for kv in sim.command("state").split()[1:])
    raw = np.array([float(st["enc1"]), float(st["enc2"])])
    # the plant counts up as the link angle falls, 0 at the pose (firmware/hal/sim/README.md)
    theta_deg = np.asarray(pose) - raw / CFG.counts_per_deg
    return np.asarray(pos, float) - CFG.deg_to_counts(list(theta_deg))


def home_from(sim: NativeSim, pose: tuple[float, float], **kw) -> tuple[object, np.ndarray]:
    assert sim.command("set finger_k_N_per_mm 0") == "ok"      # no finger in the thimble
    assert sim.command(f"pose {pose[0]:.4f} {pose[1]:.4f}").startswith("ok")
    with Device(sim.port, SimClock(sim)) as dev:
        kw.setdefault("params", FAST)
        r = home(dev, PAPER_DESIGN, configure=True, **kw)
        dev.wait(0.5)          # settled: the count read and the plant's state are the same pose
        pos = dev.status()["pos"]
        return r, zero_error(sim, pose, pos)


def test_homing_sets_the_true_zero_from_any_start_pose() -> None:
    errs = []
    for pose in random_poses(2, seed=7):
        with NativeSim(lockstep=True) as sim:
            r, err = home_from(sim, pose)
        assert r.zeroed and r.state == "HOLD", r
        assert [j.joint for j in r.joints] == [1, 0]
        # it backed off to the design's start pose, so a plan can start from HOLD
        assert np.all(np.abs(np.asarray(r.pos) - CFG.deg_to_counts(list(PAPER_DESIGN.start_deg))) <= 1), r
        assert np.all(np.abs(err) <= TOL_COUNTS), (pose, err)
        errs.append(err)
    e = np.array(errs)
    assert np.all(e.max(0) - e.min(0) <= TOL_COUNTS), e


def test_the_zero_follows_the_plants_stop() -> None:
    # the plant's stop 3 deg further out: homed with the stop angle the design states (85 deg),
    # the count is off by 3 deg (13.6 counts); told the true stop it is right again
    with NativeSim(lockstep=True) as sim:
        assert sim.command("set theta1_min_deg 82") == "ok"
        _, err_wrong = home_from(sim, (120.0, 65.0))
    assert err_wrong[0] == pytest.approx(-3.0 * CFG.counts_per_deg, abs=TOL_COUNTS), err_wrong
    with NativeSim(lockstep=True) as sim:
        assert sim.command("set theta1_min_deg 82") == "ok"
        _, err = home_from(sim, (120.0, 65.0), stops=HomingStops(stop_deg=(82.0, 110.0)))
    assert np.all(np.abs(err) <= TOL_COUNTS), err


def test_a_joint_that_cannot_move_is_not_taken_for_one_at_its_stop() -> None:
    # joint 1 locked where it starts: it presses at the homing current without a count change,
    # but it never moved, so no stop is latched; the sweep's time runs out instead
    with NativeSim(lockstep=True) as sim:
        assert sim.command("inject stall 1 1") == "ok"
        with pytest.raises(HomingError, match="homing joint 1 failed: no stop"):
            home_from(sim, (120.0, 65.0), params=HomingParams(speed_deg_s=10.0, max_travel_deg=5.0))


def test_no_stop_within_the_sweep_is_an_error_and_the_device_holds() -> None:
    with NativeSim(lockstep=True) as sim:
        with pytest.raises(HomingError, match="no stop within the sweep"):
            home_from(sim, (120.0, 65.0), params=HomingParams(speed_deg_s=10.0, max_travel_deg=3.0))
        with Device(sim.port, SimClock(sim)) as dev:
            s = dev.status()
    assert s["state"] == "HOLD" and not s["zeroed"], s


def test_stop_ends_homing_and_holds(lockstep_sim: NativeSim) -> None:
    with Device(lockstep_sim.port, SimClock(lockstep_sim)) as dev:
        dev.take_heartbeat()
        dev.configure(CFG)
        dev.wait(0.05)
        dev.command(home_message(CFG))
        dev.wait(0.3)
        assert dev.state == M.State.HOMING
        # the Player shares the homing state's bytes: Status reports no cycle while homing
        s = dev.status()
        assert s["state"] == "HOMING" and s["cycle"] == 0 and s["segment"] == 0, s
        with pytest.raises(CommandRefused) as exc:        # only from DISARMED
            dev.command(home_message(CFG))
        assert exc.value.code == M.ErrorCode.BAD_STATE
        dev.stop()
        dev.wait(0.05)
        kinds = [(e.kind, e.value) for e, _ in dev.events]
        assert (M.EventKind.HOMING_FAILED, 2) in kinds, kinds
        assert dev.status()["state"] == "HOLD"


def test_bad_home_arguments_are_refused(lockstep_sim: NativeSim) -> None:
    good = home_message(CFG).to_dict()
    with Device(lockstep_sim.port, SimClock(lockstep_sim)) as dev:
        for field, value, index in (("first_joint", 2, 1), ("step_q16", [0, 1486], 2),
                                    ("step_q16", [1486, 65 << 16], 2), ("duty_limit", 401, 3),
                                    ("detect_ma", 0, 4), ("still_ticks", 0, 5), ("max_ticks", 0, 8),
                                    ("min_travel", 0, 9)):
            bad = M.Home(**{**good, field: value})
            with pytest.raises(CommandRefused) as exc:
                dev.command(bad)
            assert exc.value.code == M.ErrorCode.BAD_ARGUMENT and exc.value.detail == index, (field, exc.value)
    with pytest.raises(InputError, match="outside 1..400"):
        home_message(CFG, params=HomingParams(current_A=3.0))
    with pytest.raises(InputError, match="two counts"):
        home_message(CFG, params=HomingParams(still_s=0.01))


def test_home_message_from_the_plants_stops() -> None:
    m = home_message(CFG)
    assert m.first_joint == 1                      # joint 1 first (docs/homing.md)
    # joint 0 towards smaller theta1: counts grow (encoder sign -1); 85 deg is 310.9 counts;
    # joint 1 towards larger theta2: counts fall; 110 deg is -122.2 counts
    assert m.step_q16[0] > 0 and m.step_q16[1] < 0 and list(m.stop_count) == [311, -122]
    # back off to the start pose, the encoder map's zero: count 0 on both
    assert list(m.backoff_count) == [0, 0]
    # 5 deg/s = 0.0227 counts/tick = 1486 in Q16; 2 A through 0.941 Ohm at 6 V (+ back-emf) = 324 duty
    assert abs(m.step_q16[0]) == 1486 and m.duty_limit == 324 and m.detect_ma == 1600
    # the stop's minimum travel: 0.9 deg = 4.08 counts -> 4 (the firmware's former fixed value)
    assert m.min_travel == 4


def test_min_travel_follows_the_encoder() -> None:
    """0.9 deg of the link in the motor's counts: 378:1 has 48 * 378 / 360 = 50.4 counts/deg ->
    45 counts; 20.4:1 (2.72 counts/deg: 2.4 counts) keeps the floor of 4 counts."""
    assert home_message(CFG.for_motor("378:1")).min_travel == 45
    assert home_message(CFG.for_motor("20.4:1")).min_travel == 4
    with pytest.raises(InputError, match="min_travel_deg must be a positive number"):
        HomingParams(min_travel_deg=0.0)


def test_the_stop_counts_only_past_min_travel() -> None:
    """The device takes the Home message's min_travel: joint 1 starts 2 deg from its stop (110 deg);
    told 0.9 deg it homes, told 3 deg (the joint can only move 2) it is not taken for one at its
    stop and the sweep runs out."""
    with NativeSim(lockstep=True) as sim:
        r, err = home_from(sim, (120.0, 108.0), params=HomingParams(speed_deg_s=10.0, max_travel_deg=40.0))
    assert r.zeroed and np.all(np.abs(err) <= TOL_COUNTS), (r, err)
    with NativeSim(lockstep=True) as sim:
        with pytest.raises(HomingError, match="homing joint 1 failed: no stop"):
            home_from(sim, (120.0, 108.0),
                      params=HomingParams(speed_deg_s=10.0, max_travel_deg=6.0, min_travel_deg=3.0))


def test_stops_from_a_design_file(tmp_path: Path) -> None:
    f = tmp_path / "d.toml"
    f.write_text('name = "x"\nL0_mm = 101.2\nL1_mm = 101.09\nL2_mm = 108.67\ntheta1o_deg = 153.55\n'
                 'theta1f_deg = 92.37\ntheta2o_deg = 83.07\ntheta2f_deg = 40.44\n'
                 '[homing]\nstop_deg = [86.5, 108.0]\nside = ["min", "max"]\norder = [1, 0]\n')
    st = load_stops(f)
    assert st.stop_deg == (86.5, 108.0) and st.order == (1, 0)
    from fivebar_host.mechanism.design import load_design
    assert load_design(f).L0_mm == 101.2          # the design itself still loads
    assert load_stops("paper") == default_stops()
    f.write_text(f.read_text().replace('side = ["min", "max"]', 'side = ["low", "max"]'))
    with pytest.raises(InputError, match="side"):
        load_stops(f)


@pytest.mark.avr
def test_homing_on_the_avr_firmware(avr_sim) -> None:
    sim = avr_sim("uno")
    r, err = home_from(sim, (125.0, 70.0))
    assert r.zeroed and r.state == "HOLD", r
    assert np.all(np.abs(err) <= TOL_COUNTS), err


def test_cli_home_refuses_bad_choices_in_one_line(capsys) -> None:
    from fivebar_host.cli.main import main

    code = main(["home", "--port", "/dev/nonexistent-fivebar", "--current", "5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and "outside 1..400" in err[0], err
    code = main(["home", "--port", "/dev/nonexistent-fivebar"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and "Traceback" not in err[0], err
