"""The heartbeat thread (link.client.Device.start_heartbeat_thread) on the wall clock.

A wall-clock fake device stamps every Heartbeat frame it receives with ``time.monotonic()``.
The host is then made slow in the ways the console is: the control thread busy in a job that
does not poll (pure Python, holding the interpreter lock), a slow telemetry consumer, and a
recording thread encoding JSON.  The Heartbeats must keep their period within a bound derived
from it; the same load with the Heartbeats sent from the control thread's polls (the console
before) shows the gap the test exists to catch.
"""

from __future__ import annotations

import json
import sys
import threading
import time

import pytest

from fivebar_host.link.client import Device
from fivebar_host.link.clock import WallClock
from fivebar_host.protocol import framing
from fivebar_host.protocol import messages as M
from support.wallfake import WallFake

PERIOD_S = 0.02
#: The bound on any interval between two Heartbeats: the firmware's default watchdog (100 ms) is
#: five periods of 20 ms; a Heartbeat at most two periods late (one missed) keeps it with three
#: periods to spare for the device's side (the simulator's scheduling, the UART).
MAX_GAP_S = 3 * PERIOD_S


@pytest.fixture()
def fast_switching():
    """The console's interpreter switch interval (controller.tune_interpreter), restored after."""
    from fivebar_host.console.controller import tune_interpreter

    old = sys.getswitchinterval()
    tune_interpreter()
    yield
    sys.setswitchinterval(old)


def _gil_work(seconds: float) -> None:
    """Pure Python for ``seconds`` (it holds the interpreter lock but at switch points)."""
    blob = {f"k{i}": [i * 0.5] * 10 for i in range(200)}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        json.dumps(blob)


def _slow_host(dev: Device, seconds: float) -> None:
    """The control thread (this one) polls, with a slow consumer and a recording thread; in the
    middle it runs a job of 0.3 s that does not poll."""
    stop = threading.Event()

    def recorder() -> None:
        while not stop.is_set():
            _gil_work(0.05)

    rec = threading.Thread(target=recorder, daemon=True)
    rec.start()
    end = time.monotonic() + seconds
    job_done = False
    try:
        while time.monotonic() < end:
            dev.poll(0.002)
            _gil_work(0.005)                 # a slow consumer of each poll's frames
            if not job_done and time.monotonic() > end - seconds / 2:
                _gil_work(0.3)               # a slow job: no poll for 0.3 s
                job_done = True
    finally:
        stop.set()
        rec.join(timeout=5)


def _gaps(times: list[float]) -> list[float]:
    return [b - a for a, b in zip(times, times[1:])]


def test_heartbeats_keep_their_period_behind_slow_work(fast_switching):
    fake = WallFake()
    dev = Device(fake, WallClock(), heartbeat_s=PERIOD_S)   # type: ignore[arg-type]
    dev.start_heartbeat_thread(liveness_s=1.0)
    n0 = len(fake.heartbeats_s)
    _slow_host(dev, 1.2)
    dev.stop_heartbeat_thread()
    gaps = _gaps(fake.heartbeats_s[n0:])
    assert len(gaps) >= 1.2 / PERIOD_S * 0.8, len(gaps)
    assert max(gaps) <= MAX_GAP_S, f"a Heartbeat {max(gaps) * 1e3:.0f} ms after the one before"
    # the client's own measure of the same intervals agrees with the device's (to within the
    # fake's stamping, a few ms: the write and the stamp are one call apart)
    assert abs(dev.heartbeat_gaps()["max_ms"] - max(gaps) * 1e3) <= 5.0
    assert fake.bad_frames == 0


def test_heartbeats_from_the_polls_stall_behind_the_same_work(fast_switching):
    """Without the thread, the slow job of 0.3 s leaves the device without a Heartbeat for as
    long: the load of the test above does stall a heartbeat loop that shares its thread."""
    fake = WallFake()
    dev = Device(fake, WallClock(), heartbeat_s=PERIOD_S)   # type: ignore[arg-type]
    n0 = len(fake.heartbeats_s)
    _slow_host(dev, 1.2)
    gaps = _gaps(fake.heartbeats_s[n0:])
    assert max(gaps) >= 0.3, max(gaps)


