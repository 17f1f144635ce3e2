"""Therapy records: a long session end to end, progress over many sessions, kill -9 recovery.

    python3 bench/bench_therapy.py --json                       # all three (~3 min on 2 cores)
    python3 bench/bench_therapy.py --only session --minutes 30  # 30 minutes of motion in lockstep
    python3 bench/bench_therapy.py --only progress --sessions 1000
    python3 bench/bench_therapy.py --only kill --repeats 3      # SQLite and PostgreSQL

* ``session``: ``fivebar-host session run --sim --motor auto`` of a program with three blocks of
  ``minutes / 3`` each (10-s cycles at 0.3, 0.35, 0.4 of the ROM, 30-s rests) on the lockstep
  simulator with the plant's default finger and the smallest gear ratio that passes the sizing
  of every block: wall time, status, motor, running ticks, log size, the summary metrics.
* ``progress``: a database with ``sessions`` rows of one patient (one a day, metrics varying),
  then ``fivebar-host progress`` in a fresh process (what a user waits for: start-up, query,
  plots, page) and :func:`write_progress` in this one.
* ``kill``: a real-time session on the simulator's pty, ``SIGKILL`` after ``--kill-after``
  seconds; the log lost is the kill time minus the last telemetry message in the recovered log;
  then ``fivebar-host db check``.  On SQLite and on a throwaway PostgreSQL server.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _paths  # noqa: F401  (tests/ and host/ on sys.path)

from fivebar_host.cli.main import main as cli_main

HOST = Path(__file__).resolve().parents[1] / "host"
PATIENT = ["patient", "add", "B001", "--hand", "right", "--finger", "middle", "--phalanges", "50.5,32.3,20.5",
           "--mcp", "0,20", "--pip", "0,95"]


def _cli_json(*args: str) -> dict:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = cli_main([*args, "--json"])
    out = json.loads(buf.getvalue()) if buf.getvalue().strip() else {}
    if code != 0 and not out:
        raise SystemExit(f"fivebar-host {' '.join(args)} failed ({code})")
    return out


def bench_session(minutes: float, work: Path, amplitudes: list[float], cycle_s: float,
                  extra: list[str], finger_k: float | None = None, motor: str = "auto") -> dict:
    """``fivebar-host session run --sim --motor MOTOR`` of a program of ``minutes`` of motion in
    ``len(amplitudes)`` blocks; the patient gets ``--stiffness-n-per-mm finger_k`` if given (the
    sizing and the simulated finger use it), else the plant's default finger."""
    db = str(work / "session.sqlite")
    reps = max(1, int(round(minutes * 60.0 / len(amplitudes) / cycle_s)))
    prog = work / "long.toml"
    prog.write_text("name = 'long'\n" + "".join(
        f"[[block]]\namplitude = {a}\ncycle_s = {cycle_s}\nrepetitions = {reps}\nrest_s = 30.0\n" for a in amplitudes))
    stiff = [] if finger_k is None else ["--stiffness-n-per-mm", str(finger_k)]
    _cli_json(*PATIENT, *stiff, "--db", db)
    _cli_json("program", "add", str(prog), "--db", db)
    t0 = time.monotonic()
    r = _cli_json("session", "run", "--patient", "B001", "--program", "long", "--sim", "--motor", motor,
                  "--db", db, *extra)
    wall = time.monotonic() - t0
    if "status" not in r:
        raise SystemExit(f"session run refused: {r}")
    blocks = r["metrics"]["blocks"]
    return {"amplitudes": amplitudes, "cycle_s": cycle_s, "options": extra, "finger_k_N_per_mm": finger_k,
            "motor_asked": motor, "motor": r.get("motor"),
            "sizing": [b.get("sizing") for b in r["metrics"].get("plan", {}).get("blocks", [])],
            "motion_s": len(amplitudes) * reps * cycle_s, "rests_s": 30.0 * (len(amplitudes) - 1),
            "wall_s": round(wall, 1), "status": r["status"], "force_mean_n": r["force_mean_n"],
            "blocks": [{k: b.get(k) for k in ("amplitude", "ticks", "faulted", "fault", "tracking_rms_mm",
                                              "effort_rms_duty", "current_rms_mA", "force_mean_n",
                                              "zeta_rms_deg", "zeta_note", "rom_pip_deg")} for b in blocks],
            "running_ticks": r["metrics"]["running_ticks"], "log_mb": round(Path(r["log_path"]).stat().st_size / 1e6, 1),
            "rom_pip_deg": r["rom_pip_deg"], "tracking_rms_mm": r["tracking_rms_mm"],
            "effort_rms_duty": r["effort_rms_duty"], "zeta_rms_deg": r["zeta_rms_deg"],
            "error": r["error"]}


