"""``fivebar-host console``: the therapist's console, a local web page for the whole session.

It serves the page (Starlette, uvicorn) on localhost by default; any other address needs a token,
which the printed address carries.  With ``--port`` or ``--sim`` the console connects at start;
without, the page's Connect view picks the port or the simulator.
"""

from __future__ import annotations

import argparse
import secrets
import sys
from pathlib import Path
from typing import Any

from ..console import CONSOLE_HEARTBEAT_TIMEOUT_MS
from ..errors import InputError
from ._common import positive_float, positive_int

EPILOG = """\
Examples:
  fivebar-host console --sim                         # the simulator, http://127.0.0.1:8080/
  fivebar-host console --port /dev/ttyACM0
  fivebar-host console --listen 0.0.0.0:8080 --token "$(openssl rand -hex 16)"
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("console", help="the therapist's console: a local web page for the whole session",
                              description=__doc__, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--port", help="serial port or pyserial URL of the device to connect at start")
    g.add_argument("--sim", action="store_true", help="start the simulated device and connect to it")
    p.add_argument("--listen", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="address to serve on (default 127.0.0.1:8080; another host needs --token)")
    p.add_argument("--token", help="access token, required to listen on a non-local address "
                                   "(or 'auto' for a random one)")
    p.add_argument("--db", metavar="URL|PATH", help="the therapy database: URL or SQLite file path (default "
                   "$FIVEBAR_DB, else therapy.sqlite in the user's data directory, as 'fivebar-host patient')")
    p.add_argument("--logs", metavar="DIR", help="directory of the session logs (default: the therapy "
                                                 "database's, as 'fivebar-host session run')")
    p.add_argument("--design", default="paper", help="design name or file (default paper)")
    p.add_argument("--client-timeout", type=positive_float, default=0.5, metavar="S",
                   help="a controlling page connected but silent for S seconds is taken as lost and the "
                        "motion stopped (default 0.5; a closed page stops it at once)")
    p.add_argument("--heartbeat-timeout", type=positive_int, default=CONSOLE_HEARTBEAT_TIMEOUT_MS,
                   metavar="MS",
                   help="the device switches its motors off MS ms after the console's last Heartbeat "
                        f"(default {CONSOLE_HEARTBEAT_TIMEOUT_MS}: docs/console.md says why not the "
                        "firmware's 100)")
    p.set_defaults(func=run)


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) -> (host, port); InputError on anything else."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise InputError(f"--listen must be HOST:PORT, got {text!r}")
    try:
        port_n = int(port)
    except ValueError:
        raise InputError(f"--listen: port must be a number, got {port!r}") from None
    if not 0 <= port_n <= 65535:
        raise InputError(f"--listen: port must be 0..65535, got {port_n}")
    return host.strip("[]"), port_n


def run(args: argparse.Namespace) -> int:
    from ..console.app import is_local_host
    from ..console.controller import Controller

    host, port = parse_listen(args.listen)
    token = args.token
    if token == "auto":
        token = secrets.token_urlsafe(16)
    if not is_local_host(host) and not token:
        raise InputError(f"--listen {host} is not a local address: give --token TOKEN (or --token auto)")
    if token is not None and len(token) < 8:
        raise InputError("--token must have at least 8 characters")
    from ..therapy.db import open_database
    from ..therapy.sessions import default_logs_dir

    db = open_database(args.db)
    logs = Path(args.logs) if args.logs else default_logs_dir(db)
    controller = Controller(record_dir=logs)
    try:
        return _serve(args, controller, db, logs, host, port, token)
    finally:
        controller.close()
        db.close()


def _serve(args: argparse.Namespace, controller: Any, db: Any, logs: Path, host: str, port: int,
           token: str | None) -> int:
    import uvicorn

    from ..console.app import create_app
    from ..console.services import Services
    from ..link.config import DeviceConfig

    base = DeviceConfig(heartbeat_timeout_ms=args.heartbeat_timeout)
    base.validate()
    services = Services(controller, db, design=args.design, logs_dir=logs, base_config=base)
    app = create_app(controller, token=token, client_timeout_s=args.client_timeout, services=services)
    if args.sim or args.port:
        controller.connect(port=args.port, simulator=args.sim).result(timeout=120)
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{port}/" + (f"?token={token}" if token else "")
    print(f"console: {url}", flush=True)
    print("Ctrl-C to stop (stops any motion first)", file=sys.stderr, flush=True)
    import signal

    def _stop(signum: int, frame: object) -> None:   # SIGTERM too: stop the motion, then leave
        raise KeyboardInterrupt

    # uvicorn hands a captured signal on to these after its shutdown, so the finally below runs
    signal.signal(signal.SIGTERM, _stop)
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:   # started in the background by a shell
        signal.signal(signal.SIGINT, _stop)
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning", ws="websockets-sansio")
    except KeyboardInterrupt:
        pass
    finally:
        controller.close()
        services.close()
    return 0