def test_heartbeats_stop_when_the_control_thread_stops_polling():
    """The device's watchdog semantics: the thread sends only while the control thread vouches
    (polls within liveness_s); a control thread that hangs stops the Heartbeats, and they come
    back when it polls again.  A poller on another thread does not vouch."""
    fake = WallFake()
    dev = Device(fake, WallClock(), heartbeat_s=PERIOD_S)   # type: ignore[arg-type]
    dev.start_heartbeat_thread(liveness_s=0.1)
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        dev.poll(0.005)
    t_hang = time.monotonic()
    poller = threading.Thread(target=lambda: [dev.poll(0.005) for _ in range(100)])
    poller.start()                          # polls from another thread, ~0.5 s
    poller.join()
    time.sleep(max(0.0, t_hang + 0.5 - time.monotonic()))
    after = [t for t in fake.heartbeats_s if t > t_hang]
    # the last one within liveness_s (+ one period, + the thread's wake-up) of the last poll
    assert after and max(after) - t_hang <= 0.1 + PERIOD_S + 0.03, [round(t - t_hang, 3) for t in after]
    assert dev.stats.heartbeats_withheld > 0
    t_back = time.monotonic()
    end = t_back + 0.2
    while time.monotonic() < end:
        dev.poll(0.005)
    assert sum(1 for t in fake.heartbeats_s if t > t_back) >= 4
    dev.close()
    assert dev._hb_worker is None


def test_send_nowait_goes_out_while_the_control_thread_is_in_a_command():
    """STOP from another thread while the control thread waits for an Ack that never comes: the
    frame leaves at once, whole (the write lock), and its Ack is counted as a nowait Ack."""
    fake = WallFake()
    dev = Device(fake, WallClock(), heartbeat_s=PERIOD_S, timeout_s=0.2, retries=0)   # type: ignore[arg-type]
    dev.start_heartbeat_thread(liveness_s=1.0)
    real_write = fake.write

    def lose_arm(data: bytes) -> None:     # the Arm frame is lost: its wait runs the full 0.2 s
        if framing.FrameDecoder().feed(data)[0].id == M.Arm.ID:
            return
        real_write(data)
    fake.write = lose_arm                    # type: ignore[method-assign]
    sent: list[float] = []

    def stop_later() -> None:
        time.sleep(0.05)
        sent.append(time.monotonic())
        dev.send_nowait(M.EStop())
    th = threading.Thread(target=stop_later)
    th.start()
    with pytest.raises(Exception, match="no answer"):
        dev.command(M.Arm())
    th.join()
    got = [t for name, t in fake.received if name == "EStop"]
    assert len(got) == 1 and got[0] - sent[0] <= 0.01, (got, sent)
    assert dev.stats.nowait_sent == 1 and dev.stats.nowait_acks == 1 and fake.bad_frames == 0
    dev.close()


def test_the_console_keeps_its_heap_out_of_the_collections():
    """A full garbage collection stops the heartbeat thread too, for as long as it traverses the
    heap: the console freezes what exists (gc.freeze) so that a collection sees only the objects
    made since, and switches threads every 1 ms."""
    import gc

    from fivebar_host.console.controller import SWITCH_INTERVAL_S, tune_interpreter

    old = sys.getswitchinterval()
    try:
        garbage = [[i] for i in range(50_000)]      # objects alive now: frozen by the call
        tune_interpreter()
        assert gc.get_freeze_count() >= len(garbage)
        assert sys.getswitchinterval() == pytest.approx(SWITCH_INTERVAL_S, rel=1e-6)   # float round trip
    finally:
        sys.setswitchinterval(old)
