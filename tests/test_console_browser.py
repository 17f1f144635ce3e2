"""The console in a real browser (Debian's chromium under Playwright) on the real-time simulator.

The whole session as a therapist runs it (connect, home or zero, pick a patient and a program,
run a short block, pause and resume, STOP, see the fault named, clear it, the session list, its
report, the progress plots), a dropped page that stops the motion, and a second browser that
cannot command the device.  Screenshots of every page go to the directory the test prints
(tests/support/console.py: screenshot_dir).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from fivebar_host.console import CONSOLE_HEARTBEAT_TIMEOUT_MS
from support.console import ConsoleServer, launch_chromium, page_shows, screenshot_dir

pytestmark = pytest.mark.slow

#: The device's heartbeat timeout in these tests: the console's own default (its Heartbeats come
#: from a thread of their own; docs/console.md has the intervals measured under load).  A lost
#: page must stop the motion within it, and STOP act within it; the console's own share of each is
#: printed (bench/bench_console.py measures STOP against 100 ms).
HEARTBEAT_TIMEOUT_MS = CONSOLE_HEARTBEAT_TIMEOUT_MS
#: A controlling page silent this long while the motors are on is taken as lost (the console's
#: default is 0.5 s; chromium's screenshots under this load stall the page for a few hundred ms).
CLIENT_TIMEOUT_S = 1.0


#: The program the tests run: one short block (3 x 3 s at 0.2 of the patient's range of motion;
#: three, so that a pause asked late in the first repetition still falls before the last).
SHORT_PROGRAM = """name = "short-check"
description = "one short block to check the device"
[[block]]
amplitude = 0.2
cycle_s = 3.0
repetitions = 3
"""


@pytest.fixture
def server(sim_exe, tmp_path):
    from fivebar_host.therapy.programs import add_program

    srv = ConsoleServer(tmp_path, sim_executable=sim_exe, heartbeat_timeout_ms=HEARTBEAT_TIMEOUT_MS,
                        client_timeout_s=CLIENT_TIMEOUT_S)
    add_program(srv.db, "short-check.toml", text=SHORT_PROGRAM)
    yield srv
    srv.close()


@pytest.fixture
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch_chromium(p)
        yield b
        b.close()


def _state_time_ns(controller, state: str, after_ns: int, timeout_s: float = 5.0) -> int:
    """Host time (ns) of the first change to ``state`` after ``after_ns`` (the control thread's log)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for t_ns, s in list(controller.state_log):
            if s == state and t_ns >= after_ns:
                return t_ns
        time.sleep(0.002)
    raise AssertionError(f"the device never reached {state}; states: {list(controller.state_log)[-8:]}, "
                         f"faults {[f['name'] for f in controller.status['faults']]}, "
                         f"session {(controller.status['session'] or {}).get('detail')}")


def _stopped_hold_ns(controller, after_ns: int, timeout_s: float = 10.0) -> int:
    """Host time (ns) of the HOLD after ``after_ns`` that the motion never left again (the device
    also holds for a moment between two repetitions), once the session has finished."""
    end = time.monotonic() + timeout_s
    while controller.run is not None and controller.run.active and time.monotonic() < end:
        time.sleep(0.01)
    log = [(t, s) for t, s in list(controller.state_log) if t >= after_ns]
    for i, (t, s) in enumerate(log):
        if s == "HOLD" and all(s2 != "RUNNING" for _, s2 in log[i + 1:]):
            return t
    raise AssertionError(f"the motion did not stop in HOLD after the drop; states {log}")


def _wait_text(page, selector: str, text: str, timeout_ms: int = 20000) -> None:
    if not page_shows(page, selector, text, timeout_ms):
        raise AssertionError(f"{selector} never showed {text!r} within {timeout_ms} ms; the page says "
                             f"{page.text_content('#msg')!r}, faults {page.text_content('#fault-list')!r}")


def _goto_view(page, view: str) -> None:
    page.click(f"nav a[data-view={view}]")
    page.wait_for_selector(f"#view-{view}:not([hidden])")


def _connect_and_zero(page, server) -> None:
    page.check("#src-sim")
    page.click("#connect")
    _wait_text(page, "#d-board", "NATIVE_SIM", 60000)
    _goto_view(page, "home")
    page.click("#zero")
    _wait_text(page, "#h-zeroed", "yes")


def _pick(page, patient: str, program: str) -> None:
    _goto_view(page, "patient")
    page.click("#new-patient summary")
    page.fill("#np-id", patient)
    page.select_option("#np-hand", "left")
    page.click("#np-add")
    page.wait_for_selector(f"#patient-select option[value='{patient}']")
    page.select_option("#patient-select", patient)
    page.wait_for_selector(f"#program-select option[value='{program}']")
    page.select_option("#program-select", program)


def test_a_whole_session_in_the_browser(server, browser):
    shots = screenshot_dir("session")
    print(f"\nconsole screenshots: {shots}")
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(server.url)
    _wait_text(page, "#role", "this page controls the device")
    page.screenshot(path=str(shots / "01-connect.png"))

    # connect: the simulator, its identity, firmware and schema hash
    page.check("#src-sim")
    page.click("#connect")
    _wait_text(page, "#d-board", "NATIVE_SIM", 60000)
    info = server.controller.status["device"]
    assert page.text_content("#d-fw") == info["fw_version"]
    assert page.text_content("#d-schema") == page.text_content("#d-hschema") == info["schema_hash"]
    page.screenshot(path=str(shots / "02-connected.png"))

    # home against the stops: the device then holds the start pose
    _goto_view(page, "home")
    assert page.text_content("#h-zeroed") == "no"
    page.click("#home")
    _wait_text(page, "#h-homed", "yes", 90000)
    assert page.text_content("#h-zeroed") == "yes"
    assert server.controller.status["state"] == "HOLD"
    page.screenshot(path=str(shots / "03-home.png"))

    # a new patient and a program
    _pick(page, "P-017", "short-check")
    page.screenshot(path=str(shots / "04-patient-program.png"))

    # run the short block: live view, progress
    _goto_view(page, "run")
    assert page.text_content("#r-patient") == "P-017"
    page.click("#start")
    _wait_text(page, "#p-phase", "running", 30000)
    _wait_text(page, "#p-state", "RUNNING")
    time.sleep(2.2)   # > 1 s: the page's rate counter has a full second
    rate = page.evaluate("window.fivebarConsole.rateHz")
    assert rate >= 20.0, f"live view at {rate:.1f} Hz"
    assert page.text_content("#p-rep") in ("1 of 3", "2 of 3")
    left_s = [int(x) for x in page.text_content("#p-left").split(":")]
    assert 0 < left_s[0] * 60 + left_s[1] < 9, (page.text_content("#p-left"), server.controller.status["session"], server.controller.status["state"])
    page.screenshot(path=str(shots / "05-run-live.png"))

    # pause: a controlled stop and hold at the end of the repetition; resume
    page.click("#pause")
    _wait_text(page, "#p-phase", "paused", 10000)
    assert server.controller.dev.state == 3    # HOLD: holding position, motors on
    page.screenshot(path=str(shots / "06-paused.png"))
    rep_paused = page.text_content("#p-rep")      # the next repetition, held before it
    page.click("#resume")
    _wait_text(page, "#p-phase", "running")
    assert rep_paused in ("2 of 3", "3 of 3")

    # STOP: the device stops within the bound, the fault is named with what to do next
    time.sleep(0.5)
    t_click = time.time_ns()
    page.click("#stop")
    t_fault = _state_time_ns(server.controller, "FAULT", t_click)
    t_recv, _, _, clicked_ms = next(r for r in server.hub.received if r[1] == "estop")
    click_ms = (t_fault / 1e6 - clicked_ms)
    console_ms = (t_fault - t_recv) / 1e6
    print(f"STOP click (the page's event) -> FAULT: {click_ms:.1f} ms, of which the console's receipt -> FAULT "
          f"{console_ms:.1f} ms; Playwright's click call -> FAULT {(t_fault - t_click) / 1e6:.1f} ms")
    # within the device's heartbeat timeout here (the machine's load stretches every share of it);
    # bench/bench_console.py measures the path against its 100 ms target
    assert 0 < console_ms <= click_ms <= HEARTBEAT_TIMEOUT_MS, f"STOP click -> FAULT took {click_ms:.1f} ms"
    page.wait_for_selector("#faults:not([hidden]) li[data-name=ESTOP]")
    assert "Clear fault" in page.text_content("#faults li[data-name=ESTOP]")
    _wait_text(page, "#p-phase", "finished: fault")
    page.screenshot(path=str(shots / "07-stop-fault.png"))
    page.click("#clear-fault")
    page.wait_for_selector("#faults", state="hidden")
    _wait_text(page, "#p-state", "DISARMED")

    # the session list, the report, the progress plots
    _goto_view(page, "sessions")
    page.wait_for_selector("#session-table tbody tr")
    row = page.text_content("#session-table tbody tr")
    assert "P-017" in row and "short-check" in row and "faulted" in row and "ESTOP" in row
    page.screenshot(path=str(shots / "08-sessions.png"))
    page.click("#session-table tbody tr a")
    page.wait_for_selector("#view-report:not([hidden])")
    _wait_text(page, "#rep-table", "P-017")
    page.wait_for_function("() => document.querySelectorAll('#rep-figs img').length > 0 || "
                           "document.querySelector('#rep-table').textContent.includes('not available')",
                           timeout=60000)
    # the report is written (in a process of its own): its figures, not a reason why not
    assert page.eval_on_selector_all("#rep-figs img", "els => els.length") > 0, page.text_content("#rep-table")
    page.wait_for_timeout(500)
    page.screenshot(path=str(shots / "09-report.png"), full_page=True)
    _goto_view(page, "progress")
    page.wait_for_selector("#progress-patient option[value='P-017']", state="attached")
    page.wait_for_function("() => document.querySelector('#c-prog-zeta').dataset.values !== undefined")
    page.wait_for_timeout(500)
    assert "error" not in (page.get_attribute("#msg", "class") or ""), page.text_content("#msg")
    # every plot shows the records' own values for each session, force and zeta included (exact:
    # the values only pass through JSON, which carries a float bit for bit)
    from fivebar_host.therapy.progress import progress_data

    rows = progress_data(server.db, "P-017")["sessions"]
    assert rows
    for canvas, key in (("c-prog-rom", "rom_pip_deg"), ("c-prog-err", "tracking_rms_mm"),
                        ("c-prog-eff", "effort_rms_duty"), ("c-prog-amp", "amplitude_scale"),
                        ("c-prog-force", "force_mean_n"), ("c-prog-zeta", "zeta_rms_deg")):
        shown = json.loads(page.get_attribute(f"#{canvas}", "data-values"))
        assert shown == [r[key] for r in rows], (canvas, shown, [r[key] for r in rows])
    page.screenshot(path=str(shots / "10-progress.png"), full_page=True)

    # nothing left this machine: every request went to the console itself
    assert requests and all(u.startswith(server.url) or u.startswith("ws://127.0.0.1:%d/" % server.port)
                            or u.startswith("data:") for u in requests), \
        [u for u in requests if not u.startswith(server.url)]
    assert page.evaluate("window.fivebarConsole.closes") == 0


def test_a_dropped_page_stops_the_motion_and_a_second_browser_cannot_command(server, browser):
    shots = screenshot_dir("two-browsers")
    print(f"\nconsole screenshots: {shots}")
    ctl = browser.new_context(viewport={"width": 1400, "height": 900}).new_page()
    ctl.goto(server.url + "#connect")
    _wait_text(ctl, "#role", "this page controls the device")
    _connect_and_zero(ctl, server)
    _pick(ctl, "P-002", "short-check")

    # the second browser: everything shown, nothing it may press
    viewer = browser.new_context(viewport={"width": 1400, "height": 900}).new_page()
    viewer.goto(server.url + "#run")
    _wait_text(viewer, "#role", "read-only: another page controls the device")
    for b in ("#stop", "#start", "#connect", "#zero", "#clear-fault", "#pause", "#stop-session"):
        assert viewer.is_disabled(b), f"{b} is enabled on the read-only page"
    # even a command sent by hand on its WebSocket is refused, and the device does not change
    state0 = server.controller.status["state"]
    viewer.evaluate("""() => new Promise((res) => {
        const ws = new WebSocket(`ws://${location.host}/ws`);
        ws.onopen = () => ws.send(JSON.stringify({t: 'cmd', id: 1, name: 'estop'}));
        ws.onmessage = (e) => { const m = JSON.parse(e.data); if (m.t === 'reply') { window.__reply = m; res(); } };
    })""")
    reply = viewer.evaluate("window.__reply")
    assert reply["ok"] is False and "read-only" in reply["msg"]
    time.sleep(0.2)
    assert server.controller.status["state"] == state0 == "DISARMED"
    assert not server.controller.fault_bits

    _goto_view(ctl, "run")
    ctl.click("#start")
    _wait_text(ctl, "#p-state", "RUNNING", 30000)
    _wait_text(viewer, "#p-state", "RUNNING")
    viewer.wait_for_timeout(1500)
    assert viewer.is_disabled("#pause") and viewer.is_disabled("#stop")
    viewer.screenshot(path=str(shots / "01-read-only-run.png"))

    # the controlling page goes: the motion stops (HOLD) within the heartbeat timeout
    t_close = time.time_ns()
    ctl.context.close()
    t_hold = _stopped_hold_ns(server.controller, t_close)
    dt_ms = (t_hold - t_close) / 1e6
    t_seen = server.hub.drops[-1]["t_ns"]
    print(f"controlling page closed -> HOLD: {dt_ms:.1f} ms (close -> console sees it {(t_seen - t_close) / 1e6:.1f} ms, "
          f"-> HOLD {(t_hold - t_seen) / 1e6:.1f} ms)")
    assert dt_ms <= HEARTBEAT_TIMEOUT_MS, f"page closed -> HOLD took {dt_ms:.1f} ms"
    assert 0 < (t_hold - t_seen) / 1e6 <= dt_ms
    _wait_text(viewer, "#p-phase", "finished: interrupted", 10000)
    assert server.hub.drops and server.hub.drops[-1]["stopped"]
    _wait_text(viewer, "#p-state", "DISARMED", 5000)   # then the motors off
    # no page controls now: the viewer may take control
    viewer.wait_for_selector("#take-control:not([hidden])")
    viewer.screenshot(path=str(shots / "02-controller-gone.png"))
    viewer.click("#take-control")
    _wait_text(viewer, "#role", "this page controls the device")
    assert not viewer.is_disabled("#stop")


def test_a_hung_page_is_taken_as_lost(server, browser):
    """A controlling page that stays connected but stops answering (a busy renderer) stops the motion."""
    page = browser.new_page()
    page.goto(server.url)
    _wait_text(page, "#role", "this page controls the device")
    _connect_and_zero(page, server)
    _pick(page, "P-003", "short-check")
    _goto_view(page, "run")
    page.click("#start")
    _wait_text(page, "#p-state", "RUNNING", 30000)
    t0 = time.time_ns()
    page.evaluate("setTimeout(() => { const t = Date.now(); while (Date.now() - t < 2500) {} }, 0)")
    t_hold = _stopped_hold_ns(server.controller, t0)
    dt_s = (t_hold - t0) / 1e9
    timeout_s = server.hub.client_timeout_s
    print(f"hung page -> HOLD after {dt_s * 1e3:.0f} ms (client timeout {timeout_s * 1e3:.0f} ms)")
    # after the client timeout, and within the heartbeat timeout after it
    assert timeout_s - 0.05 <= dt_s <= timeout_s + HEARTBEAT_TIMEOUT_MS / 1e3, f"hung page -> HOLD after {dt_s:.3f} s"
    assert "stopped answering" in server.hub.drops[-1]["how"]
