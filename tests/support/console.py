"""The console served in-process on a free local port, and Debian's chromium under Playwright.

Used by tests/test_console_browser.py and bench/bench_console.py: :class:`ConsoleServer` runs
uvicorn in a thread around a real :class:`~fivebar_host.console.controller.Controller` (which
starts the real-time native simulator when the page asks for it); :func:`launch_chromium` starts
the system's chromium (browser downloads are not possible here) and fails with the command that
installs what is missing.
"""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_INSTALL = "apt-get install -y chromium && pip install playwright (or: bash tools/bootstrap.sh)"
REPO = Path(__file__).resolve().parents[2]


class ConsoleServer:
    """``fivebar-host console`` in a thread: ``url``, ``controller``, ``hub``; ``close()`` ends it."""

    def __init__(self, tmp: Path, *, sim_executable: str | os.PathLike[str] | None = None,
                 token: str | None = None, client_timeout_s: float = 0.5, live_hz: float = 30.0,
                 heartbeat_timeout_ms: int | None = None) -> None:
        import uvicorn

        from fivebar_host.console.app import create_app
        from fivebar_host.console.controller import Controller
        from fivebar_host.console.services import Services

        from fivebar_host.console import CONSOLE_HEARTBEAT_TIMEOUT_MS

        if heartbeat_timeout_ms is None:      # the console's own default
            heartbeat_timeout_ms = CONSOLE_HEARTBEAT_TIMEOUT_MS
        self.controller = Controller(record_dir=tmp / "logs",
                                     sim_executable=str(sim_executable) if sim_executable else None)
        from fivebar_host.link.config import DeviceConfig

        from fivebar_host.therapy.db import open_database

        self.db = open_database(tmp / "therapy.sqlite")
        self.services = Services(self.controller, self.db, logs_dir=tmp / "logs", report_dir=tmp / "reports",
                                 base_config=DeviceConfig(heartbeat_timeout_ms=heartbeat_timeout_ms))
        self.app = create_app(self.controller, token=token, client_timeout_s=client_timeout_s,
                              live_hz=live_hz, services=self.services)
        self.hub = self.app.hub
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(("127.0.0.1", 0))
        self.port = sock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}/"
        config = uvicorn.Config(self.app, log_level="warning", ws="websockets-sansio", lifespan="on")
        self.server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self.server.run, kwargs={"sockets": [sock]}, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise RuntimeError("the console server did not start within 20 s")
            time.sleep(0.02)

    def close(self) -> None:
        self.controller.close()
        self.services.close()
        self.db.close()
        self.server.should_exit = True
        self._thread.join(timeout=10)


def launch_chromium(playwright: Any) -> Any:
    """Debian's chromium, headless, through Playwright's ``executable_path``."""
    assert Path(CHROMIUM).is_file() and shutil.which("chromium"), f"{CHROMIUM} not found: {CHROMIUM_INSTALL}"
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True,
                                      args=["--no-sandbox", "--disable-dev-shm-usage"])


def screenshot_dir(name: str) -> Path:
    """Where a run's screenshots go: $FIVEBAR_CONSOLE_SHOTS or build/console-screenshots/NAME."""
    base = Path(os.environ.get("FIVEBAR_CONSOLE_SHOTS", REPO / "build" / "console-screenshots"))
    out = base / name
    out.mkdir(parents=True, exist_ok=True)
    return out


def page_shows(page: Any, selector: str, text: str, timeout_ms: int) -> bool:
    """Whether the element at ``selector`` comes to contain ``text`` within ``timeout_ms`` ms."""
    try:
        page.wait_for_function("([s, t]) => { const e = document.querySelector(s); return e && e.textContent.includes(t); }",
                               arg=[selector, text], timeout=timeout_ms)
    except Exception:  # noqa: BLE001 - Playwright's timeout: the caller says what was missing
        return False
    return True
