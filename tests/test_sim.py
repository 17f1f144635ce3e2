"""The native simulator fivebar-sim (firmware/hal/sim): the pseudo-terminal, lockstep
and realtime pacing, the modelled UART rate, the stdin control protocol, fault
injection, the truth file and the EEPROM file.

These tests use only the simulated HAL's own behaviour (the `--loopback` line test
and the control protocol), so they hold whichever firmware core is linked.
"""

from __future__ import annotations

import csv
import os
import select
import subprocess
import time
from pathlib import Path

import pytest
import serial

# sim_exe: tests/conftest.py (the native build, one cmake at a time)


class Sim:
    """A running fivebar-sim with a line-oriented stdin/stdout conversation."""

    def __init__(self, exe: Path, *args: str) -> None:
        self.proc = subprocess.Popen([str(exe), *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE)
        self._buf = b""
        first = self.readline(timeout_s=10.0)
        assert first.startswith("PORT "), first
        self.port = first.split(" ", 1)[1]

    def readline(self, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        fd = self.proc.stdout.fileno()
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            assert left > 0, "simulator did not answer"
            r, _, _ = select.select([fd], [], [], left)
            if r:
                chunk = os.read(fd, 4096)
                assert chunk, "simulator exited: " + self.proc.stderr.read().decode(errors="replace")
                self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return line.decode()

    def cmd(self, line: str, timeout_s: float = 20.0) -> str:
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()
        return self.readline(timeout_s)

    def kv(self, line: str) -> dict[str, float]:
        ans = self.cmd(line)
        return {k: float(v) for k, v in (t.split("=", 1) for t in ans.split()[1:])}

    def quit(self) -> int:
        if self.proc.poll() is None:
            self.proc.stdin.write(b"quit\n")
            self.proc.stdin.flush()
        try:
            return self.proc.wait(timeout=10)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()


@pytest.fixture
def lockstep(sim_exe: Path):
    sims: list[Sim] = []

    def start(*args: str) -> Sim:
        s = Sim(sim_exe, "--lockstep", *args)
        sims.append(s)
        return s

    yield start
    for s in sims:
        s.quit()


def test_prints_port_first_and_pyserial_opens_it(lockstep, tmp_path: Path) -> None:
    port_file = tmp_path / "port"
    sim = lockstep("--port-file", str(port_file))
    assert port_file.read_text().strip() == sim.port
    with serial.Serial(sim.port, baudrate=1_000_000, timeout=0) as ser:
        assert ser.is_open
        ser.write(b"\x00")  # the core may ignore it; the pty must take it
    assert sim.cmd("step 5") == "ok 5"


def test_lockstep_step_counts_ticks(lockstep) -> None:
    sim = lockstep()
    assert sim.cmd("step 1") == "ok 1"
    assert sim.cmd("step 999") == "ok 1000"
    assert sim.cmd("step 0") == "ok 1000"
    assert sim.kv("state")["tick"] == 1000
    assert sim.cmd("step -3").startswith("err")
    assert sim.cmd("frobnicate").startswith("err")


@pytest.mark.parametrize("baud", [115200, 1_000_000])
def test_uart_moves_baud_over_10000_bytes_per_tick(lockstep, baud: int) -> None:
    # 8N1: 10 bits per byte, so baud/10 bytes per second, baud/10/1000 per 1 ms tick.
    sim = lockstep("--loopback", "--baud", str(baud))
    per_tick = baud / 10 / 1000
    with serial.Serial(sim.port, timeout=0) as ser:
        ser.reset_input_buffer()
        data = bytes(range(256)) * 4
        ser.write(data)
        ser.flush()
        time.sleep(0.05)  # let the pty carry the bytes to the simulator's side
        ticks = 8
        sim.cmd(f"step {ticks}")
        got = _read_for(ser, 0.1)
        assert abs(len(got) - int(per_tick * ticks)) <= 1, (len(got), per_tick * ticks)
        sim.cmd("step 1000")
        got += _read_for(ser, 0.2)
        assert got == data  # nothing lost, nothing reordered


def _read_for(ser: serial.Serial, seconds: float) -> bytes:
    out = b""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out += ser.read(4096)
        time.sleep(0.005)
    return out


def test_realtime_runs_at_1khz(sim_exe: Path) -> None:
    sim = Sim(sim_exe, "--realtime")
    try:
        time.sleep(0.3)
        a = sim.kv("stats")
        time.sleep(1.0)
        b = sim.kv("stats")
        wall_s = b["wall_s"] - a["wall_s"]
        stalled_s = b["stalled_s"] - a["stalled_s"]
        rate = (b["tick"] - a["tick"]) / (wall_s - stalled_s)
        # Real time is the rate over the second: absolute deadlines make up for a late tick;
        # only a host stall past 5 ms is given up (resync, stalled_s; the next test), and no
        # more than a fifth of the second.
        assert rate == pytest.approx(1000.0, rel=0.03)
        assert 0.0 <= stalled_s <= 0.2 * wall_s
        # Late ticks are counted (`overruns`) but not bounded here: on 2 shared cores with a
        # second test worker they reached 20 % of the ticks (one run of the suite) while the
        # rate held.  A host stall past 5 ms resyncs the clock (counted; the next test), and
        # the rate above bounds the time lost that way to 3 %.
        assert 0 <= b["overruns"] <= b["tick"] and b["resyncs"] >= a["resyncs"]
        assert sim.cmd("step 5").startswith("err")  # stepping is for --lockstep only
    finally:
        sim.quit()


def test_realtime_stands_still_over_a_host_stall(sim_exe: Path) -> None:
    """A simulator the host did not schedule (SIGSTOP for 200 ms) resyncs its clock instead of
    running the missed ticks in a burst: simulated time stands still over the stall, as a device
    never stalls, so the stall is not counted against the heartbeat watchdog."""
    import signal

    sim = Sim(sim_exe, "--realtime")
    try:
        time.sleep(0.3)
        a = sim.kv("stats")
        os.kill(sim.proc.pid, signal.SIGSTOP)
        time.sleep(0.2)
        os.kill(sim.proc.pid, signal.SIGCONT)
        time.sleep(0.3)
        b = sim.kv("stats")
        wall_s = b["wall_s"] - a["wall_s"]
        assert b["resyncs"] >= a["resyncs"] + 1
        assert b["stalled_s"] - a["stalled_s"] >= 0.19       # the 200 ms, less SIGSTOP's latency
        # The 200 ms are missing from the ticks (a burst would have made them up): at most the
        # rest of the interval at 1 kHz, with the previous test's 3 % and 5 ms of catch-up.
        assert b["tick"] - a["tick"] <= (wall_s - 0.2) * 1000.0 * 1.03 + 5, (b["tick"] - a["tick"], wall_s)
        assert b["tick"] - a["tick"] >= 0.25 * 1000.0 * 0.9      # and it ran again afterwards
    finally:
        sim.quit()


def test_realtime_ticks_option_ends_after_n_ticks(sim_exe: Path) -> None:
    t0 = time.monotonic()
    proc = subprocess.run([str(sim_exe), "--realtime", "--ticks", "300"], capture_output=True, text=True,
                          timeout=20, stdin=subprocess.DEVNULL)
    wall = time.monotonic() - t0
    assert proc.returncode == 0
    assert proc.stdout.startswith("PORT /dev/")
    assert "300 ticks" in proc.stderr
    assert 0.29 < wall < 1.5  # 300 ticks of 1 ms, plus start-up


def _value(sim, name: str) -> float:
    """The number that ``get NAME`` answers (``value NAME X``), after checking the answer's form."""
    word, got, x = sim.cmd(f"get {name}").split()
    assert (word, got) == ("value", name)
    return float(x)


def test_set_get_and_unknown_parameter(lockstep) -> None:
    sim = lockstep()
    assert sim.cmd("set finger_k_N_per_mm 0.2") == "ok"
    # `get` prints %.12g: a set value comes back to 12 significant digits (rel 5e-12)
    assert _value(sim, "finger_k_N_per_mm") == pytest.approx(0.2, rel=5e-12)
    assert sim.cmd("set finger_k 0.3") == "ok"  # alias
    assert _value(sim, "finger_k_N_per_mm") == pytest.approx(0.3, rel=5e-12)
    assert sim.cmd("set gravity 0") == "ok"
    assert sim.cmd("get gravity_on") == "value gravity_on 0"
    assert sim.cmd("set no_such_thing 1").startswith("err unknown parameter")
    assert sim.cmd("set finger_k nan").startswith("err")


def test_links_rest_at_the_zero_pose_with_the_motors_off(lockstep) -> None:
    sim = lockstep()
    sim.cmd("step 500")
    st = sim.kv("state")
    assert st["enabled"] == 0 and st["duty1"] == 0 and st["duty2"] == 0
    # `state` prints theta with %.6f: at rest means the printed value, to its last digit 1e-6 deg
    assert st["theta1_deg"] == pytest.approx(153.55, abs=1e-6)
    assert st["theta2_deg"] == pytest.approx(83.07, abs=1e-6)
    assert st["enc1"] == 0 and st["enc2"] == 0


def test_estop_and_encoder_cut_injection(lockstep) -> None:
    sim = lockstep()
    assert sim.cmd("inject estop 1") == "ok"
    assert sim.kv("state")["estop"] == 1
    assert sim.cmd("inject estop 0") == "ok"
    assert sim.kv("state")["estop"] == 0
    # Let the links fall (not parked, motors off): joint 0's counter moves, unless cut.
    assert sim.cmd("set park_at_reset 0") == "ok"
    assert sim.cmd("set finger_k 0") == "ok"
    assert sim.cmd("pose 150 80") == "ok"
    assert sim.cmd("inject encoder_cut 0") == "ok"
    sim.cmd("step 200")
    st = sim.kv("state")
    assert abs(st["theta1_deg"] - 150.0) > 1.0   # the link moved...
    assert st["enc1"] == 0                       # ...the cut encoder did not count
    assert st["enc2"] != 0
    assert sim.cmd("inject encoder_cut 0 0") == "ok"
    sim.cmd("step 1")
    assert sim.kv("state")["enc1"] != 0
    assert sim.cmd("inject encoder_cut 7").startswith("err")
    assert sim.cmd("inject warp_drive 1").startswith("err unknown injection")
    assert sim.cmd("pose 175 5").startswith("err")


def test_imu_absent_makes_i2c_nack(lockstep) -> None:
    sim = lockstep()
    sim.cmd("step 100")
    a = sim.kv("stats")
    assert a["i2c_transactions"] > 0 and a["i2c_nacks"] == 0
    assert sim.cmd("inject imu_absent 1") == "ok"
    sim.cmd("step 600")   # the core retries a lost IMU at a slow rate
    b = sim.kv("stats")
    assert b["i2c_nacks"] >= 1


def test_power_cycle_turns_the_motors_off_and_restarts_the_counters(lockstep) -> None:
    sim = lockstep()
    sim.cmd("set park_at_reset 0")
    sim.cmd("pose 150 80")
    sim.cmd("step 100")
    assert sim.kv("state")["enc1"] != 0
    assert sim.cmd("inject power_cycle") == "ok"
    sim.cmd("step 1")
    st = sim.kv("state")
    assert st["enabled"] == 0
    assert abs(st["enc1"]) <= 2  # restarted at 0 where the links were (they keep falling)


def test_truth_file_has_one_row_per_tick(lockstep, tmp_path: Path) -> None:
    truth = tmp_path / "truth.csv"
    sim = lockstep("--truth", str(truth))
    sim.cmd("step 250")
    assert sim.quit() == 0
    rows = list(csv.DictReader(truth.open()))
    assert len(rows) == 250
    assert [int(r["tick"]) for r in rows] == list(range(250))
    assert float(rows[-1]["theta1_deg"]) == pytest.approx(153.55, abs=1e-6)
    assert float(rows[-1]["t_s"]) == pytest.approx(0.250, abs=1e-6)   # printed %.6f: 1e-6 s


def test_eeprom_persists_across_runs(lockstep, sim_exe: Path, tmp_path: Path) -> None:
    ee = tmp_path / "eeprom.bin"
    sim = lockstep("--eeprom", str(ee))
    assert sim.cmd("nv 10") == "nv 10 255"  # erased
    assert sim.cmd("nv 10 42") == "ok"
    assert sim.quit() == 0
    assert ee.stat().st_size == 1024
    sim2 = lockstep("--eeprom", str(ee))
    assert sim2.cmd("nv 10") == "nv 10 42"
    assert sim2.cmd("nv 1024").startswith("err")


def test_plant_override_file(lockstep, sim_exe: Path, tmp_path: Path) -> None:
    f = tmp_path / "plant.json"
    f.write_text('{"finger_k_N_per_mm": 0.125, "tip_mass_g": 30}')
    sim = lockstep("--plant", str(f))
    assert _value(sim, "finger_k_N_per_mm") == pytest.approx(0.125, rel=5e-12)   # %.12g
    assert _value(sim, "tip_mass_g") == pytest.approx(30.0, rel=5e-12)
    bad = tmp_path / "bad.json"
    bad.write_text('{"no_such": 1}')
    proc = subprocess.run([str(sim_exe), "--lockstep", "--plant", str(bad)], capture_output=True, text=True,
                          timeout=10, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "no_such" in proc.stderr


@pytest.mark.parametrize("args", [["--baud", "fast"], ["--bogus"], ["--seed", "-1"], ["--truth"]])
def test_bad_arguments_give_one_line_and_exit_2(sim_exe: Path, args: list[str]) -> None:
    proc = subprocess.run([str(sim_exe), *args], capture_output=True, text=True, timeout=10,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1


def test_help_has_an_example(sim_exe: Path) -> None:
    proc = subprocess.run([str(sim_exe), "--help"], capture_output=True, text=True, timeout=10)
    assert proc.returncode == 0
    assert "example: fivebar-sim --lockstep" in proc.stdout