def bench_progress(n: int, work: Path, repeats: int = 7) -> dict:
    from fivebar_host.therapy.db import open_database
    from fivebar_host.therapy.models import Patient, Program, TherapySession
    from fivebar_host.therapy.progress import write_progress
    from sqlalchemy import select

    path = work / "progress.sqlite"
    _cli_json(*PATIENT, "--db", str(path))
    (work / "p.toml").write_text("name = 'p'\n[[block]]\namplitude = 0.3\ncycle_s = 6.0\nrepetitions = 2\n")
    _cli_json("program", "add", str(work / "p.toml"), "--db", str(path))
    t0 = dt.datetime(2026, 1, 1, 9, 0, tzinfo=dt.timezone.utc)
    with open_database(path) as db:
        with db.write() as s:
            pid = s.scalars(select(Patient.id)).one()
            gid = s.scalars(select(Program.id)).one()
            for i in range(n):
                st = "faulted" if i % 50 == 7 else ("interrupted" if i % 97 == 3 else "completed")
                s.add(TherapySession(
                    patient_id=pid, program_id=gid, started_at=t0 + dt.timedelta(days=i),
                    finished_at=t0 + dt.timedelta(days=i, minutes=20), status=st, device={"port": "bench"},
                    device_id="bench", log_path=f"/nonexistent/{i}.mcap", amplitude_scale=1.0 + i / n,
                    metrics={}, rom_mcp_deg=8.0 + 4.0 * i / n, rom_pip_deg=38.0 + 20.0 * i / n,
                    tracking_rms_mm=0.4 + 0.05 * (i % 7), effort_rms_duty=0.3 + 0.01 * (i % 5),
                    force_mean_n=1.0 + 0.5 * i / n, zeta_rms_deg=15.0 + (i % 11) * 0.2))
        t = time.monotonic()
        res = write_progress(db, "B001", work / "out-inproc")
        inproc = time.monotonic() - t
    env = {**os.environ, "PYTHONPATH": str(HOST)}
    cmd = [sys.executable, "-m", "fivebar_host.cli.main", "progress", "--patient", "B001", "--out",
           str(work / "out-cli"), "--db", str(path)]
    runs = []
    for _ in range(repeats):
        t = time.monotonic()
        subprocess.run(cmd, check=True, env=env, capture_output=True)
        runs.append(time.monotonic() - t)
    import statistics

    return {"sessions": res["sessions"], "command_wall_s": [round(v, 2) for v in runs],
            "command_wall_median_s": round(statistics.median(runs), 2), "command_wall_max_s": round(max(runs), 2),
            "in_process_s": round(inproc, 2), "svg_bytes": Path(res["svg"]).stat().st_size,
            "load_average": [round(v, 2) for v in os.getloadavg()], "target_s": 2.0}


