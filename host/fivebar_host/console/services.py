"""What the console's pages read and start besides the device: the therapy records.

:class:`Services` is the console over the therapy library (:mod:`fivebar_host.therapy`), as the
``patient``, ``program``, ``session`` and ``progress`` commands are over it: the patients and
programs come from the database; a session is planned by
:func:`~fivebar_host.therapy.runs.plan_session` (progression, the patient's own path and limit
checks), its row written by :func:`~fivebar_host.therapy.sessions.start_session` before the motion
and completed after it with the metrics of :func:`~fivebar_host.therapy.runs.combine_metrics`;
the controller runs the blocks (it adds pause and resume).  Each finished session gets the
report of :func:`fivebar_host.logs.report.write_report`.
"""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FivebarError, InputError
from ..link.config import DeviceConfig
from ..mechanism.design import load_design
from ..protocol import messages as M
from ..therapy.db import Database
from ..therapy.patients import PatientInput, add_patient, list_patients
from ..therapy.programs import list_programs, program_spec
from ..therapy.progress import progress_data
from ..therapy.runs import PlannedSession, block_metrics, combine_metrics, plan_session, session_config
from ..therapy.sessions import complete_session, get_session, list_sessions, start_session
from .controller import Block, Controller, Run

#: session outcome of the console -> the therapy row's status
STATUS_OF = {"completed": "completed", "fault": "faulted", "stopped": "interrupted",
             "interrupted": "interrupted", "error": "interrupted"}


class _BlockLog:
    """A slice of the session's telemetry arrays: one block, as therapy's block metrics read it."""

    def __init__(self, log: Any, lo: int, hi: int) -> None:
        self._log, self._lo, self._hi = log, lo, hi

    def __getitem__(self, key: str) -> np.ndarray:
        return self._log[key][self._lo:self._hi]

    def running(self) -> np.ndarray:
        return np.flatnonzero(self["state"] == M.State.RUNNING)


class _BlockResult:
    """What therapy's block metrics read of a run: telemetry, tracking summary, device identity."""

    def __init__(self, telemetry: Any, tracking: dict[str, Any], device: dict[str, Any]) -> None:
        self.telemetry, self.tracking, self.device = telemetry, tracking, device


class Services:
    """The therapy records for the console's pages, and the commands that use them."""

    def __init__(self, controller: Controller, db: Database, *, design: str = "paper",
                 logs_dir: str | Path = "logs", report_dir: str | Path | None = None,
                 base_config: DeviceConfig | None = None) -> None:
        self.db = db
        self.design = load_design(design)
        self.logs_dir = Path(logs_dir)
        self.report_dir = Path(report_dir) if report_dir is not None else self.logs_dir / "console-reports"
        if base_config is None:
            from .controller import CONSOLE_HEARTBEAT_TIMEOUT_MS

            base_config = DeviceConfig(heartbeat_timeout_ms=CONSOLE_HEARTBEAT_TIMEOUT_MS)
        self.base_config = base_config
        self.controller = controller
        self._planned: dict[int, PlannedSession] = {}
        self._reports: dict[int, dict[str, Any]] = {}
        self._report_threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        controller.config = base_config
        controller.geometry = self.design.geometry
        controller.force_design = self.design
        controller.on_session_end.append(self._session_ended)

    def close(self, timeout_s: float = 60.0) -> None:
        """Wait for the reports still being written (a report cut off at exit would be lost)."""
        for t in self._report_threads:
            t.join(timeout=timeout_s)

    # -- reads ----------------------------------------------------------------------------
    async def read(self, what: str, query: dict[str, str]) -> Any:
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(None, self._read, what, query)

    def _read(self, what: str, query: dict[str, str]) -> Any:
        parts = [p for p in what.split("/") if p]
        if parts == ["patients"]:
            return [p.to_dict() for p in list_patients(self.db)]
        if parts == ["programs"]:
            return [program_spec(p).to_dict() for p in list_programs(self.db)]
        if parts == ["sessions"]:
            rows = list_sessions(self.db, query.get("patient") or None)
            return [self._row(r.to_dict(), brief=True) for r in rows]
        if len(parts) == 2 and parts[0] == "sessions":
            return self._row(get_session(self.db, _int(parts[1])).to_dict(), brief=False)
        if len(parts) == 4 and parts[0] == "sessions" and parts[2] == "files":
            return self._report_file(_int(parts[1]), parts[3])
        if len(parts) == 2 and parts[0] == "progress":
            return progress_data(self.db, parts[1])
        raise InputError(f"nothing at /api/{what}")

    def _row(self, d: dict[str, Any], brief: bool) -> dict[str, Any]:
        rep = self._reports.get(int(d["id"]), {})
        m = d.get("metrics") or {}
        blocks = m.get("blocks") or []
        d["repetitions_done"] = sum(int(b.get("repetitions_done", 0)) for b in blocks)
        d["duration_s"] = m.get("duration_s")
        d["report"] = rep.get("report", "none (the session did not run in this console)")
        d["figures"] = rep.get("figures", [])
        if brief:
            d.pop("metrics", None)
            d.pop("device", None)
        return d

    def _report_file(self, sid: int, name: str) -> Path:
        rep = self._reports.get(sid)
        if rep is None or not re.fullmatch(r"[A-Za-z0-9_.-]+\.png", name) or name not in rep.get("figures", []):
            raise InputError(f"no file {name} in session {sid}")
        return Path(rep["dir"]) / name

    # -- commands -------------------------------------------------------------------------
    async def command(self, name: str, controller: Controller, args: dict[str, Any]) -> str:
        loop = asyncio.get_running_loop()
        if name == "add_patient":
            return await loop.run_in_executor(None, self._add_patient, args)
        if name == "home":
            return await asyncio.wrap_future(controller.home(self.design, self.base_config))
        if name == "start":
            return await self._start(controller, args)
        raise FivebarError(f"unknown command {name!r}")

    def _add_patient(self, args: dict[str, Any]) -> str:
        try:
            p = PatientInput(pseudonym=str(args.get("id", "")).strip(), hand=str(args.get("hand", "")),
                             finger=str(args.get("finger", "")),
                             phalanx_mm=tuple(float(v) for v in args.get("phalanx_mm", ())),  # type: ignore[arg-type]
                             mcp_deg=tuple(float(v) for v in args.get("mcp_deg", ())),  # type: ignore[arg-type]
                             pip_deg=tuple(float(v) for v in args.get("pip_deg", ())),  # type: ignore[arg-type]
                             notes=str(args.get("notes", "")))
        except (TypeError, ValueError):
            raise InputError("phalanx lengths and joint limits must be numbers") from None
        row = add_patient(self.db, p)
        return f"patient {row.pseudonym} added"

    async def _start(self, controller: Controller, args: dict[str, Any]) -> str:
        pid = str(args.get("patient") or "")
        prog = str(args.get("program") or "")
        if not pid:
            raise InputError("pick a patient first")
        if not prog:
            raise InputError("pick a program first")
        loop = asyncio.get_running_loop()
        planned = await loop.run_in_executor(None, lambda: plan_session(self.db, pid, prog, design=self.design))
        cfg = session_config(planned, self.base_config)
        spec = planned.blocks
        blocks = [Block(name=f"block {i + 1}", fixed=planned.fixed[i], traj=planned.trajs[i], config=cfg,
                        repetitions=int(b.repetitions), cycle_s=float(b.cycle_s),
                        rest_s=float(spec[i - 1].rest_s) if i else 0.0, amplitude=float(b.amplitude))
                  for i, b in enumerate(spec)]
        log_path = (self.logs_dir / pid / f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-"
                    f"{uuid.uuid4().hex[:8]}.mcap").resolve()
        st = controller.status
        dev = st.get("device") or {}
        if not st.get("connected"):
            raise FivebarError("no device connected: connect first")
        port = str(st.get("port") or "")

        def row() -> int:
            r = start_session(self.db, pid, prog, log_path=log_path, device={**dev, "port": port},
                              device_id=f"{dev.get('board', '?')}@{port}",
                              amplitude_scale=planned.blocks[0].amplitude / planned.spec.blocks[0].amplitude,
                              plan=planned.to_dict())
            return int(r.id)

        sid = await loop.run_in_executor(None, row)
        self._planned[sid] = planned
        meta = {"patient": pid, "program": prog, "session_id": sid,
                "metadata": {"fivebar.therapy": {
                    "session_id": sid, "patient": pid, "hand": planned.patient.hand,
                    "finger": planned.patient.finger, "program": prog,
                    "program_sha256": planned.program.sha256, "design": self.design.name}}}
        try:
            fut = await loop.run_in_executor(None, controller.start_session, blocks, meta, log_path)
            msg = await asyncio.wrap_future(fut)
        except BaseException as exc:
            complete_session(self.db, sid, status="interrupted", error=f"not started: {exc}")
            raise
        return f"session {sid} " + msg.removeprefix("session ")

    # -- finished sessions ------------------------------------------------------------------
    def _session_ended(self, run: Run) -> None:
        """In the controller's recording thread: the row completed, then the report (background)."""
        sid = run.meta.get("session_id")
        if sid is None:
            return
        planned = self._planned.pop(int(sid), None)
        blocks_m: list[dict[str, Any]] = []
        log = getattr(run, "telemetry", None)
        for i, (lo_tick, hi_tick) in enumerate(run.block_ticks):
            done = run.block_results[i] if i < len(run.block_results) else {}
            m: dict[str, Any] = {"block": i + 1, "ran": True, "amplitude": run.blocks[i].amplitude,
                                 "repetitions_done": int(done.get("repetitions_done", 0)), "ticks": 0}
            if planned is not None and log is not None and log.n:
                ticks = log["tick"]
                # from the end of the block before: the rest between them is this block's, so
                # that its IMU analysis estimates the gyro bias on it (block_metrics' rest_before)
                first = run.block_ticks[i - 1][1] + 1 if i else lo_tick
                lo, hi = np.searchsorted(ticks, [first, hi_tick + 1])
                part = _BlockLog(log, int(lo), int(hi))
                run_idx = part.running()
                tracking: dict[str, Any] = {"ticks": int(run_idx.size)}
                if run_idx.size:
                    from ..link.session import tracking_summary

                    tracking = tracking_summary(part["sp_q16"][run_idx], part["pos_counts"][run_idx],
                                                run.blocks[i].config, self.design.geometry)
                try:
                    m.update(block_metrics(planned, i, _BlockResult(part, tracking, run.summary.get("device", {})),
                                           run.blocks[i].config))
                except Exception as exc:  # noqa: BLE001 - the row still records what ran
                    m["metrics_error"] = " ".join(str(exc).split())
                m["repetitions_done"] = int(done.get("repetitions_done", 0))
            blocks_m.append(m)
        metrics = {**combine_metrics(blocks_m), "blocks": blocks_m, "duration_s": run.summary.get("duration_s"),
                   "console": {"outcome": run.outcome, "detail": run.detail}}
        status = STATUS_OF.get(run.outcome or "error", "interrupted")
        complete_session(self.db, int(sid), status=status, metrics=metrics,
                         error="" if status == "completed" else (run.detail or run.outcome or ""))
        self._reports[int(sid)] = {"report": "pending", "figures": []}
        t = threading.Thread(target=self._write_report, args=(int(sid), run.log_path), daemon=True,
                             name="fivebar-console-report")
        self._report_threads.append(t)
        t.start()

    def _write_report(self, sid: int, log_path: Path) -> None:
        """``fivebar-host report`` of the session's log, in a process of its own at a lower
        priority: its analysis and matplotlib's drawing hold the interpreter for hundreds of ms
        at a time, and in this process that delayed a STOP's state change on the page by up to
        0.6 s after a 10-minute session."""
        out = self.report_dir / f"session-{sid}"
        cmd = [sys.executable, "-c", _REPORT_CHILD, "report", str(log_path), "--out", str(out), "--json"]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=REPORT_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as exc:
            self._reports[sid] = {"report": f"not available: {' '.join(str(exc).split())}", "figures": []}
            return
        if done.returncode != 0:
            why = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
            self._reports[sid] = {"report": f"not available: {why}", "figures": []}
            return
        rep = json.loads(done.stdout)
        self._reports[sid] = {"report": "ready", "dir": str(out),
                              "figures": [Path(f).name for f in rep["figures"]]}


#: A session's report is given up after this long (s); a 30-minute session's takes about a minute.
REPORT_TIMEOUT_S = 600.0

# the CLI at nice 10: the report yields the CPU to the console, the simulator and the browser
_REPORT_CHILD = "import os, sys; os.nice(10); from fivebar_host.cli.main import main; sys.exit(main(sys.argv[1:]))"


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise InputError(f"not a session number: {text!r}") from None
