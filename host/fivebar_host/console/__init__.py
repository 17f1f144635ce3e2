"""The therapist's console: a local web page (Starlette, served by uvicorn) for the whole session.

``controller`` owns the device in one thread (the control thread, whose polls vouch for the
heartbeat thread that sends the Heartbeats) and runs blocks through the link layer's API;
``app`` is the ASGI application (pages, JSON, one WebSocket per browser); ``faults`` names every
fault with what to do next.
"""

#: The device's heartbeat timeout the console configures, ms: the motors go off this long after
#: the console's last Heartbeat (the console died, its link broke).  Not the firmware's 100 ms:
#: with the Heartbeats from their own thread, intervals of up to 84 ms were measured on 2 cores at
#: load average 4-5 and up to 151 ms at 8-10 (bench/bench_heartbeat.py, docs/console.md), so
#: 100 ms faults a busy computer's sessions; 250 ms keeps 1.6 times the worst measured.  A closed
#: or dropped page does not wait for it: the console stops the motion itself at once.
CONSOLE_HEARTBEAT_TIMEOUT_MS = 250