def _kill_once(url: str, work: Path, after_s: float, tag: str) -> dict:
    from fivebar_host.link.sim import NativeSim
    from fivebar_host.logs.mcap_io import read_log

    (work / "k.toml").write_text("name = 'k'\n[[block]]\namplitude = 0.3\ncycle_s = 6.0\nrepetitions = 100\n")
    _cli_json(*PATIENT[:2], tag, *PATIENT[3:], "--db", url)
    if not any(p["name"] == "k" for p in _cli_json("program", "list", "--db", url)["programs"]):
        _cli_json("program", "add", str(work / "k.toml"), "--db", url)
    logs = work / f"logs-{tag}"
    env = {**os.environ, "PYTHONPATH": str(HOST)}
    with NativeSim(lockstep=False) as sim:
        proc = subprocess.Popen([sys.executable, "-m", "fivebar_host.cli.main", "session", "run", "--patient", tag,
                                 "--program", "k", "--port", sim.port, "--db", url, "--logs", str(logs),
                                 "--heartbeat-timeout-ms", "1000"],   # a loaded host must not fault it first
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while not (logs.is_dir() and any(p.stat().st_size > 50_000 for p in logs.rglob("*.mcap"))):
            if proc.poll() is not None:
                raise SystemExit(f"the session ended before the kill (exit {proc.returncode})")
            time.sleep(0.05)
        time.sleep(after_s)
        t_kill = time.time_ns()
        ended_before = proc.poll() is not None    # e.g. a HEARTBEAT fault on a starved host
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    rows = [s for s in _cli_json("session", "list", "--patient", tag, "--db", url)["sessions"]]
    rec = _cli_json("session", "recover", str(rows[-1]["id"]), "--db", url)
    last = max(t for t, _ in read_log(rec["out"]).iter_json("/fivebar/telemetry"))
    check = _cli_json("db", "check", "--db", url)
    return {"status_after": rows[-1]["status"], "ended_before_kill": ended_before,
            "lost_s": None if ended_before else round((t_kill - last) / 1e9, 3),
            "kept_messages": rec.get("messages"), "integrity_ok": check["ok"]}


def bench_kill(repeats: int, after_s: float, work: Path) -> dict:
    from support.postgres import start_server

    out: dict = {}
    srv = start_server()
    try:
        for kind in ("sqlite", "postgresql"):
            url = str(work / "kill.sqlite") if kind == "sqlite" else srv.create_database("kill")
            runs = [_kill_once(url, work, after_s, f"K{kind[0]}{i}") for i in range(repeats)]
            lost = [r["lost_s"] for r in runs if r["lost_s"] is not None]
            out[kind] = {"runs": runs, "max_lost_s": max(lost) if lost else None,
                         "all_interrupted": all(r["status_after"] == "interrupted" for r in runs),
                         "all_integrity_ok": all(r["integrity_ok"] for r in runs)}
    finally:
        srv.stop()
    out["target_lost_s"] = 1.0
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("session", "progress", "kill"), action="append")
    ap.add_argument("--minutes", type=float, default=30.0, help="motion of the long session (default 30)")
    ap.add_argument("--amplitudes", default="0.3,0.35,0.4", help="the long session's block amplitudes")
    ap.add_argument("--cycle-s", type=float, default=10.0, help="the long session's cycle (default 10 s)")
    ap.add_argument("--session-args", default="", help="extra 'session run' options, e.g. '--pwm-limit-duty 1 --allow-full-duty'")
    ap.add_argument("--finger-k", type=float, default=None, metavar="N_PER_MM",
                    help="the patient's finger stiffness (patient add --stiffness-n-per-mm; default: the plant's 0.05)")
    ap.add_argument("--motor", default="auto", help="the session's gearmotor (default auto: the smallest ratio "
                                                     "that passes the sizing of every block)")
    ap.add_argument("--sessions", type=int, default=1000, help="rows for the progress timing (default 1000)")
    ap.add_argument("--progress-runs", type=int, default=7, help="fresh-process runs of progress (default 7)")
    ap.add_argument("--repeats", type=int, default=3, help="kill -9 runs per backend (default 3)")
    ap.add_argument("--kill-after", type=float, default=3.0, metavar="S", help="seconds into the session (default 3)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    which = args.only or ["session", "progress", "kill"]
    res: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-therapy-") as d:
        work = Path(d)
        if "progress" in which:
            res["progress"] = bench_progress(args.sessions, work, args.progress_runs)
        if "kill" in which:
            res["kill"] = bench_kill(args.repeats, args.kill_after, work)
        if "session" in which:
            res["session"] = bench_session(args.minutes, work, [float(a) for a in args.amplitudes.split(",")],
                                           args.cycle_s, args.session_args.split(), args.finger_k, args.motor)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            print(f"{k}: {json.dumps(v)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
