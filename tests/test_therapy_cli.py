"""The therapy commands end to end: patient, program, session run (on the real-time simulator
through its pty, and in lockstep), progress, db; bad input for each file and argument; and
``kill -9`` during a session (SQLite and PostgreSQL): the row shows interrupted, the log is
recovered with at most 1 s lost, the database passes its integrity check."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fivebar_host.cli.main import main
from fivebar_host.logs.mcap_io import read_log

HOST = Path(__file__).resolve().parents[1] / "host"
ADD_P001 = ["patient", "add", "P001", "--hand", "right", "--finger", "middle",
            "--phalanges", "50.5,32.3,20.5", "--mcp", "0,20", "--pip", "0,95", "--notes", "study A"]
#: One short block: 1 cycle of 6 s at 0.25 of the ROM, then a second block at 0.3 to exercise the
#: rest.  Both within the paper's 34:1 gearmotor's ratings on this finger (the finger spring's
#: load makes theta1's RMS current over one cycle reach the continuous rating near 0.34).
SHORT = """\
name = "short"
description = "two one-cycle blocks"
[progression]
step = 0.05
max_tracking_rms_mm = 2.0
max_effort_rms_duty = 0.9
[[block]]
amplitude = 0.25
cycle_s = 6.0
repetitions = 1
rest_s = 0.5
[[block]]
amplitude = 0.3
cycle_s = 6.0
repetitions = 1
"""
LONG = "name = 'long'\n[[block]]\namplitude = 0.3\ncycle_s = 6.0\nrepetitions = 50\n"


def cli(capsys, *args: str) -> tuple[int, str, str]:
    """Run ``fivebar-host ARGS`` in this process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as exc:       # argparse
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def ok_json(capsys, *args: str) -> dict:
    code, out, err = cli(capsys, *args, "--json")
    assert code == 0, err
    return json.loads(out)


def one_line_error(capsys, *args: str, contains: str = "") -> str:
    code, out, err = cli(capsys, *args)
    assert code != 0, f"exit 0 for bad input: {out[-500:]}"
    assert "Traceback" not in out + err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "error" in lines[0] and contains.lower() in lines[0].lower(), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def template_db(tmp_path_factory) -> Path:
    """A database with P001 and the program 'short' (copied by the bad-input cases: creating
    and migrating one per case costs more than the cases)."""
    from fivebar_host.therapy.db import open_database
    from fivebar_host.therapy.patients import PatientInput, add_patient
    from fivebar_host.therapy.programs import add_program

    path = tmp_path_factory.mktemp("template") / "therapy.sqlite"
    with open_database(path) as db:
        add_patient(db, PatientInput("P001", "right", "middle", (50.5, 32.3, 20.5), (0.0, 20.0), (0.0, 95.0)))
        add_program(db, "short.toml", text=SHORT)
        with db.engine.connect() as conn:      # everything in the main file, none in the WAL
            conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    return path


@pytest.fixture
def env(tmp_path, monkeypatch):
    """A fresh SQLite database (via $FIVEBAR_DB) with patient P001 and the program files."""
    monkeypatch.setenv("FIVEBAR_DB", str(tmp_path / "therapy.sqlite"))
    (tmp_path / "short.toml").write_text(SHORT)
    (tmp_path / "long.toml").write_text(LONG)
    return tmp_path


def test_patient_and_program_commands(env, capsys):
    p = ok_json(capsys, *ADD_P001)
    assert p["phalanx_mm"] == [50.5, 32.3, 20.5] and p["rom_deg"] == {"mcp": [0.0, 20.0], "pip": [0.0, 95.0]}
    assert [x["pseudonym"] for x in ok_json(capsys, "patient", "list")["patients"]] == ["P001"]
    prog = ok_json(capsys, "program", "add", str(env / "short.toml"))
    assert prog["name"] == "short" and len(prog["blocks"]) == 2 and prog["duration_s"] == 12.5
    assert prog["sha256"] == hashlib.sha256(SHORT.encode()).hexdigest()
    assert [x["name"] for x in ok_json(capsys, "program", "list")["programs"]] == ["short"]
    shown = ok_json(capsys, "program", "show", "short")
    assert shown["toml"] == SHORT and shown["blocks"][1]["amplitude"] == 0.3
    # the design check of the program on this patient's finger
    s = ok_json(capsys, "patient", "show", "P001", "--program", "short")
    assert s["sessions"] == [] and [b["ok"] for b in s["check"]["blocks"]] == [True, True]
    assert all(b["min_singularity_margin_deg"] >= 10.0 for b in s["check"]["blocks"])   # planner margin
    code, out, _ = cli(capsys, "patient", "show", "P001")
    assert code == 0 and out.startswith("P001: right middle")
    info = ok_json(capsys, "db", "info")
    assert info["revision"] == info["head"] == "0003"
    assert ok_json(capsys, "db", "check")["ok"] is True


