"""A patient's progress over sessions: range of motion, tracking, effort, fingertip force, zeta.

:func:`progress_data` reads the per-session summary columns (one query, no log is opened, so
it stays fast with thousands of sessions); :func:`write_progress` draws them over time
(``progress.svg``, :func:`plot_svg`) and writes ``progress.md`` and ``progress.html`` (the same
table and figure) and ``progress.json``.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import math
from pathlib import Path
from typing import Any

from sqlalchemy import select

from ..errors import InputError
from .db import Database
from .models import Patient, Program, TherapySession
from .owner import reconcile_interrupted

__all__ = ["SERIES", "STATUS_COLORS", "progress_data", "plot_svg", "nice_ticks", "write_progress"]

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

# the plot's layout, SVG user units (px)
_W, _PANEL_H, _TOP, _BOTTOM, _LEFT, _RIGHT, _GAP = 800.0, 150.0, 62.0, 40.0, 64.0, 16.0, 26.0


def nice_ticks(lo: float, hi: float, target: int = 5) -> list[float]:
    """Round tick values (1, 2 or 5 x 10^k apart) covering [lo, hi], about ``target`` of them."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return [0.0, 1.0]
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        lo, hi = lo - 0.5 * max(abs(lo), 1.0) * 0.1, hi + 0.5 * max(abs(hi), 1.0) * 0.1
    raw = (hi - lo) / max(1, target - 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 5.0, 10.0) if m * mag >= raw)
    first = math.floor(lo / step + 1e-9) * step
    last = math.ceil(hi / step - 1e-9) * step
    n = int(round((last - first) / step))
    return [round(first + k * step, 12) for k in range(n + 1)]


def _num(v: float) -> str:
    return f"{v:.4g}"


def plot_svg(sessions: list[dict[str, Any]], pseudonym: str) -> str:
    """The progress plots as one SVG document: a panel per metric of :data:`SERIES` against days
    since the first session, a grey line through the measured sessions and a marker per session
    coloured by its status (:data:`STATUS_COLORS`).

    Written directly (no plotting library): with a thousand sessions the command's time went to
    importing and laying out matplotlib (about 1.2 of its 2 s).  Each panel is a ``<g
    class="panel" data-key=COLUMN>``; its markers are one ``<path class="points"
    data-status=STATUS>`` per status, a ``M x y h0`` move per session."""
    import numpy as np

    e = html.escape
    n_p = len(SERIES)
    height = _TOP + n_p * _PANEL_H + (n_p - 1) * _GAP + _BOTTOM
    x0, x1 = _LEFT, _W - _RIGHT
    t0 = sessions[0]["started_at"] if sessions else None
    days = np.array([(r["started_at"] - t0).total_seconds() / 86400.0 for r in sessions], dtype=float)
    status = np.array([r["status"] for r in sessions], dtype=object)
    xt = nice_ticks(0.0, float(days.max()) if days.size else 1.0, 8)
    xlo, xhi = xt[0], xt[-1]
    X = x0 + (days - xlo) / (xhi - xlo) * (x1 - x0)
    out = [f"<svg xmlns='http://www.w3.org/2000/svg' width='{_W:g}' height='{height:g}' "
           f"viewBox='0 0 {_W:g} {height:g}' font-family='sans-serif' font-size='10'>",
           f"<rect width='{_W:g}' height='{height:g}' fill='white'/>",
           f"<text x='{_W / 2:g}' y='16' text-anchor='middle' font-size='13'>patient {e(pseudonym)}: "
           f"{len(sessions)} sessions</text>"]
    lx = x0
    for st, c in STATUS_COLORS.items():     # the legend
        out.append(f"<path d='M{lx + 4:g} 32h0' stroke='{c}' stroke-width='6' stroke-linecap='round'/>"
                   f"<text x='{lx + 12:g}' y='35'>{st}</text>")
        lx += 90.0
    for i, (key, (title, unit)) in enumerate(SERIES.items()):
        top = _TOP + i * (_PANEL_H + _GAP)
        bot = top + _PANEL_H
        v = np.array([np.nan if r[key] is None else r[key] for r in sessions], dtype=float)
        have = np.isfinite(v)
        out.append(f"<g class='panel' data-key='{key}'>")
        out.append(f"<text x='{x0:g}' y='{top - 5:g}' font-size='11'>{e(title)} [{e(unit)}]</text>")
        out.append(f"<rect x='{x0:g}' y='{top:g}' width='{x1 - x0:g}' height='{_PANEL_H:g}' fill='none' "
                   "stroke='#888'/>")
        grid = []
        for t in xt:
            xx = x0 + (t - xlo) / (xhi - xlo) * (x1 - x0)
            grid.append(f"M{xx:.1f} {top:g}V{bot:g}")
            if i == n_p - 1:
                out.append(f"<text x='{xx:.1f}' y='{bot + 13:g}' text-anchor='middle'>{_num(t)}</text>")
        if np.any(have):
            yt = nice_ticks(float(np.min(v[have])), float(np.max(v[have])), 5)
            ylo, yhi = yt[0], yt[-1]
            Y = bot - (v - ylo) / (yhi - ylo) * _PANEL_H
            for t in yt:
                yy = bot - (t - ylo) / (yhi - ylo) * _PANEL_H
                grid.append(f"M{x0:g} {yy:.1f}H{x1:g}")
                out.append(f"<text x='{x0 - 4:g}' y='{yy + 3:.1f}' text-anchor='end'>{_num(t)}</text>")
            out.append(f"<path d='{''.join(grid)}' stroke='#ddd' stroke-width='0.5' fill='none'/>")
            pts = [f"{a:.1f} {b:.2f}" for a, b in zip(X[have], Y[have])]
            out.append(f"<path class='line' d='M{'L'.join(pts)}' stroke='#bbb' stroke-width='0.8' fill='none'/>")
            for st, c in STATUS_COLORS.items():
                sel = have & (status == st)
                if np.any(sel):
                    d = "".join(f"M{a:.1f} {b:.2f}h0" for a, b in zip(X[sel], Y[sel]))
                    out.append(f"<path class='points' data-status='{st}' d='{d}' stroke='{c}' "
                               "stroke-width='3' stroke-linecap='round'/>")
        else:
            out.append(f"<path d='{''.join(grid)}' stroke='#ddd' stroke-width='0.5' fill='none'/>")
            out.append(f"<text x='{(x0 + x1) / 2:g}' y='{(top + bot) / 2:g}' text-anchor='middle' "
                       "fill='#888'>not measured</text>")
        out.append("</g>")
    out.append(f"<text x='{(x0 + x1) / 2:g}' y='{height - 8:g}' text-anchor='middle'>days since the first "
               f"session{f' ({t0:%Y-%m-%d %H:%M} UTC)' if t0 else ''}</text>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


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
    svg.write_text(plot_svg(sessions, pseudonym))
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
