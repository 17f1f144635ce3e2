"""The console's application without a browser: safe defaults, control ownership, faults, files.

Starlette's TestClient drives the ASGI application in-process (no device: the guard, the
WebSocket roles and the files do not need one); the browser tests (test_console_browser.py) run
the whole session on the simulator.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from starlette.testclient import TestClient

from fivebar_host.cli.main import main
from fivebar_host.console.app import CSP, STATIC_DIR, TOKEN_COOKIE, create_app, is_local_host
from fivebar_host.console.controller import Controller
from fivebar_host.console.faults import ADVICE, describe_faults
from fivebar_host.protocol import messages as M


@pytest.fixture
def controller(tmp_path):
    c = Controller(record_dir=tmp_path)
    yield c
    c.close()


class _Client(TestClient):
    """TestClient whose WebSockets carry the Host of its base URL (they default to 'testserver')."""

    def websocket_connect(self, url, headers=None, **kw):
        h = {"host": self.base_url.netloc.decode(), **(headers or {})}
        return super().websocket_connect(url, headers=h, **kw)


def _client(controller, token=None, host="127.0.0.1:8080"):
    return _Client(create_app(controller, token=token), base_url=f"http://{host}")


def test_localhost_serves_the_page_with_a_strict_content_policy(controller):
    with _client(controller) as c:
        r = c.get("/")
        assert r.status_code == 200 and "fivebar console" in r.text
        assert r.headers["content-security-policy"] == CSP
        assert "connect-src 'self'" in CSP and "script-src 'self'" in CSP
        for f in ("app.js", "style.css"):
            assert c.get(f"/static/{f}").status_code == 200


def test_another_host_name_is_refused_on_localhost(controller):
    """DNS rebinding: a page of another site that resolves to 127.0.0.1 sends its own Host."""
    with _client(controller) as c:
        assert c.get("/", headers={"host": "evil.example:8080"}).status_code == 403
        assert c.get("/api/status", headers={"host": "localhost:8080"}).status_code == 200


def test_a_websocket_from_another_origin_is_refused(controller):
    with _client(controller) as c:
        with pytest.raises(Exception):
            with c.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws:
                ws.receive_json()
        with c.websocket_connect("/ws", headers={"origin": "http://127.0.0.1:8080"}) as ws:
            assert ws.receive_json()["t"] == "hello"


def test_a_token_is_required_and_kept_in_a_cookie(controller):
    token = "s3cret-token-123"
    with _client(controller, token=token, host="192.168.1.20:8080") as c:
        assert c.get("/").status_code == 403
        assert c.get("/?token=wrong-token-000").status_code == 403
        r = c.get(f"/?token={token}")
        assert r.status_code == 200
        cookie = r.headers["set-cookie"]
        assert cookie.startswith(f"{TOKEN_COOKIE}={token}") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
        assert c.get("/api/status").status_code == 200          # the cookie from now on
    with _client(controller, token=token, host="192.168.1.20:8080") as c:
        with pytest.raises(Exception):
            with c.websocket_connect("/ws") as ws:
                ws.receive_json()
        c.cookies.set(TOKEN_COOKIE, token)
        with c.websocket_connect("/ws") as ws:
            assert ws.receive_json()["t"] == "hello"


def _status(ws):
    while True:
        m = ws.receive_json()
        if m["t"] == "status":
            return m


def _reply(ws):
    while True:
        m = ws.receive_json()
        if m["t"] == "reply":
            return m


def test_the_first_page_controls_and_the_second_is_read_only(controller):
    with _client(controller) as c:
        with c.websocket_connect("/ws") as first:
            assert _status(first)["role"] == "control"
            with c.websocket_connect("/ws") as second:
                st = _status(second)
                assert st["role"] == "view" and st["controller_present"]
                for name in ("estop", "connect", "zero", "start", "clear_fault", "take_control"):
                    second.send_json({"t": "cmd", "id": 1, "name": name, "args": {"simulator": True}})
                    r = _reply(second)
                    assert r["ok"] is False, name
                    assert "read-only" in r["msg"] or "another browser controls" in r["msg"], r
                assert controller.dev is None and controller.sim is None   # nothing reached the device
                # the controlling page's commands do run (here: no device, so a one-line refusal)
                first.send_json({"t": "cmd", "id": 2, "name": "zero"})
                r = _reply(first)
                assert r["ok"] is False and r["msg"] == "no device connected: connect first"
            # the controller releases: the viewer that remains could take control
        with c.websocket_connect("/ws") as third:
            assert _status(third)["role"] == "control"     # the first one left: control was free


def test_every_fault_has_advice():
    """A new Fault bit in the schema without a line of advice fails here."""
    names = {f.name for f in M.Fault}
    assert names <= set(ADVICE), f"no advice for {sorted(names - set(ADVICE))}"
    bits = int(M.Fault.ESTOP) | int(M.Fault.STALL)
    d = describe_faults(bits)
    assert [f["name"] for f in d] == ["ESTOP", "STALL"]
    assert all(f["what"] and "Clear fault" in f["next"] for f in d)


def test_the_page_loads_nothing_from_elsewhere():
    """Every file of the page is package data and names no other host (no CDN, no fonts)."""
    files = sorted(STATIC_DIR.iterdir())
    assert {f.name for f in files} >= {"index.html", "app.js", "style.css"}
    for f in files:
        text = f.read_text()
        assert not re.search(r"https?://|//cdn|@import|url\(", text), f"{f.name} refers to another host"
    html = (STATIC_DIR / "index.html").read_text()
    assert re.findall(r'(?:src|href)="(/[^"]*)"', html) and \
        all(u.startswith("/static/") or u == "data:," for u in re.findall(r'(?:src|href)="([^"#][^"]*)"', html))


@pytest.mark.parametrize("host, local", [("127.0.0.1", True), ("127.3.4.5", True), ("localhost", True),
                                         ("::1", True), ("0.0.0.0", False), ("192.168.1.2", False),
                                         ("example.org", False)])
def test_local_hosts(host, local):
    assert is_local_host(host) is local


@pytest.mark.parametrize("argv, message", [
    (["--listen", "0.0.0.0:8080"], "is not a local address: give --token"),
    (["--listen", "8080"], "--listen must be HOST:PORT"),
    (["--listen", "127.0.0.1:http"], "port must be a number"),
    (["--listen", "127.0.0.1:70000"], "port must be 0..65535"),
    (["--listen", "0.0.0.0:8080", "--token", "short"], "at least 8 characters"),
])
def test_console_refuses_unsafe_or_bad_listen_addresses(argv, message, capsys, tmp_path):
    code = main(["console", "--db", str(tmp_path / "t.sqlite"), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and message in err[0], err


def test_the_console_command_serves_and_stops_cleanly_on_sigterm(tmp_path):
    """``fivebar-host console`` as a process: prints its address, serves the page, exits 0 on SIGTERM."""
    import os
    import signal
    import socket
    import subprocess
    import sys
    import time
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "host")}
    proc = subprocess.Popen([sys.executable, "-m", "fivebar_host.cli.main", "console", "--listen",
                             f"127.0.0.1:{port}", "--db", str(tmp_path / "t.sqlite"), "--logs", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.strip() == f"console: http://127.0.0.1:{port}/", line
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/programs", timeout=5) as r:
                    assert r.status == 200 and r.read() == b"[]"
                break
            except OSError:
                assert time.monotonic() < deadline, "the console never answered"
                time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_stop_goes_out_at_once_while_the_control_thread_is_busy(tmp_path):
    """STOP from the page is written by the WebSocket handler itself: with the control thread
    inside a job of 1 s (not polling), the EStop frame reaches the device within 0.2 s (the
    handler's wake-up on a loaded machine; the job would hold it back 1 s), and the reliable
    EStop of the control thread follows once the job is done."""
    import time

    from fivebar_host.link.client import Device
    from fivebar_host.link.clock import WallClock
    from support.wallfake import WallFake

    ctl = Controller(record_dir=tmp_path)
    fake = WallFake()

    def attach() -> None:        # a connected device, as _connect leaves it
        dev = Device(fake, WallClock())   # type: ignore[arg-type]
        dev.take_heartbeat()
        dev.start_heartbeat_thread(0.5)
        ctl.dev = dev
    ctl.submit(attach).result(timeout=10)
    try:
        with _client(ctl) as c, c.websocket_connect("/ws") as ws:
            assert ws.receive_json()["t"] == "hello"
            busy = ctl.submit(lambda: time.sleep(1.0))
            time.sleep(0.05)                     # the job has begun
            t0 = time.monotonic()
            ws.send_json({"t": "cmd", "id": 1, "name": "estop", "args": {}})
            end = t0 + 2.0
            while time.monotonic() < end and not [n for n, _ in fake.received if n == "EStop"]:
                time.sleep(0.002)
            first = [t for n, t in fake.received if n == "EStop"]
            assert first and first[0] - t0 <= 0.2, [round(t - t0, 3) for t in first]
            assert not busy.done()               # it went out while the job still ran
            busy.result(timeout=5)
            end = time.monotonic() + 5
            while time.monotonic() < end and len([n for n, _ in fake.received if n == "EStop"]) < 2:
                time.sleep(0.01)
            assert len([n for n, _ in fake.received if n == "EStop"]) == 2
            assert fake.bad_frames == 0 and ctl.dev.stats.nowait_acks == 1
    finally:
        ctl.close()