def _log_time_range_s(path: str) -> float:
    log = read_log(path)
    ts = [t for t, _ in log.iter_json("/fivebar/telemetry")]
    return (max(ts) - min(ts)) / 1e9


@pytest.mark.slow
def test_session_run_on_the_realtime_simulator(env, capsys, realtime_sim):
    """A session against the simulator's pty in real time (the library under `session run
    --port`; the command's --port path itself runs in the kill -9 tests): both blocks with the
    rest, one log with the patient and program, the results stored, listed by the command."""
    from fivebar_host.link.client import Device
    from fivebar_host.link.clock import WallClock
    from fivebar_host.therapy.db import open_database
    from fivebar_host.therapy.runs import run_program_session

    assert cli(capsys, *ADD_P001)[0] == 0
    assert cli(capsys, "program", "add", str(env / "short.toml"))[0] == 0
    # As test_e2e.py's real-time run: a machine loaded far beyond its 2 cores can stall the host
    # past the 100 ms heartbeat and the device then rightly faults; the heartbeat has its own
    # tests, so here the timeout is 1 s.
    with open_database() as db, Device(realtime_sim.port, WallClock()) as dev:
        r = run_program_session(db, "P001", "short", dev, logs_dir=env / "logs",
                                config_kwargs={"heartbeat_timeout_ms": 1000}).to_dict()
    assert r["status"] == "completed" and r["error"] == ""
    log_path = Path(r["log_path"])
    assert log_path.parent == (env / "logs" / "P001").resolve()
    assert r["log_sha256"] == hashlib.sha256(log_path.read_bytes()).hexdigest()
    meta = read_log(log_path).meta()["fivebar.therapy"]
    assert (meta["patient"], meta["program"], str(meta["session_id"])) == ("P001", "short", str(r["id"]))
    blocks = r["metrics"]["blocks"]
    assert [b["ticks"] for b in blocks] == [6000, 6000]      # 1 cycle of 6 s at 1 kHz each
    # real time: the log spans the two cycles and the rest (12.5 s) at least
    assert _log_time_range_s(str(log_path)) >= 12.5
    # the finger reaches the whole block amplitude: measured reach within 5 % of the share
    # (the path tracking error, below 1 mm, is about 1 % of the 60-mm excursion)
    assert r["rom_pip_deg"] == pytest.approx(0.3 * 95.0, rel=0.05)
    assert r["rom_mcp_deg"] == pytest.approx(0.3 * 20.0, rel=0.05)
    assert 0.0 < r["tracking_rms_mm"] < 1.0 and 0.0 < r["effort_rms_duty"] < 1.0
    # fingertip force from the currents (logs/force.py): the simulated finger is a spring
    # (0.05 N/mm, data/plant_params.json), so the larger block pushes harder; both stay below the
    # spring force at the whole 0.3 excursion (about 40 mm -> 2 N) times 2 for damping and the
    # estimate's noise
    f1, f2 = (b["force_mean_n"] for b in blocks)
    assert 0.0 < f1 < f2 < 4.0 and r["force_mean_n"] == pytest.approx((f1 + f2) / 2, rel=1e-9)
    assert r["device_id"] == f"NATIVE_SIM@{realtime_sim.port}" and r["device"]["board"] == "NATIVE_SIM"
    rows = ok_json(capsys, "session", "list", "--patient", "P001")["sessions"]
    assert [(x["id"], x["status"]) for x in rows] == [(r["id"], "completed")]


