"""The therapist's console: a local web page (Starlette, served by uvicorn) for the whole session.

``controller`` owns the device in one thread (the control thread, whose polls vouch for the
heartbeat thread that sends the Heartbeats) and runs blocks through the link layer's API;
``app`` is the ASGI application (pages, JSON, one WebSocket per browser); ``faults`` names every
fault with what to do next.
"""

#: The device's heartbeat timeout the console configures, ms: the motors go off this long after
#: the console's last Heartbeat (the console died, its link broke).  Not the firmware's 100 ms:
#: even from their own thread, the Heartbeats were up to 241 ms apart in a 10-minute session on
#: 2 cores at load average 5.7 (bench/bench_console.py; p99.9 43 ms), 84-151 ms at load 4-10
#: (bench/bench_heartbeat.py): 100 ms faults a busy computer's sessions.  500 ms keeps twice the
#: worst measured.  A closed or dropped page and STOP do not wait for it: the console stops the
#: motion itself at once (docs/console.md).
CONSOLE_HEARTBEAT_TIMEOUT_MS = 500
