"""A patient's progress over sessions: range of motion, tracking, effort, fingertip force, zeta.

:func:`progress_data` reads the per-session summary columns (one query, no log is opened, so
it stays fast with thousands of sessions); :func:`write_progress` draws them over time
(``progress.svg``, :func:`progress_figure`) and writes ``progress.md`` and ``progress.html`` (the same
table and figure) and ``progress.json``.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import select

from ..errors import InputError
from .db import Database
from .models import Patient, Program, TherapySession
from .owner import reconcile_interrupted

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["SERIES", "STATUS_COLORS", "progress_data", "progress_figure", "write_progress"]

#: column -> (panel title, unit)
SERIES = {
    "rom_mcp_deg": ("range of motion, MCP", "deg"),
    "rom_pip_deg": ("range of motion, PIP", "deg"),
    "tracking_rms_mm": ("path tracking error, RMS", "mm"),
    "effort_rms_duty": ("effort (motor duty, RMS)", "of supply"),
    "force_mean_n": ("fingertip force, mean", "N"),
    "zeta_rms_deg": ("zeta error (IMU vs theory), RMS", "deg"),
}


def progress_data(db: Database, pseudonym: str) -> dict[str, Any]:
    """Every session of the patient, oldest first: id, start time, program, status, amplitude
    scale and the summary metrics (None where not measured)."""
    reconcile_interrupted(db)
    with db.read() as s:
        patient = s.scalars(select(Patient).where(Patient.pseudonym == pseudonym)).one_or_none()
        if patient is None:
            raise InputError(f"no patient {pseudonym!r} (fivebar-host patient list)")
        cols = [TherapySession.id, TherapySession.started_at, Program.name, TherapySession.status,
                TherapySession.amplitude_scale] + [getattr(TherapySession, c) for c in SERIES]
        rows = s.execute(select(*cols).join(Program, Program.id == TherapySession.program_id)
                         .where(TherapySession.patient_id == patient.id)
                         .order_by(TherapySession.started_at, TherapySession.id)).all()
        info = patient.to_dict()
    keys = ["id", "started_at", "program", "status", "amplitude_scale", *SERIES]
    return {"patient": info, "sessions": [dict(zip(keys, r)) for r in rows]}


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if math.isfinite(v) else "-"
    if isinstance(v, _dt.datetime):
        return v.strftime("%Y-%m-%d %H:%M")
    return str(v)


#: Marker colour of each session status on the plots.
STATUS_COLORS = {"completed": "#2ca02c", "faulted": "#d62728", "interrupted": "#ff7f0e", "running": "#1f77b4"}


def progress_figure(sessions: list[dict[str, Any]], pseudonym: str) -> "Figure":
    """The progress plots: a panel per metric of :data:`SERIES` against days since the first
    session, a grey line through the sessions that measured it and a marker per session coloured
    by its status (:data:`STATUS_COLORS`; each status one line labelled with it).

    A bare :class:`matplotlib.figure.Figure` (no pyplot, no GUI backend): with a thousand
    sessions most of the command's time is matplotlib's import and drawing, and pyplot's
    backend machinery would add to it."""
    import numpy as np
    from matplotlib.figure import Figure

    t0 = sessions[0]["started_at"] if sessions else None
    days = np.array([(r["started_at"] - t0).total_seconds() / 86400.0 for r in sessions], dtype=float)
    status = np.array([r["status"] for r in sessions], dtype=object)
    fig = Figure(figsize=(8.0, 1.55 * len(SERIES) + 0.9), dpi=100)
    axes = fig.subplots(len(SERIES), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (key, (title, unit)) in zip(axes, SERIES.items()):
        v = np.array([np.nan if r[key] is None else r[key] for r in sessions], dtype=float)
        have = np.isfinite(v)
        ax.set_title(f"{title} [{unit}]", loc="left", fontsize=9)
        ax.grid(True, lw=0.4, color="#dddddd")
        ax.tick_params(labelsize=8)
        ax.set_gid(key)
        if not np.any(have):
            ax.text(0.5, 0.5, "not measured", transform=ax.transAxes, ha="center", va="center", color="#888888")
            continue
        ax.plot(days[have], v[have], "-", color="#bbbbbb", lw=0.8, zorder=1)
        for st, c in STATUS_COLORS.items():
            sel = have & (status == st)
            if np.any(sel):
                ax.plot(days[sel], v[sel], "o", ls="none", ms=3, color=c, label=st, zorder=2)
    if days.size == 0:
        axes[-1].set_xlim(0.0, 1.0)
    handles = {h.get_label(): h for ax in axes for h in ax.get_lines() if h.get_label() in STATUS_COLORS}
    if handles:
        fig.legend([handles[k] for k in STATUS_COLORS if k in handles], [k for k in STATUS_COLORS if k in handles],
                   loc="upper right", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(f"patient {pseudonym}: {len(sessions)} sessions", x=0.02, ha="left", fontsize=11)
    axes[-1].set_xlabel("days since the first session" + (f" ({t0:%Y-%m-%d %H:%M} UTC)" if t0 else ""), fontsize=9)
    fig.subplots_adjust(left=0.09, right=0.98, top=1.0 - 0.75 / fig.get_figheight(),
                        bottom=0.5 / fig.get_figheight(), hspace=0.45)
    return fig


def write_progress(db: Database, pseudonym: str, out_dir: str | Path) -> dict[str, Any]:
    """Write ``progress.svg``, ``progress.md``, ``progress.html`` and ``progress.json`` of the
    patient to ``out_dir``; returns the paths and the session count."""
    data = progress_data(db, pseudonym)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output directory {out}: {exc.strerror or exc}") from None
    sessions = data["sessions"]
    svg = out / "progress.svg"
    progress_figure(sessions, pseudonym).savefig(svg, format="svg")
    head = ["session", "start (UTC)", "program", "status", "amplitude x"] + \
        [f"{t} [{u}]" for t, u in SERIES.values()]
    rows = [[str(r["id"]), _fmt(r["started_at"]), r["program"], r["status"], _fmt(r["amplitude_scale"])] +
            [_fmt(r[k]) for k in SERIES] for r in sessions]
    p = data["patient"]
    counts = {st: sum(1 for r in sessions if r["status"] == st)
              for st in ("completed", "faulted", "interrupted", "running")}
    summary = (f"{len(sessions)} sessions ({', '.join(f'{n} {k}' for k, n in counts.items() if n)}); "
               f"{p['hand']} {p['finger']} finger, phalanges {', '.join(f'{v:g}' for v in p['phalanx_mm'])} mm, "
               f"ROM MCP {p['rom_deg']['mcp'][0]:g}..{p['rom_deg']['mcp'][1]:g} deg, "
               f"PIP {p['rom_deg']['pip'][0]:g}..{p['rom_deg']['pip'][1]:g} deg")
    md = [f"# Progress of patient {pseudonym}", "", summary, "", f"![progress]({svg.name})", "",
          "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    (out / "progress.md").write_text("\n".join(md) + "\n")
    e = html.escape
    page = ["<!doctype html>", "<html><head><meta charset='utf-8'>",
            f"<title>Progress of patient {e(pseudonym)}</title>",
            "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;font-size:12px}"
            "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}</style></head><body>",
            f"<h1>Progress of patient {e(pseudonym)}</h1>", f"<p>{e(summary)}</p>",
            f"<img src='{e(svg.name)}' alt='progress plots'>",
            "<table><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    page += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows]
    page += ["</tbody></table></body></html>"]
    (out / "progress.html").write_text("\n".join(page) + "\n")
    (out / "progress.json").write_text(json.dumps(
        {"patient": p, "sessions": [{**r, "started_at": r["started_at"].isoformat()} for r in sessions]},
        indent=1, allow_nan=False, default=lambda v: None) + "\n")
    return {"patient": pseudonym, "sessions": len(sessions), "counts": counts,
            "svg": str(svg), "markdown": str(out / "progress.md"), "html": str(out / "progress.html"),
            "json": str(out / "progress.json")}
