"""The console's numbers in a real browser (Debian's chromium under Playwright) on the simulator.

* first page load: ``page.goto`` until the page shows its role (the WebSocket's first status),
  and the browser's own navigation timing (loadEventEnd), over ``--loads`` fresh browser contexts;
  target <= 1 s;
* live view: the page's count of live frames received, sampled every second through a session
  of ``--minutes`` minutes of motion (one block of 4 s cycles), its WebSocket opens and closes
  and the gaps in the frames' sequence numbers; target >= 20 Hz in every second, no close;
* STOP: click -> the device's state change (the control thread's time of the first FAULT frame),
  once while RUNNING at the end of the session and ``--stops`` times more while DISARMED (each
  cleared after); target <= 100 ms.  The click's time is the page's click event (the page sends
  it with the command); Playwright's own call -> FAULT is reported too;
* the Heartbeats: the intervals between them through the session (p50, p99, max) and the
  device's faults (a HEARTBEAT fault ends the session early);
* the machine: the 1-minute load average sampled every second of the session (mean, max).

    python3 bench/bench_console.py [--minutes 10] [--stops 20] [--loads 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import _paths  # noqa: F401

PROGRAM = """name = "bench-live"
description = "one long block for the live-view benchmark"
[[block]]
amplitude = 0.2
cycle_s = 4.0
repetitions = {reps}
"""


SERVER = None


def _wait_text(page, selector: str, text: str, timeout_ms: int = 30000) -> None:
    from support.console import page_shows

    if not page_shows(page, selector, text, timeout_ms):
        raise SystemExit(f"bench_console: {selector} never showed {text!r}; the page says: "
                         f"{page.text_content('#msg')!r}; faults: {page.text_content('#fault-list')!r}; console: "
                         f"{SERVER.controller.status if SERVER else None}")


def _fault_after(controller, t0_ns: int, timeout_s: float = 5.0) -> int:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for t_ns, s in list(controller.state_log):
            if s == "FAULT" and t_ns >= t0_ns:
                return t_ns
        time.sleep(0.001)
    raise RuntimeError("no FAULT after STOP")


def _stop_once(page, server) -> tuple[float, float, float, float]:
    """(the page's click event -> FAULT, the console's receipt -> FAULT, Playwright's click call
    -> FAULT, the console's receipt -> the EStop frame written), ms.  The page stamps its click
    (performance.timeOrigin + event.timeStamp, epoch)."""
    t0 = time.time_ns()
    page.click("#stop")
    t_fault = _fault_after(server.controller, t0)
    t_recv, _, _, clicked_ms = max(r for r in server.hub.received if r[1] == "estop")
    sent = [t for t in server.controller.estop_sent_ns if t >= t_recv]
    ms = t_fault / 1e6 - clicked_ms
    page.wait_for_selector("#faults:not([hidden]) li[data-name=ESTOP]")
    page.click("#clear-fault")
    page.wait_for_selector("#faults", state="hidden")
    return ms, (t_fault - t_recv) / 1e6, (t_fault - t0) / 1e6, ((sent[0] - t_recv) / 1e6 if sent else -1.0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0, help="minutes of motion of the live-view session")
    ap.add_argument("--stops", type=int, default=20, help="STOP clicks measured while DISARMED")
    ap.add_argument("--loads", type=int, default=5, help="first page loads measured")
    ap.add_argument("--heartbeat-timeout-ms", type=int, default=None,
                    help="the device's (default: the console's, fivebar-host console --heartbeat-timeout)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    import os

    load_1min = os.getloadavg()[0]
    if args.heartbeat_timeout_ms is None:
        from fivebar_host.console.controller import CONSOLE_HEARTBEAT_TIMEOUT_MS

        args.heartbeat_timeout_ms = CONSOLE_HEARTBEAT_TIMEOUT_MS
    if args.minutes <= 0 or args.stops < 0 or args.loads < 1:
        print("bench_console: --minutes must be positive, --stops >= 0, --loads >= 1", file=sys.stderr)
        return 2

    from playwright.sync_api import sync_playwright

    from fivebar_host.therapy.programs import add_program
    from support.console import ConsoleServer, launch_chromium

    import gc

    gc_pauses: dict[int, list[float]] = {0: [], 1: [], 2: []}
    gc_t0 = [0.0]

    def gc_timer(phase: str, info: dict) -> None:   # every collection's pause, by generation
        if phase == "start":
            gc_t0[0] = time.perf_counter()
        else:
            gc_pauses[info["generation"]].append((time.perf_counter() - gc_t0[0]) * 1e3)
    gc.callbacks.append(gc_timer)
    tmp = Path(tempfile.mkdtemp(prefix="bench-console-"))
    global SERVER
    server = SERVER = ConsoleServer(tmp, heartbeat_timeout_ms=args.heartbeat_timeout_ms)
    reps = max(1, int(round(args.minutes * 60 / 4.0)))
    add_program(server.db, "bench-live.toml", text=PROGRAM.format(reps=reps))
    out: dict = {"minutes": args.minutes, "heartbeat_timeout_ms": args.heartbeat_timeout_ms,
                 "load_average_1min_at_start": load_1min, "cpus": os.cpu_count()}
    say = (lambda m: None) if args.json else (lambda m: print(m, flush=True))
    try:
        with sync_playwright() as p:
            browser = launch_chromium(p)
            # -- first page load -------------------------------------------------------------
            loads = []
            for _ in range(args.loads):
                ctx = browser.new_context()
                pg = ctx.new_page()
                t0 = time.monotonic()
                pg.goto(server.url)
                _wait_text(pg, "#role", "controls the device")
                ready_s = time.monotonic() - t0
                nav = pg.evaluate("() => performance.getEntriesByType('navigation')[0].loadEventEnd")
                loads.append({"ready_s": ready_s, "load_event_s": nav / 1000.0})
                ctx.close()
            out["page_load"] = {"runs": loads, "max_ready_s": max(r["ready_s"] for r in loads),
                                "median_ready_s": statistics.median(r["ready_s"] for r in loads),
                                "max_load_event_s": max(r["load_event_s"] for r in loads), "target_s": 1.0}
            say(f"first page load: ready in {out['page_load']['median_ready_s'] * 1e3:.0f} ms median, "
                f"{out['page_load']['max_ready_s'] * 1e3:.0f} ms max ({args.loads} loads)")

            # -- a session: connect, home, patient, program, run ------------------------------
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(server.url)
            _wait_text(page, "#role", "this page controls the device")
            page.check("#src-sim")
            page.click("#connect")
            _wait_text(page, "#d-board", "NATIVE_SIM", 90000)
            page.click("nav a[data-view=home]")
            page.click("#home")
            _wait_text(page, "#h-homed", "yes", 120000)
            page.click("nav a[data-view=patient]")
            page.click("#new-patient summary")
            page.fill("#np-id", "BENCH-1")
            page.click("#np-add")
            page.wait_for_selector("#patient-select option[value='BENCH-1']")
            page.select_option("#patient-select", "BENCH-1")
            page.wait_for_selector("#program-select option[value='bench-live']")
            page.select_option("#program-select", "bench-live")
            page.click("nav a[data-view=run]")
            page.click("#start")
            _wait_text(page, "#p-state", "RUNNING", 60000)
            say(f"running {reps} cycles of 4 s ({args.minutes:g} min)")
            c0 = page.evaluate("() => ({...window.fivebarConsole})")
            server.controller.dev.reset_heartbeat_gaps()
            loadavg: list[float] = []
            per_s, t_last, f_last = [], time.monotonic(), c0["frames"]
            end = t_last + args.minutes * 60.0 - 2.0
            while time.monotonic() < end:
                time.sleep(1.0)
                c = page.evaluate("() => ({...window.fivebarConsole})")
                now = time.monotonic()
                per_s.append((c["frames"] - f_last) / (now - t_last))
                t_last, f_last = now, c["frames"]
                loadavg.append(os.getloadavg()[0])
                if not args.json and len(per_s) % 60 == 0:
                    say(f"  {len(per_s) // 60} min: {per_s[-1]:.1f} Hz, load average {loadavg[-1]:.1f}")
                run = server.controller.run   # (HOLD between two repetitions is part of it)
                if run is None or not run.active or server.controller.status["state"] in ("FAULT", "DISARMED"):
                    break
            c1 = page.evaluate("() => ({...window.fivebarConsole})")
            state = server.controller.status["state"]
            out["live"] = {"seconds": len(per_s), "min_hz": min(per_s), "mean_hz": statistics.fmean(per_s),
                           "frames": c1["frames"] - c0["frames"], "rendered": c1["rendered"] - c0["rendered"],
                           "ws_opens": c1["opens"] - c0["opens"], "ws_closes": c1["closes"] - c0["closes"],
                           "seq_gaps": c1["seqGaps"] - c0["seqGaps"], "state_at_end": state,
                           "target_hz": 20.0}
            say(f"live view: {out['live']['min_hz']:.1f} Hz min, {out['live']['mean_hz']:.1f} Hz mean over "
                f"{len(per_s)} s; WebSocket closes {out['live']['ws_closes']}, sequence gaps "
                f"{out['live']['seq_gaps']}; device {state}")

            out["live"]["faults"] = [f["name"] for f in server.controller.status["faults"]]
            out["live"]["heartbeat_faults"] = int("HEARTBEAT" in out["live"]["faults"])
            out["heartbeat_gaps"] = server.controller.dev.heartbeat_gaps()
            out["heartbeats_withheld"] = server.controller.dev.stats.heartbeats_withheld
            out["gc_pauses_ms"] = {f"gen{g}": {"count": len(v), "max": round(max(v, default=0.0), 2)}
                                   for g, v in gc_pauses.items()}
            out["gc_frozen_objects"] = gc.get_freeze_count()
            out["load_average_1min"] = {"mean": round(statistics.fmean(loadavg), 2) if loadavg else None,
                                        "max": round(max(loadavg), 2) if loadavg else None}
            g = out["heartbeat_gaps"]
            say(f"heartbeats: {g['count']} intervals, p50 {g['p50_ms']} ms, p99 {g['p99_ms']} ms, max "
                f"{g['max_ms']} ms; load average {out['load_average_1min']['mean']} mean, "
                f"{out['load_average_1min']['max']} max; the longest garbage collection "
                f"{out['gc_pauses_ms']['gen2']['max']} ms ({out['gc_pauses_ms']['gen2']['count']} full ones)")
            if out["live"]["faults"]:
                say(f"the device faulted during the session: {', '.join(out['live']['faults'])}")
                page.click("#clear-fault")
                page.wait_for_selector("#faults", state="hidden")
            # -- STOP -------------------------------------------------------------------------
            stops = []
            for i in range(args.stops + (state == "RUNNING")):
                st = "RUNNING" if i == 0 and state == "RUNNING" else "DISARMED"
                total, console, call, written = _stop_once(page, server)
                stops.append({"state": st, "ms": total, "console_ms": console, "playwright_call_ms": call,
                              "receipt_to_written_ms": written})
            ms = [s["ms"] for s in stops]
            cms = [s["console_ms"] for s in stops]
            out["stop"] = {"runs": stops, "max_ms": max(ms) if ms else None,
                           "median_ms": statistics.median(ms) if ms else None,
                           "console_max_ms": max(cms) if cms else None,
                           "console_median_ms": statistics.median(cms) if cms else None,
                           "written_max_ms": max((s["receipt_to_written_ms"] for s in stops), default=None),
                           "target_ms": 100.0}
            if ms:
                say(f"STOP click -> FAULT: {out['stop']['median_ms']:.1f} ms median, {out['stop']['max_ms']:.1f} ms max; "
                    f"of which the console's receipt -> FAULT {out['stop']['console_median_ms']:.1f} ms median, "
                    f"{out['stop']['console_max_ms']:.1f} ms max ({len(ms)} clicks"
                    + (", the first while RUNNING)" if stops[0]["state"] == "RUNNING" else ")"))
            browser.close()
    finally:
        server.close()
    out["met"] = bool(out["page_load"]["max_ready_s"] <= 1.0 and out["live"]["min_hz"] >= 20.0
                      and out["live"]["ws_closes"] == 0 and not out["live"]["faults"]
                      and out["live"]["seq_gaps"] == 0
                      and (out["stop"]["max_ms"] or 0.0) <= 100.0)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"targets (load <= 1 s, live >= 20 Hz without a close, STOP <= 100 ms): "
              f"{'met' if out['met'] else 'MISSED'} (load average {load_1min:.1f} on {os.cpu_count()} CPUs at the start)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