def test_lockstep_session_progression_and_the_page(env, capsys):
    """A session on the lockstep simulator; the next session's amplitudes are +5 % (tracking and
    effort within the program's bounds); the progress page, export and delete."""
    assert cli(capsys, *ADD_P001)[0] == 0
    assert cli(capsys, "program", "add", str(env / "short.toml"))[0] == 0
    r1 = ok_json(capsys, "session", "run", "--patient", "P001", "--program", "short", "--sim")
    assert r1["status"] == "completed" and r1["amplitude_scale"] == 1.0
    assert [b["amplitude"] for b in r1["metrics"]["blocks"]] == [0.25, 0.3]
    assert [b["ticks"] for b in r1["metrics"]["blocks"]] == [6000, 6000]
    shown = ok_json(capsys, "patient", "show", "P001", "--program", "short")
    assert [b["amplitude"] for b in shown["check"]["blocks"]] == pytest.approx([0.25 * 1.05, 0.3 * 1.05], abs=1e-12)
    assert all(b["why"].startswith("+5%") for b in shown["check"]["blocks"])
    # a second session row (as a console would write it) to see two points on the page
    from fivebar_host.therapy.db import open_database
    from fivebar_host.therapy.sessions import complete_session, start_session

    with open_database() as db:
        row = start_session(db, "P001", "short", log_path=env / "none.mcap")
        r2 = complete_session(db, row.id, status="faulted", metrics={"rom_pip_deg": 20.0},
                              error="device faulted").to_dict()
    out = env / "progress"
    pg = ok_json(capsys, "progress", "--patient", "P001", "--out", str(out))
    assert pg["sessions"] == 2 and pg["counts"]["completed"] == 1 and pg["counts"]["faulted"] == 1
    _check_progress_svg(out / "progress.svg", [r1, r2])
    md = (out / "progress.md").read_text()
    head = next(ln for ln in md.splitlines() if ln.startswith("| session"))
    for col in ("range of motion, MCP [deg]", "range of motion, PIP [deg]", "path tracking error, RMS [mm]",
                "effort", "fingertip force, mean [N]", "zeta error (IMU vs theory), RMS [deg]"):
        assert col in head, (col, head)
    assert f"{r1['force_mean_n']:.3g}" in md and f"{r1['zeta_rms_deg']:.3g}" in md
    table = [ln for ln in md.splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert [ln.split(" | ")[0] for ln in table] == [f"| {r1['id']}", f"| {r2['id']}"]
    assert "P001" in (out / "progress.html").read_text()
    data = json.loads((out / "progress.json").read_text())
    assert [s["rom_pip_deg"] for s in data["sessions"]] == [r1["rom_pip_deg"], r2["rom_pip_deg"]]
    # export covers every row and every file; delete removes them all
    exp = ok_json(capsys, "patient", "export", "P001", "--out", str(env / "export"))
    assert len(exp["sessions"]) == 2 and exp["missing_files"] == [str(env / "none.mcap")]
    assert [f["session"] for f in exp["files"]] == [r1["id"]]
    for f in exp["files"]:
        assert hashlib.sha256((env / "export" / f["file"]).read_bytes()).hexdigest() == f["sha256"]
    manifest = json.loads((env / "export" / "patient.json").read_text())
    assert manifest["patient"]["notes"] == "study A" and [p["name"] for p in manifest["programs"]] == ["short"]
    logs = [Path(r1["log_path"])]
    d = ok_json(capsys, "patient", "delete", "P001", "--yes")
    assert d["sessions"] == 2 and d["files_removed"] == [str(logs[0])]
    assert not any(p.exists() for p in logs) and not logs[0].parent.exists()
    assert ok_json(capsys, "patient", "list")["patients"] == []
    assert ok_json(capsys, "session", "list")["sessions"] == []


def test_a_path_outside_the_workspace_is_refused_before_any_row(env, capsys):
    """A long finger (75, 50, 35 mm) over its whole ROM: its fingertip path reaches farther from a
    crank pivot than the paper's crank and coupler stretched out (L1 + L2), so no pose reaches it."""
    import math
    import re

    assert cli(capsys, "patient", "add", "BIG", "--hand", "left", "--finger", "index", "--phalanges",
               "75,50,35", "--mcp", "0,20", "--pip", "0,100")[0] == 0
    (env / "wide.toml").write_text("name = 'wide'\n[[block]]\namplitude = 1.0\ncycle_s = 10.0\nrepetitions = 1\n")
    assert cli(capsys, "program", "add", str(env / "wide.toml"))[0] == 0
    line = one_line_error(capsys, "session", "run", "--patient", "BIG", "--program", "wide", "--sim",
                          contains="block 1: patient BIG")
    assert "workspace" in line
    m = re.search(r"x = (-?[\d.]+), z = (-?[\d.]+) mm", line)
    assert m, line
    x, z = float(m.group(1)), float(m.group(2))
    # the paper's Table 1 lengths: crank pivots A = (0, 0) and E = (L0, 0); the printed point is
    # rounded to 0.1 mm (0.071 mm of radius at most), so it must lie beyond that much
    L0, L1, L2 = 101.2, 101.09, 108.67
    reach = max(math.hypot(x, z), math.hypot(x - L0, z))
    assert reach > L1 + L2 + 0.071, (x, z, reach)
    assert ok_json(capsys, "session", "list")["sessions"] == []


def test_a_plan_past_the_motor_ratings_is_refused_before_any_row(env, capsys):
    """A large hand at 0.6 of its ROM plans (the planner keeps its margin with vias) but needs more
    of the paper's 34:1 gearmotor than it is rated for: refused, naming the block, the joint and
    the rating; nothing written."""
    import re

    from fivebar_host.mechanism.motors import motor

    assert cli(capsys, "patient", "add", "BIG", "--hand", "left", "--finger", "index", "--phalanges",
               "58,37,24", "--mcp", "0,25", "--pip", "0,100")[0] == 0
    (env / "wide.toml").write_text("name = 'wide'\n[[block]]\namplitude = 0.6\ncycle_s = 10.0\nrepetitions = 1\n")
    assert cli(capsys, "program", "add", str(env / "wide.toml"))[0] == 0
    line = one_line_error(capsys, "session", "run", "--patient", "BIG", "--program", "wide", "--sim",
                          contains="block 1: patient BIG")
    assert "motor 34:1" in line and "joint theta1" in line, line
    m = re.search(r"(RMS current vs continuous rating|peak current vs firmware current limit|peak torque vs stall"
                  r" torque|peak voltage vs supply x duty limit)[^:]*?([\d.]+) of ([\d.]+) (A|N\*m|V)", line)
    assert m, line
    value, limit = float(m.group(2)), float(m.group(3))
    assert value > limit
    if m.group(1).startswith("RMS current"):
        # Pololu's continuous rating: no-load current plus a quarter of (stall - no-load)
        mo = motor("34:1")
        expected = mo.noload_current_A + 0.25 * (mo.stall_current_A - mo.noload_current_A)
        assert limit == pytest.approx(expected, abs=0.005)          # printed to 3 digits
    assert ok_json(capsys, "session", "list")["sessions"] == []
    # the design check shows it too, and the smaller amplitude that the motor drives is ok
    s = ok_json(capsys, "patient", "show", "BIG", "--program", "wide")
    (b,) = s["check"]["blocks"]
    assert b["ok"] is False and "joint theta1" in b["reason"]


@pytest.mark.parametrize("args, contains", [
    (["patient", "add", "P 1", "--hand", "right", "--finger", "middle", "--phalanges", "50,30,20",
      "--mcp", "0,20", "--pip", "0,95"], "pseudonym"),
    (["patient", "add", "P2", "--hand", "middle", "--finger", "middle", "--phalanges", "50,30,20",
      "--mcp", "0,20", "--pip", "0,95"], "hand"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "thumb", "--phalanges", "50,30,20",
      "--mcp", "0,20", "--pip", "0,95"], "three phalanges"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,30",
      "--mcp", "0,20", "--pip", "0,95"], "--phalanges"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,nan,20",
      "--mcp", "0,20", "--pip", "0,95"], "finite"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "500,30,20",
      "--mcp", "0,20", "--pip", "0,95"], "proximal phalanx length must be in"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,30,20",
      "--mcp", "20,0", "--pip", "0,95"], "MCP range of motion"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,30,20",
      "--mcp", "0,20", "--pip", "0,170"], "PIP flexed limit"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,30,20",
      "--mcp", "0,20"], "--pip"),
    (["patient", "add", *ADD_P001[2:]], "already exists"),
    (["patient", "show", "NOBODY"], "no patient"),
    (["patient", "show", "P001", "--program", "nope"], "no program"),
    (["patient", "export", "NOBODY", "--out", "x"], "no patient"),
    (["patient", "delete", "P001"], "--yes"),
    (["patient", "delete", "NOBODY", "--yes"], "no patient"),
    (["program", "add", "missing.toml"], "not found"),
    (["program", "add", "short.toml"], "already exists"),
    (["program", "add", "bad.toml"], "bad.toml: block 1: amplitude must be in (0, 1]"),
    (["program", "show", "nope"], "no program"),
    (["session", "run", "--patient", "NOBODY", "--program", "short", "--sim"], "no patient"),
    (["session", "run", "--patient", "P001", "--program", "nope", "--sim"], "no program"),
    (["session", "run", "--patient", "P001", "--program", "short"], "--port"),
    (["session", "run", "--patient", "P001", "--program", "short", "--port", "/dev/nonexistent-tty"], "nonexistent"),
    (["session", "run", "--patient", "P001", "--program", "short", "--sim", "--design", "nope.toml"], "nope.toml"),
    (["session", "run", "--patient", "P001", "--program", "short", "--sim", "--baud", "0"], "must be positive"),
    (["session", "run", "--patient", "P001", "--program", "short", "--sim", "--timeout", "-1"], "must be positive"),
    (["session", "run", "--patient", "P001", "--program", "short", "--sim", "--pwm-limit-duty", "0.9"],
     "allow_above_default_duty"),
    (["session", "run", "--patient", "P001", "--program", "short", "--port", "x", "--sim"], "not allowed with"),
    (["session", "run", "--patient", "P001", "--program", "short", "--sim", "--heartbeat-timeout-ms", "5000"],
     "10..1000"),
    (["session", "show", "999"], "no session 999"),
    (["session", "show", "x"], "not an integer"),
    (["session", "recover", "999"], "no session 999"),
    (["progress", "--patient", "NOBODY", "--out", "o"], "no patient"),
    (["progress", "--patient", "P001"], "--out"),
    (["patient", "list", "--db", "mysql://u@h/d"], "unsupported backend"),
    (["patient", "list", "--db", "junk.sqlite"], "not a database"),
    (["session", "run", "--patient", "P001", "--program", "short", "--sim", "--motor", "33:1"], "unknown motor"),
    (["session", "run", "--patient", "P001", "--program", "short", "--sim", "--motor", ""], "unknown motor"),
    (["session", "run", "--patient", "P001", "--program", "short", "--port", "x", "--motor", "auto"],
     "--motor auto picks a gearmotor for the simulator"),
    (["patient", "show", "P001", "--program", "short", "--motor", "1:1"], "unknown motor"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,30,20",
      "--mcp", "0,20", "--pip", "0,95", "--stiffness-n-per-mm", "-0.01"], "finger stiffness must be in [0, 10]"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,30,20",
      "--mcp", "0,20", "--pip", "0,95", "--stiffness-n-per-mm", "11"], "finger stiffness must be in [0, 10]"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,30,20",
      "--mcp", "0,20", "--pip", "0,95", "--stiffness-n-per-mm", "nan"], "not a finite number"),
    (["patient", "add", "P2", "--hand", "left", "--finger", "ring", "--phalanges", "50,30,20",
      "--mcp", "0,20", "--pip", "0,95", "--stiffness-n-per-mm", "stiff"], "--stiffness-n-per-mm"),
])
def test_bad_input_is_one_line(env, capsys, monkeypatch, template_db, args, contains):
    monkeypatch.chdir(env)
    shutil.copyfile(template_db, env / "therapy.sqlite")     # P001 and program 'short' in it
    (env / "bad.toml").write_text("name = 'bad'\n[[block]]\namplitude = 2\ncycle_s = 6.0\nrepetitions = 1\n")
    (env / "junk.sqlite").write_bytes(b"not a database at all" * 50)
    one_line_error(capsys, *args, contains=contains)


