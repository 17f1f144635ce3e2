"""bench/bench_power.py on short scenarios: its JSON has every figure the power stage's benchmark
must print, each a number (or a list of numbers) or an explicit null with a reason.

The field list is the benchmark's specification (the power stage's deliverables), written here,
not read from the benchmark; the values are not checked (they are the benchmark's to report,
docs/measurements.md), only that each was measured or says why not.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from typing import Any

import pytest

from support.paths import ROOT

BENCH = ROOT / "bench" / "bench_power.py"

# field -> number of values (1: a scalar, 2: one per joint)
REQUIRED: dict[str, int] = {
    "driver_continuous_A": 1,
    "session_current_rms_A": 2,
    "session_current_peak_A": 2,
    "stall_current_A": 2,
    "overcurrent_reaction_ticks": 1,
    "current_error_pct_fs": 1,
    "thermal_fault_s": 1,
    "slow_stall_reaction_ms": 1,
    "locked_joint_current_A": 2,
    "limit_settle_ms": 2,
    "above_peak_rating_ms": 2,
    "cpu_load_running": 1,
}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def problems(out: dict[str, Any]) -> list[str]:
    """What is wrong with a bench_power JSON: a field missing, of the wrong length, not a number,
    or null without a reason in ``null_reasons``."""
    bad = []
    if not isinstance(out.get("driver"), str) or not out["driver"]:
        bad.append("driver: not a name")
    reasons = out.get("null_reasons")
    if not isinstance(reasons, dict):
        return bad + ["null_reasons: missing"]
    for name, n in REQUIRED.items():
        if name not in out:
            bad.append(f"{name}: missing")
            continue
        v = out[name]
        if v is None:
            if not (isinstance(reasons.get(name), str) and reasons[name].strip()):
                bad.append(f"{name}: null without a reason")
            continue
        vals = [v] if n == 1 else v
        if n == 2 and not (isinstance(v, list) and len(v) == 2):
            bad.append(f"{name}: not one value per joint: {v!r}")
        elif not all(_is_number(x) for x in vals):
            bad.append(f"{name}: not a number: {v!r}")
    return bad


def test_the_checker_finds_a_missing_field_a_bad_value_and_an_unexplained_null() -> None:
    good = {"driver": "x", "null_reasons": {"cpu_load_running": "not run"}, "cpu_load_running": None}
    good.update({k: (1.5 if n == 1 else [1, 2.0]) for k, n in REQUIRED.items() if k != "cpu_load_running"})
    assert problems(good) == []
    assert problems({k: v for k, v in good.items() if k != "thermal_fault_s"}) == ["thermal_fault_s: missing"]
    assert problems({**good, "stall_current_A": [1.0]}) == ["stall_current_A: not one value per joint: [1.0]"]
    assert problems({**good, "limit_settle_ms": [1, float("nan")]})[0].startswith("limit_settle_ms: not a number")
    assert problems({**good, "thermal_fault_s": None}) == ["thermal_fault_s: null without a reason"]
    assert problems({**good, "slow_stall_reaction_ms": True}) == ["slow_stall_reaction_ms: not a number: True"]


CLI = [sys.executable, "-m", "fivebar_host.cli.main", "bench", "power"]


@pytest.fixture(scope="module")
def short_run() -> dict[str, Any]:
    # one session cycle, the stall at 10 and 40 deg/s in one phase each; no --avr; through the
    # CLI, which hands the options after the name to the script
    proc = subprocess.run([*CLI, "--json", "--cycles", "1", "--speeds", "10,40", "--phases", "1"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


@pytest.mark.slow     # ~10-15 s: one session cycle and five native-simulator scenarios
def test_short_run_prints_every_figure_or_a_reason(short_run) -> None:
    assert problems(short_run) == []
    # without --avr the Uno's load is not measured: null, and the reason says so
    assert short_run["cpu_load_running"] is None and "--avr" in short_run["null_reasons"]["cpu_load_running"]


@pytest.mark.slow
def test_short_run_stall_table_has_each_requested_speed(short_run) -> None:
    table = short_run["stall_reaction_ms_by_speed"]
    # the motion's peak speed is the requested one to within a setpoint step's rounding (0.5 %)
    assert [round(r["deg_s"]) for r in table] == [10, 40]
    assert all(len(r["motors_off_ms"]) == 1 for r in table)
    for r in table:
        assert r["worst_ms"] is None or _is_number(r["worst_ms"])


@pytest.mark.parametrize("args", [["--speeds", "fast"], ["--speeds", "0"], ["--cycles", "0"], ["--motor", "60:1"]])
def test_bad_arguments_are_one_line_and_exit_2(args) -> None:
    proc = subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("args", [["--speeds", "fast"], ["--json", "--cycles", "0"]])
def test_the_cli_passes_the_options_to_the_script(args) -> None:
    """``fivebar-host bench power OPTIONS``: the script's own check answers (its message), in one
    line, exit 2 (the CLI's error exit)."""
    proc = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr
    want = "--speeds takes" if "--speeds" in args else "--cycles and --phases must be at least 1"
    assert "benchmark power failed" in proc.stderr and want in proc.stderr, proc.stderr


def test_options_without_a_benchmark_name_are_one_line() -> None:
    proc = subprocess.run([sys.executable, "-m", "fivebar_host.cli.main", "bench", "--avr"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc


@pytest.mark.parametrize("args", [["--phases", "0"], ["--board", "due"]])
def test_stall_current_bench_bad_arguments_are_one_line(args) -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_stall_current.py"), *args],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr
