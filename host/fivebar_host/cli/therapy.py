"""``fivebar-host patient|program|session|progress|db``: the therapy records (thin over
:mod:`fivebar_host.therapy`).

Every command takes ``--db URL|PATH`` (default ``$FIVEBAR_DB``, else one SQLite file in the
user's data directory); the database is created and migrated on first use.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable

from ..errors import InputError
from ._common import add_duty_limit_args, add_json_flag, duty_limit_kwargs, emit, positive_float, positive_int

DB_HELP = ("database: an SQLAlchemy URL (postgresql+psycopg://user@/db?host=/run/postgresql) or a "
           "SQLite file path (default $FIVEBAR_DB, else therapy.sqlite in the user's data directory)")


def _floats(n: int, what: str) -> Callable[[str], tuple[float, ...]]:
    """argparse type: ``n`` comma-separated finite numbers."""
    from ._common import finite_float

    def parse(text: str) -> tuple[float, ...]:
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != n:
            raise argparse.ArgumentTypeError(f"{what}: give {n} comma-separated numbers, got {text!r}")
        return tuple(finite_float(p) for p in parts)

    return parse


def _heartbeat_ms(text: str) -> int:
    """argparse type: the heartbeat timeout, 10..1000 ms (the safety bound stays near the default)."""
    value = positive_int(text)
    if not 10 <= value <= 1000:
        raise argparse.ArgumentTypeError(f"must be 10..1000 ms, got {text!r}")
    return value


def _motor_name(text: str) -> str:
    """argparse type: a catalogue gearmotor ('227.1:1', '75') or 'auto'; its canonical name."""
    from ..mechanism.motors import motor

    if text.strip().lower() == "auto":
        return "auto"
    try:
        return motor(text).name
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _stiffness(text: str) -> float:
    """argparse type: a finger stiffness, N/mm (finite; the range is checked with the patient)."""
    from ._common import finite_float

    return finite_float(text)


MOTOR_HELP = ("the device's gearmotor, a Pololu 25D HP 6 V ratio as in 'design check --motor' (e.g. 34:1, "
              "227.1:1): the sizing check, the encoder map, the configuration and, with --sim, the simulated "
              "plant use it (default 34:1, the paper's device); 'auto' (--sim only): the smallest ratio that "
              "passes the sizing of every block")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--db", metavar="URL|PATH", help=DB_HELP)
    add_json_flag(p)


def _open(args: argparse.Namespace) -> Any:
    from ..therapy.db import open_database

    return open_database(args.db)


def _sub(group: Any, name: str, help_: str, example: str, func: Callable[[argparse.Namespace], int]
         ) -> argparse.ArgumentParser:
    p = group.add_parser(name, help=help_, description=help_, epilog=f"Example:\n  {example}",
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(p)
    p.set_defaults(func=func)
    return p


def _group(subparsers: Any, name: str, help_: str) -> Any:
    g = subparsers.add_parser(name, help=help_, description=help_)
    sub = g.add_subparsers(dest=f"{name}_command", metavar="SUBCOMMAND")
    sub.required = True
    return sub


def register(subparsers: Any) -> None:
    # -- patient ------------------------------------------------------------------------------
    g = _group(subparsers, "patient", "therapy patients (pseudonymous): add, list, show, export, delete")
    p = _sub(g, "add", "add a patient with the trained finger's phalanx lengths and range of motion",
             "fivebar-host patient add P001 --hand right --finger middle --phalanges 50.5,32.3,20.5 "
             "--mcp 0,20 --pip 0,95", _patient_add)
    p.add_argument("pseudonym", help="the patient's pseudonymous ID (letters, digits, . _ -)")
    p.add_argument("--hand", required=True, help="left or right")
    p.add_argument("--finger", required=True, help="index, middle, ring or little")
    p.add_argument("--phalanges", required=True, type=_floats(3, "--phalanges"), metavar="P,M,D",
                   help="measured proximal, middle, distal phalanx lengths, mm")
    p.add_argument("--mcp", required=True, type=_floats(2, "--mcp"), metavar="EXT,FLEX",
                   help="MCP range of motion: extended and flexed limit, deg of flexion")
    p.add_argument("--pip", required=True, type=_floats(2, "--pip"), metavar="EXT,FLEX",
                   help="PIP range of motion: extended and flexed limit, deg of flexion")
    p.add_argument("--notes", default="", help="free text")
    p.add_argument("--stiffness-n-per-mm", type=_stiffness, default=None, metavar="K",
                   help="the finger's measured stiffness against the device, N/mm, 0..10 (default: not "
                        "measured, the simulated plant's 0.05): the sizing check and the simulated finger use it")
    _sub(g, "list", "list the patients", "fivebar-host patient list --json", _patient_list)
    p = _sub(g, "show", "a patient, their sessions and (with --program) the design check of the "
                        "program's blocks on their finger", "fivebar-host patient show P001 --program basic",
             _patient_show)
    p.add_argument("pseudonym")
    p.add_argument("--program", help="check this program's blocks (next session's amplitudes) for the patient")
    p.add_argument("--design", default="paper", help="design name or file (default paper)")
    p.add_argument("--motor", type=_motor_name, default=None, metavar="NAME", help=MOTOR_HELP.replace(" (--sim only)", ""))
    p = _sub(g, "export", "write every row and every log of a patient to a directory",
             "fivebar-host patient export P001 --out export/P001", _patient_export)
    p.add_argument("pseudonym")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p = _sub(g, "delete", "delete a patient: every row and every log file", "fivebar-host patient delete P001 --yes",
             _patient_delete)
    p.add_argument("pseudonym")
    p.add_argument("--yes", action="store_true", help="really delete (required)")

    # -- program ------------------------------------------------------------------------------
    g = _group(subparsers, "program", "therapy programs (TOML files of blocks): add, list, show")
    p = _sub(g, "add", "add a program file", "fivebar-host program add programs/basic.toml", _program_add)
    p.add_argument("file", help="program TOML file")
    p.add_argument("--replace", action="store_true", help="replace a program of the same name no session ran yet")
    _sub(g, "list", "list the programs", "fivebar-host program list", _program_list)
    p = _sub(g, "show", "a program's blocks and rules", "fivebar-host program show basic", _program_show)
    p.add_argument("name")

    # -- session ------------------------------------------------------------------------------
    g = _group(subparsers, "session", "therapy sessions: run, list, show, recover")
    p = _sub(g, "run", "run a program for a patient on a device and store the session",
             "fivebar-host session run --patient P001 --program basic --port /dev/ttyACM0", _session_run)
    p.add_argument("--patient", required=True, metavar="ID")
    p.add_argument("--program", required=True, metavar="NAME")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="serial port or pyserial URL of the device (real time)")
    where.add_argument("--sim", action="store_true",
                       help="start the native simulator in lockstep instead (fast; for trials and tests)")
    p.add_argument("--baud", type=positive_int, default=1_000_000, help="baud rate (default 1000000)")
    p.add_argument("--timeout", type=positive_float, default=0.05, metavar="S",
                   help="seconds to wait for each Ack before retransmitting (default 0.05)")
    p.add_argument("--logs", metavar="DIR", help="directory of the session logs (default: next to a SQLite "
                                                 "database, else the user's data directory)")
    p.add_argument("--design", default="paper", help="design name or file (default paper)")
    p.add_argument("--motor", type=_motor_name, default=None, metavar="NAME", help=MOTOR_HELP)
    p.add_argument("--gravity-ff", action="store_true", help="enable the gravity feed-forward")
    add_duty_limit_args(p)
    p.add_argument("--heartbeat-timeout-ms", type=_heartbeat_ms, default=100, metavar="MS",
                   help="the device switches the motors off this long after the host's last heartbeat "
                        "(default 100; at most 1000, for a host that stalls, e.g. a loaded test machine)")
    p = _sub(g, "list", "list sessions", "fivebar-host session list --patient P001", _session_list)
    p.add_argument("--patient", metavar="ID", help="only this patient's")
    p = _sub(g, "show", "one session with its metrics", "fivebar-host session show 12", _session_show)
    p.add_argument("id", type=positive_int)
    p = _sub(g, "recover", "rebuild an interrupted session's truncated log", "fivebar-host session recover 12",
             _session_recover)
    p.add_argument("id", type=positive_int)

    # -- progress -----------------------------------------------------------------------------
    p = subparsers.add_parser("progress", help="a patient's progress over sessions: plots + HTML/Markdown page",
                              description="ROM, tracking, effort, fingertip force and zeta per session over time.",
                              epilog="Example:\n  fivebar-host progress --patient P001 --out out/progress",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(p)
    p.add_argument("--patient", required=True, metavar="ID")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_progress)

    # -- db -----------------------------------------------------------------------------------
    g = _group(subparsers, "db", "the therapy database: info, upgrade, check")
    _sub(g, "info", "where the database is and its schema revision", "fivebar-host db info", _db_info)
    _sub(g, "upgrade", "migrate the schema to this version's", "fivebar-host db upgrade", _db_upgrade)
    _sub(g, "check", "integrity check (SQLite integrity_check / PostgreSQL amcheck) and the foreign keys",
         "fivebar-host db check", _db_check)


# -- handlers ------------------------------------------------------------------------------------

def _patient_line(p: dict[str, Any]) -> str:
    return (f"{p['pseudonym']}: {p['hand']} {p['finger']}, phalanges "
            f"{'/'.join(f'{v:g}' for v in p['phalanx_mm'])} mm, MCP {p['rom_deg']['mcp'][0]:g}..{p['rom_deg']['mcp'][1]:g}, "
            f"PIP {p['rom_deg']['pip'][0]:g}..{p['rom_deg']['pip'][1]:g} deg"
            + (f", finger {p['finger_k_n_per_mm']:g} N/mm" if p.get("finger_k_n_per_mm") is not None else ""))


def _patient_add(args: argparse.Namespace) -> int:
    from ..therapy.patients import PatientInput, add_patient

    with _open(args) as db:
        row = add_patient(db, PatientInput(args.pseudonym, args.hand, args.finger, args.phalanges,
                                           args.mcp, args.pip, args.notes, args.stiffness_n_per_mm))
        out = row.to_dict()
    emit(out, args.json, lambda r: "added patient " + _patient_line(r))
    return 0


def _patient_list(args: argparse.Namespace) -> int:
    from ..therapy.patients import list_patients

    with _open(args) as db:
        out = {"patients": [p.to_dict() for p in list_patients(db)]}
    emit(out, args.json, lambda r: "\n".join(_patient_line(p) for p in r["patients"]) or "no patients")
    return 0


def _session_line(s: dict[str, Any]) -> str:
    m = [f"{k} {s[k]:.3g}" for k in ("rom_pip_deg", "tracking_rms_mm", "effort_rms_duty", "zeta_rms_deg")
         if s.get(k) is not None]
    return (f"session {s['id']} {s['started_at'][:19]} {s['patient']} {s['program']} {s['status']}"
            + (f" ({', '.join(m)})" if m else "") + (f": {s['error']}" if s.get("error") else ""))


def _patient_show(args: argparse.Namespace) -> int:
    from ..mechanism.design import load_design
    from ..therapy.finger import check_blocks
    from ..therapy.patients import get_patient
    from ..therapy.programs import get_program, program_spec
    from ..therapy.sessions import list_sessions, next_amplitudes

    with _open(args) as db:
        patient = get_patient(db, args.pseudonym)
        out: dict[str, Any] = {"patient": patient.to_dict(),
                               "sessions": [s.to_dict() for s in list_sessions(db, args.pseudonym)]}
        for s in out["sessions"]:
            s["metrics"] = {k: v for k, v in s["metrics"].items() if k not in ("plan", "blocks", "recorder")}
        if args.program:
            design = load_design(args.design)
            prog = get_program(db, args.program)
            spec = program_spec(prog)
            amps = next_amplitudes(db, patient, prog, spec)
            import dataclasses

            blocks = [dataclasses.replace(b, amplitude=a) for b, (a, _) in zip(spec.blocks, amps)]
            motor = _show_motor(patient, blocks, design, args.motor)
            out["check"] = {"program": prog.name, "design": design.name, "motor": motor or "34:1",
                            "blocks": [{**c, "why": w} for c, (_, w)
                                       in zip(check_blocks(patient, blocks, design, motor=motor), amps)]}

    def human(r: dict[str, Any]) -> str:
        lines = [_patient_line(r["patient"])] + ["  " + _session_line(s) for s in r["sessions"]]
        if "check" in r:
            c = r["check"]
            lines.append(f"  program {c['program']} on design {c['design']}, motor {c['motor']} (next session):")
            for b in c["blocks"]:
                lines.append(f"    block {b['block']}: amplitude {b['amplitude']:.3g} ({b['why']}), "
                             f"{b['repetitions']} x {b['cycle_s']:g} s: " +
                             (f"ok (motor {b['motor']} {b['sizing_verdict']}), peak {b['peak_speed_deg_s']:.1f} deg/s, {b['peak_accel_deg_s2']:.1f} deg/s^2, "
                              f"singularity margin {b['min_singularity_margin_deg']:.1f} deg" if b["ok"]
                              else f"REFUSED: {b['reason']}"))
        return "\n".join(lines)

    emit(out, args.json, human)
    return 0


def _show_motor(patient: Any, blocks: list[Any], design: Any, motor: str | None) -> str | None:
    """The motor of ``patient show --motor``: 'auto' is the smallest ratio that passes the sizing of
    every block that plans (None, the default motor, when no block plans or none passes)."""
    if motor != "auto":
        return motor
    from ..therapy.finger import PathRefused, patient_plan
    from ..therapy.runs import choose_motor

    planned = []
    for b in blocks:
        try:
            planned.append((b, patient_plan(patient, b, design)))
        except PathRefused:
            pass
    if not planned:
        return None
    try:
        return choose_motor(patient, [b for b, _ in planned], [p for _, p in planned])
    except PathRefused:
        return None


def _patient_export(args: argparse.Namespace) -> int:
    from ..therapy.patients import export_patient

    with _open(args) as db:
        out = export_patient(db, args.pseudonym, args.out)
    emit(out, args.json, lambda r: f"exported patient {args.pseudonym}: {len(r['sessions'])} sessions, "
                                   f"{len(r['files'])} files -> {r['out_dir']}"
                                   + (f"; {len(r['missing_files'])} log files missing" if r["missing_files"] else ""))
    return 0


def _patient_delete(args: argparse.Namespace) -> int:
    from ..therapy.patients import delete_patient

    if not args.yes:
        raise InputError(f"deleting patient {args.pseudonym!r} removes every session row and log file: "
                         "add --yes (export it first with 'fivebar-host patient export')")
    with _open(args) as db:
        out = delete_patient(db, args.pseudonym)
    emit(out, args.json, lambda r: f"deleted patient {r['pseudonym']}: {r['sessions']} sessions, "
                                   f"{len(r['files_removed'])} files")
    return 0


def _program_add(args: argparse.Namespace) -> int:
    from ..therapy.programs import add_program, program_spec

    with _open(args) as db:
        row = add_program(db, args.file, replace_existing=args.replace)
        out = {**row.to_dict(), **program_spec(row).to_dict()}
    emit(out, args.json, lambda r: f"added program {r['name']}: {len(r['blocks'])} blocks, "
                                   f"{r['duration_s']:.0f} s")
    return 0


def _program_list(args: argparse.Namespace) -> int:
    from ..therapy.programs import list_programs, program_spec

    with _open(args) as db:
        out = {"programs": [{**p.to_dict(), **program_spec(p).to_dict()} for p in list_programs(db)]}
    emit(out, args.json, lambda r: "\n".join(f"{p['name']}: {len(p['blocks'])} blocks, {p['duration_s']:.0f} s"
                                             + (f" - {p['description']}" if p["description"] else "")
                                             for p in r["programs"]) or "no programs")
    return 0


def _program_show(args: argparse.Namespace) -> int:
    from ..therapy.programs import get_program, program_spec

    with _open(args) as db:
        row = get_program(db, args.name)
        out = {**row.to_dict(), **program_spec(row).to_dict()}

    def human(r: dict[str, Any]) -> str:
        lines = [f"program {r['name']}: {r['description']}", f"  {r['duration_s']:.0f} s, sha256 {r['sha256'][:12]}"]
        for i, b in enumerate(r["blocks"], start=1):
            pr = b["progression"]
            lines.append(f"  block {i}: amplitude {b['amplitude']:g} of the ROM, {b['repetitions']} x "
                         f"{b['cycle_s']:g} s, rest {b['rest_s']:g} s; +{pr['step']:.0%} when tracking <= "
                         f"{pr['max_tracking_rms_mm']:g} mm and effort <= {pr['max_effort_rms_duty']:g}, "
                         f"-{pr['back_off']:.0%} after a fault, within [{pr['min_amplitude']:g}, {pr['max_amplitude']:g}]")
        return "\n".join(lines)

    emit(out, args.json, human)
    return 0


def _session_run(args: argparse.Namespace) -> int:
    from ..link.client import Device
    from ..mechanism.design import load_design
    from ..link.config import DeviceConfig
    from ..therapy.runs import plan_session, run_program_session, session_config

    def say(text: str) -> None:
        if not args.json:
            print(text, file=sys.stderr, flush=True)

    if args.motor == "auto" and not args.sim:
        raise InputError("--motor auto picks a gearmotor for the simulator (--sim); a device's is fixed: "
                         "give it with --motor NAME (default 34:1)")
    design = load_design(args.design)
    cfg_kw = {**duty_limit_kwargs(args), "heartbeat_timeout_ms": args.heartbeat_timeout_ms}
    with _open(args) as db:
        # plan (and refuse) before starting a simulator or opening the port
        base = DeviceConfig(gravity_ff=args.gravity_ff, **cfg_kw)
        planned = plan_session(db, args.patient, args.program, design=design, gravity_ff=args.gravity_ff,
                               config=base, motor=args.motor)
        session_config(planned, base)   # its errors now too
        if args.sim:
            from ..build import repo_root
            from ..therapy.runs import simulated_device

            repo_root("fivebar-host session run --sim")
            # the simulated plant is the device the sizing checked: its motor, the patient's finger
            with simulated_device(planned, design) as dev:
                row = run_program_session(db, args.patient, args.program, dev, design=design,
                                          logs_dir=args.logs, gravity_ff=args.gravity_ff, say=say,
                                          planned=planned, config_kwargs=cfg_kw)
        else:
            with Device(args.port, baud=args.baud, timeout_s=args.timeout) as dev:
                row = run_program_session(db, args.patient, args.program, dev, design=design,
                                          logs_dir=args.logs, gravity_ff=args.gravity_ff, say=say,
                                          planned=planned, config_kwargs=cfg_kw)
        out = {**row.to_dict(), "motor": planned.motor}
    out["metrics"] = {k: v for k, v in out["metrics"].items() if k != "recorder"}
    emit(out, args.json, _session_line)
    if out["status"] != "completed":   # stored, with its log; the next session backs off
        print(f"fivebar-host: error: session {out['id']} {out['status']}: {out['error']}", file=sys.stderr)
        return 4
    return 0


def _session_list(args: argparse.Namespace) -> int:
    from ..therapy.sessions import list_sessions

    with _open(args) as db:
        rows = list_sessions(db, args.patient)
        out = {"sessions": [{k: v for k, v in s.to_dict().items() if k != "metrics"} for s in rows]}
    emit(out, args.json, lambda r: "\n".join(_session_line(s) for s in r["sessions"]) or "no sessions")
    return 0


def _session_show(args: argparse.Namespace) -> int:
    from ..therapy.sessions import get_session

    with _open(args) as db:
        out = get_session(db, args.id).to_dict()

    def human(r: dict[str, Any]) -> str:
        lines = [_session_line(r), f"  device {r['device_id']}, log {r['log_path']} (sha256 "
                                   f"{(r['log_sha256'] or '-')[:12]})"]
        if r["recovered_log_path"]:
            lines.append(f"  recovered log {r['recovered_log_path']}")
        for b in r["metrics"].get("blocks", []):
            lines.append(f"  block {b['block']}: amplitude {b['amplitude']:.3g}, "
                         + ("faulted: " + b.get("fault", "") if b.get("faulted") else
                            (f"{b.get('ticks', 0)} ticks, tracking {b.get('tracking_rms_mm') or 0:.3g} mm, "
                             f"effort {b.get('effort_rms_duty') or 0:.3g}" if b.get("ran") else "not run")))
        return "\n".join(lines)

    emit(out, args.json, human)
    return 0


def _session_recover(args: argparse.Namespace) -> int:
    from ..therapy.runs import recover_session_log

    with _open(args) as db:
        out = recover_session_log(db, args.id)
    emit(out, args.json, lambda r: f"session {r['session']}: recovered log {r['out']}")
    return 0


def _progress(args: argparse.Namespace) -> int:
    from ..therapy.progress import write_progress

    with _open(args) as db:
        out = write_progress(db, args.patient, args.out)
    emit(out, args.json, lambda r: f"progress of {r['patient']}: {r['sessions']} sessions -> {r['html']}, "
                                   f"{r['markdown']}, {r['svg']}")
    return 0


def _db_info(args: argparse.Namespace) -> int:
    from ..therapy.db import HEAD, Database, resolve_url

    with Database(resolve_url(args.db)) as db:
        out = {"url": db.display_url, "backend": db.backend, "revision": db.revision(), "head": HEAD}
    emit(out, args.json, lambda r: f"{r['url']}: schema revision {r['revision'] or 'none (empty)'} "
                                   f"(this version: {r['head']})")
    return 0


def _db_upgrade(args: argparse.Namespace) -> int:
    from ..therapy.db import Database, resolve_url

    with Database(resolve_url(args.db)) as db:
        before = db.revision()
        after = db.upgrade()
        out = {"url": db.display_url, "from": before, "to": after}
    emit(out, args.json, lambda r: f"{r['url']}: schema {r['from'] or 'empty'} -> {r['to']}")
    return 0


def _db_check(args: argparse.Namespace) -> int:
    with _open(args) as db:
        out = db.integrity_check()
    emit(out, args.json, lambda r: f"{r['url']}: integrity {'ok' if r['ok'] else 'FAILED'}")
    return 0 if out["ok"] else 5