def test_export_and_progress_into_a_file_are_refused(env, capsys, monkeypatch):
    monkeypatch.chdir(env)
    assert cli(capsys, *ADD_P001)[0] == 0
    (env / "afile").write_text("")
    one_line_error(capsys, "patient", "export", "P001", "--out", "afile/x", contains="cannot create")
    one_line_error(capsys, "progress", "--patient", "P001", "--out", "afile/x", contains="cannot create")


# ----------------------------------------------------------------------------- kill -9 --

def _db_url(kind: str, tmp_path: Path, request) -> str:
    if kind == "sqlite":
        return str(tmp_path / "k.sqlite")
    return request.getfixturevalue("pg_server").create_database("k_" + os.urandom(6).hex())


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_kill_9_during_a_session(kind, tmp_path, capsys, realtime_sim, request):
    """SIGKILL the host 2.5 s into a real-time session (1 s heartbeat, as the real-time run of
    test_e2e.py: a loaded machine must not fault it first): the row shows interrupted, the log is
    recovered losing at most 1 s (the session recorder flushes every 0.5 s), and the database passes
    its integrity check."""
    url = _db_url(kind, tmp_path, request)
    (tmp_path / "long.toml").write_text(LONG)
    add = [a for a in ADD_P001]
    assert cli(capsys, *add, "--db", url)[0] == 0
    assert cli(capsys, "program", "add", str(tmp_path / "long.toml"), "--db", url)[0] == 0
    env = {**os.environ, "PYTHONPATH": str(HOST)}
    proc = subprocess.Popen([sys.executable, "-m", "fivebar_host.cli.main", "session", "run", "--patient", "P001",
                             "--program", "long", "--port", realtime_sim.port, "--db", url,
                             "--logs", str(tmp_path / "logs"), "--heartbeat-timeout-ms", "1000"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        log_dir = tmp_path / "logs" / "P001"
        while not (log_dir.is_dir() and any(p.stat().st_size > 50_000 for p in log_dir.glob("*.mcap"))):
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the session did not start recording"
            time.sleep(0.05)
        time.sleep(2.5)
        t_kill_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    (row,) = ok_json(capsys, "session", "list", "--db", url)["sessions"]
    assert row["status"] == "interrupted" and "ended without completing" in row["error"]
    rec = ok_json(capsys, "session", "recover", str(row["id"]), "--db", url)
    assert rec["input_complete"] is False
    log = read_log(rec["out"])
    last_ns = max(t for t, _ in log.iter_json("/fivebar/telemetry"))
    assert (t_kill_ns - last_ns) / 1e9 <= 1.0
    assert log.meta()["fivebar.therapy"]["patient"] == "P001"
    shown = ok_json(capsys, "session", "show", str(row["id"]), "--db", url)
    assert shown["recovered_log_path"] == rec["out"]
    assert ok_json(capsys, "db", "check", "--db", url)["ok"] is True


def test_a_faulted_session_is_stored_and_the_next_one_backs_off(env, capsys, lockstep_sim):
    """A stiff (spastic) finger faults the device in block 1: the row is `faulted` with what the
    block reached, and the next session backs off 10 % in every block (the one that did not run
    too: a fault is the session's)."""
    from fivebar_host.link.client import Device
    from fivebar_host.link.clock import SimClock
    from fivebar_host.therapy.db import open_database
    from fivebar_host.therapy.programs import get_program, program_spec
    from fivebar_host.therapy.patients import get_patient
    from fivebar_host.therapy.runs import run_program_session
    from fivebar_host.therapy.sessions import next_amplitudes

    assert cli(capsys, *ADD_P001)[0] == 0
    assert cli(capsys, "program", "add", str(env / "short.toml"))[0] == 0
    # 32 x the default 0.05 N/mm: past the following-error bound (docs/safety.md H-SPASM, 16 x)
    lockstep_sim.set("finger_k_N_per_mm", 1.6)
    with open_database() as db, Device(lockstep_sim.port, SimClock(lockstep_sim)) as dev:
        row = run_program_session(db, "P001", "short", dev)
        assert row.status == "faulted" and "device faulted during the run" in row.error
        b1, b2 = row.metrics["blocks"]
        assert b1["faulted"] and 0 < b1["ticks"] < 6000 and b2["ran"] is False
        assert Path(row.log_path).is_file() and row.log_sha256
        prog = get_program(db, "short")
        amps = next_amplitudes(db, get_patient(db, "P001"), prog, program_spec(prog))
        assert amps[0][0] == pytest.approx(0.25 * 0.9, abs=1e-12) and "back off" in amps[0][1]
        assert amps[1][0] == pytest.approx(0.3 * 0.9, abs=1e-12) and "back off" in amps[1][1]


def test_the_largest_hand_s_plan_that_passes_the_sizing_runs_without_a_fault(env, capsys):
    """The same large hand at 0.3 of its ROM passes the sizing with the 34:1 gearmotor (theta1's
    RMS current within its continuous rating) and runs its cycle in the lockstep simulator
    without a fault (at 0.6, past the ratings, the lagging theta1 pushed the simulated chain onto
    its stretched singular stop 2.36 s in: a stall, FOLLOWING_ERROR,ENCODER)."""
    assert cli(capsys, "patient", "add", "BIG", "--hand", "left", "--finger", "index", "--phalanges",
               "58,37,24", "--mcp", "0,25", "--pip", "0,100")[0] == 0
    (env / "fits.toml").write_text("name = 'fits'\n[[block]]\namplitude = 0.3\ncycle_s = 10.0\nrepetitions = 1\n")
    assert cli(capsys, "program", "add", str(env / "fits.toml"))[0] == 0
    (b,) = ok_json(capsys, "patient", "show", "BIG", "--program", "fits")["check"]["blocks"]
    assert b["ok"] is True and b["sizing_verdict"] in ("ok", "marginal") and b["motor"] == "34:1"
    r = ok_json(capsys, "session", "run", "--patient", "BIG", "--program", "fits", "--sim")
    assert r["status"] == "completed" and r["error"] == ""
    assert [x["ticks"] for x in r["metrics"]["blocks"]] == [10000]           # 10 s at 1 kHz
    # the finger reaches the block's amplitude: within 5 % of 0.3 of the PIP ROM
    assert r["rom_pip_deg"] == pytest.approx(0.3 * 100.0, rel=0.05)


def _status_points(ax) -> dict[str, int]:
    """Markers per session status on one progress panel (one line labelled with each status)."""
    return {ln.get_label(): len(ln.get_xdata()) for ln in ax.get_lines() if not ln.get_label().startswith("_")}


def _check_progress_svg(path: Path, rows: list[dict]) -> None:
    """The progress plot written: an SVG document; and its figure has one panel per metric (ROM,
    tracking, effort, fingertip force, zeta), each with a marker per session that measured it,
    in the status's colour group."""
    import datetime as dt
    import xml.etree.ElementTree as ET

    from fivebar_host.therapy.progress import progress_figure

    assert ET.parse(path).getroot().tag == "{http://www.w3.org/2000/svg}svg"
    rows = [{**r, "started_at": dt.datetime.fromisoformat(r["started_at"])} for r in rows]   # JSON: ISO text
    fig = progress_figure(rows, "P")
    panels = {ax.get_gid(): ax for ax in fig.axes}
    assert list(panels) == ["rom_mcp_deg", "rom_pip_deg", "tracking_rms_mm", "effort_rms_duty",
                            "force_mean_n", "zeta_rms_deg"]
    for key, ax in panels.items():
        expected: dict[str, int] = {}
        for r in rows:
            if r.get(key) is not None:
                expected[r["status"]] = expected.get(r["status"], 0) + 1
        assert _status_points(ax) == expected, (key, _status_points(ax), expected)


def test_progress_plot_places_each_session_by_its_value(tmp_path):
    """Each session's marker sits at its days since the first session and at its value (exact:
    the plotted data are the inputs, no arithmetic beyond the day count); the statuses are
    separate, coloured groups; a metric no session measured says so."""
    import datetime as dt

    from fivebar_host.therapy.progress import SERIES, STATUS_COLORS, progress_figure

    t0 = dt.datetime(2026, 1, 1, tzinfo=dt.timezone.utc)
    force = [1.0, 3.0, 2.0, 2.0]
    status = ["completed", "faulted", "completed", "completed"]
    rows = [{"id": i, "started_at": t0 + dt.timedelta(days=d, hours=h), "status": st, "program": "p",
             "amplitude_scale": 1.0, **{k: None for k in SERIES}, "force_mean_n": f}
            for i, (d, h, f, st) in enumerate(zip([0, 1, 3, 7], [0, 12, 0, 6], force, status))]
    fig = progress_figure(rows, "P9")
    ax = {a.get_gid(): a for a in fig.axes}
    lines = {ln.get_label(): ln for ln in ax["force_mean_n"].get_lines()}
    done = lines["completed"]
    assert list(done.get_xdata()) == [0.0, 3.0, 7.25] and list(done.get_ydata()) == [1.0, 2.0, 2.0]
    assert list(lines["faulted"].get_xdata()) == [1.5] and list(lines["faulted"].get_ydata()) == [3.0]
    assert done.get_color() == STATUS_COLORS["completed"] and lines["faulted"].get_color() == STATUS_COLORS["faulted"]
    assert [t.get_text() for t in ax["zeta_rms_deg"].texts] == ["not measured"]
    assert not ax["zeta_rms_deg"].get_lines()
    fig.savefig(tmp_path / "p.svg", format="svg")
    assert (tmp_path / "p.svg").stat().st_size > 1000


def test_the_session_runs_on_the_motor_asked_for_and_the_plant_is_that_motor(env, capsys):
    """A block past the 34:1 gearmotor's continuous rating (P001 at 0.4 of the ROM on a 6-s cycle)
    is refused on the default motor; ``--motor auto`` takes the smallest ratio that passes the
    sizing of both blocks (75:1 by the catalogue's sizing, checked here against size_plan), and the
    simulated plant is that motor: the encoder maps agree (the finger reaches the amplitude) and
    theta1's measured RMS current is the 75:1's prediction rather than the 34:1's."""
    from fivebar_host.link.config import sizing_limits
    from fivebar_host.planning.sizing import size_plan
    from fivebar_host.therapy.db import open_database
    from fivebar_host.therapy.finger import patient_plan
    from fivebar_host.therapy.patients import get_patient
    from fivebar_host.therapy.programs import get_program, program_spec

    assert cli(capsys, *ADD_P001)[0] == 0
    (env / "w.toml").write_text("name = 'w'\n[[block]]\namplitude = 0.4\ncycle_s = 6.0\nrepetitions = 1\n"
                                "rest_s = 0.5\n[[block]]\namplitude = 0.25\ncycle_s = 6.0\nrepetitions = 1\n")
    assert cli(capsys, "program", "add", str(env / "w.toml"))[0] == 0
    one_line_error(capsys, "session", "run", "--patient", "P001", "--program", "w", "--sim",
                   contains="block 1: patient P001")
    with open_database() as db:
        patient = get_patient(db, "P001")
        plans = [patient_plan(patient, b) for b in program_spec(get_program(db, "w")).blocks]
    lim = sizing_limits()
    passing = [{a["motor"] for a in size_plan(p, **lim)["alternatives"] if a["verdict"] == "ok"} for p in plans]
    from fivebar_host.mechanism.motors import motor_names

    expected = next(n for n in motor_names() if all(n in ok for ok in passing))
    assert expected == "75:1"
    shown = ok_json(capsys, "patient", "show", "P001", "--program", "w", "--motor", "auto")["check"]
    assert shown["motor"] == expected and all(b["ok"] and b["motor"] == expected for b in shown["blocks"])
    r = ok_json(capsys, "session", "run", "--patient", "P001", "--program", "w", "--sim", "--motor", "auto")
    assert r["status"] == "completed" and r["motor"] == expected and r["metrics"]["plan"]["motor"] == expected
    assert [b["ticks"] for b in r["metrics"]["blocks"]] == [6000, 6000]
    # the encoder map of the configuration is the plant's: the reach is the amplitude (5 %, as above)
    assert r["rom_pip_deg"] == pytest.approx(0.4 * 95.0, rel=0.05)
    meas = r["metrics"]["blocks"][0]["current_rms_mA"][0] / 1000.0
    pred = {m: size_plan(plans[0], motor=m, **lim)["joints"][0]["rms_current_A"] for m in ("34:1", expected)}
    assert abs(meas - pred[expected]) < abs(meas - pred["34:1"]), (meas, pred)
    # an explicit name works the same way, and the log's configuration has the motor's counts
    r2 = ok_json(capsys, "session", "run", "--patient", "P001", "--program", "w", "--sim", "--motor", "227.1")
    assert r2["status"] == "completed" and r2["motor"] == "227.1:1"
    assert r2["rom_pip_deg"] == pytest.approx(0.4 * 1.05 * 95.0, rel=0.05)    # +5 % after session 1


def test_the_patient_s_finger_stiffness_sizes_and_loads_the_plan(env, capsys):
    """A soft finger (0.01 N/mm) at 0.4 of its ROM passes the 34:1's sizing that the default
    finger (0.05 N/mm) fails; a stiff one (0.2 N/mm) fails it even at 0.25.  The simulated finger
    is the patient's: theta1's measured RMS current is the sizing's prediction for 0.01 N/mm
    rather than for the default finger."""
    from fivebar_host.link.config import sizing_limits
    from fivebar_host.planning.sizing import size_plan
    from fivebar_host.therapy.db import open_database
    from fivebar_host.therapy.finger import patient_plan
    from fivebar_host.therapy.patients import get_patient
    from fivebar_host.therapy.programs import get_program, program_spec

    for name, k in (("SOFT", "0.01"), ("STIFF", "0.2")):
        code, out, err = cli(capsys, "patient", "add", name, *ADD_P001[3:13], "--stiffness-n-per-mm", k)
        assert code == 0 and f"finger {k} N/mm" in out, err
    assert cli(capsys, *ADD_P001)[0] == 0
    (env / "w.toml").write_text("name = 'w'\n[[block]]\namplitude = 0.4\ncycle_s = 6.0\nrepetitions = 1\n"
                                "rest_s = 0.5\n[[block]]\namplitude = 0.25\ncycle_s = 6.0\nrepetitions = 1\n")
    assert cli(capsys, "program", "add", str(env / "w.toml"))[0] == 0
    ok = {n: [b["ok"] for b in ok_json(capsys, "patient", "show", n, "--program", "w")["check"]["blocks"]]
          for n in ("SOFT", "P001", "STIFF")}
    assert ok == {"SOFT": [True, True], "P001": [False, True], "STIFF": [False, False]}
    shown = ok_json(capsys, "patient", "show", "STIFF", "--program", "w")["check"]["blocks"]
    assert "(finger 0.2 N/mm)" in shown[1]["reason"]
    assert ok_json(capsys, "patient", "list")["patients"][1]["finger_k_n_per_mm"] == 0.01   # by pseudonym
    r = ok_json(capsys, "session", "run", "--patient", "SOFT", "--program", "w", "--sim")
    assert r["status"] == "completed" and r["motor"] == "34:1"
    assert r["metrics"]["plan"]["finger_k_N_per_mm"] == 0.01
    with open_database() as db:
        p = patient_plan(get_patient(db, "SOFT"), program_spec(get_program(db, "w")).blocks[0])
    lim = sizing_limits()
    pred = {k: size_plan(p, finger_k_N_per_mm=k, **lim)["joints"][0]["rms_current_A"] for k in (0.01, 0.05)}
    meas = r["metrics"]["blocks"][0]["current_rms_mA"][0] / 1000.0
    assert abs(meas - pred[0.01]) < abs(meas - pred[0.05]), (meas, pred)


def test_the_console_imports_no_private_name_of_the_therapy_package():
    """The console uses the therapy package's public API (block_metrics, not a private helper)."""
    import ast

    from fivebar_host.therapy import runs

    src = Path(runs.__file__).resolve().parents[1] / "console"
    private = []
    for f in sorted(src.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("therapy"):
                private += [f"{f.name}: {a.name}" for a in node.names if a.name.startswith("_")]
    assert private == []
    assert "block_metrics" in runs.__all__ and runs.block_metrics.__doc__


def test_a_later_block_s_imu_analysis_gets_the_rest_before_it():
    """The rest before block 2 is read into block 1's telemetry; block 2's analysis session gets
    block 1's samples after its last RUNNING tick (the rest) first, so its gyro bias is estimated
    on the rest (without them a 60-cycle block's zeta error drifted to 84 deg)."""
    import numpy as np

    from fivebar_host.link.session import TelemetryLog
    from fivebar_host.protocol import messages as M
    from fivebar_host.therapy.runs import _Joined

    def log(states: list[int], tick0: int) -> TelemetryLog:
        t = TelemetryLog()
        for k, st in enumerate(states):
            t.append(M.Telemetry(tick=tick0 + k, state=st, flags=0, sp=(0, 0), pos=(0, 0), pwm=(0, 0), accel=(0, 0, 0),
                                 gyro=(k, 0, 0), imu_tick=tick0 + k, fault=0, current_mA=(0, 0)), 0)
        return t

    R, H = int(M.State.RUNNING), int(M.State.HOLD)
    first = log([H] * 3 + [R] * 5 + [H] * 7, 0)          # block 1, then the 7-tick rest
    second = log([H] * 2 + [R] * 4, 15)
    j = _Joined(first, second)
    assert j["tick"].tolist() == list(range(8, 21))       # the rest's ticks, then block 2's
    assert j["state"].tolist() == [H] * 9 + [R] * 4
    assert j["gyro"][:, 0].tolist() == list(range(8, 15)) + list(range(6))
