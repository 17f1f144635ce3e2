"""The host's client of the fivebar device: reliable commands and a telemetry stream.

* Commands are reliable: each carries the host's sequence number (u8, wrapping); the device
  answers every command with ``Ack(cmd_id, cmd_seq, result, detail)`` after any data reply.
  Without an Ack within ``timeout_s`` the *same frame* (same seq) is sent again, up to
  ``retries`` times; the device recognises the repeated seq and re-sends its cached Ack
  without executing the command twice.  A refusal raises :class:`CommandRefused`, which names
  the ErrorCode.
* Telemetry is best effort: the device sends ``TelemetryBatch`` frames of up to 8 ticks without
  setpoints; the client expands each into one :class:`~fivebar_host.protocol.messages.Telemetry`
  per tick with the setpoint rebuilt bit for bit (:mod:`fivebar_host.link.setpoints`), so callers
  see one record per tick as before.  Every record carries the device tick; the client counts gaps
  (discontinuities) and missing ticks, so a loss is always reported, never silent, and counts bad
  batches (a records field that is not whole 8-byte records) and drops them.
* With ``link_configure(debug=True)`` (1 Mbaud only) the device also sends its full per-tick
  ``Telemetry`` (its own setpoints): those go to ``debug_telemetry`` / ``on_debug_telemetry``.
* Baud: ``Device(port)`` finds the device's rate itself (its own first, then 250k, 500k, 1M;
  ``BAUDS``); ``Device(port, baud=N)`` uses N only.  ``link_configure(baud=...)`` changes the
  device's rate (stored in its EEPROM) and reconnects at it.
* A Heartbeat goes out every ``heartbeat_s`` of the client's clock whenever the *control
  thread* waits or polls (also while a command waits for its Ack: the device does not cache a
  Heartbeat's Ack, so it never spoils the duplicate check).  The control thread is the one
  that created the Device, rebound by ``arm()`` and ``start()``; a status poller on another
  thread never sends one.  The firmware's watchdog is fed by Heartbeat alone (not by
  GetStatus or any other frame) and faults the device when they stop while the motors are on,
  so a host whose control loop died while something else still polls it cannot keep the
  motors on.
* On the wall clock, :meth:`Device.start_heartbeat_thread` moves the sending to a thread of
  its own that does nothing else (no reads, no callbacks, no locks but the short write lock),
  so slow work anywhere in the host (a command's wait, recording, JSON, numpy) never makes a
  Heartbeat late.  The control thread's polls then only *vouch* for it: the thread sends while
  the control thread has polled within ``liveness_s``, and stops when it has not (a control
  loop that hangs still switches the motors off, ``liveness_s`` plus the device's timeout
  later).  :meth:`Device.heartbeat_gaps` reports the intervals between the Heartbeats sent.
* Writes from any thread go out under one short lock (a frame is written whole), so
  :meth:`Device.send_nowait` may send a frame (STOP) from another thread at once, without
  waiting for the control thread or for its Ack.
* The clock decides what waiting means: :class:`~fivebar_host.link.clock.WallClock` sleeps,
  :class:`~fivebar_host.link.clock.SimClock` steps a lockstep simulator.
"""

from __future__ import annotations

import os
import random
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterator

from ..errors import DeviceFault, FivebarError, LinkError
from ..protocol import framing
from ..protocol import messages as M
from .clock import Clock, WallClock
from .setpoints import SetpointRebuilder, unpack_segments
from .transport import BAUDS, DEFAULT_BAUD, Transport

_TELEMETRY_ID = M.Telemetry.ID
_BATCH_ID = M.TelemetryBatch.ID
_REC = M.BATCH_RECORD_BYTES
_IMU_NEW = int(M.Flags.IMU_NEW)
_EVENT_ID = M.Event.ID
_TEXT_ID = M.Text.ID
_ACK_ID = M.Ack.ID


class CommandRefused(LinkError):
    """The device answered a command with a non-OK ErrorCode."""

    def __init__(self, command: str, code: int, detail: int, extra: str = "") -> None:
        self.command = command
        self.code = int(code)
        self.detail = int(detail)
        try:
            self.code_name = M.ErrorCode(code).name
        except ValueError:
            self.code_name = f"error {code}"
        msg = f"device refused {command}: {self.code_name} (detail {detail})"
        super().__init__(msg + (f"; {extra}" if extra else ""))


def fault_names(bits: int) -> list[str]:
    """Names of the Fault bits set in ``bits`` (unknown bits as ``BIT<n>``)."""
    names = []
    for n in range(32):
        if bits >> n & 1:
            try:
                names.append(M.Fault(1 << n).name or f"BIT{n}")
            except ValueError:
                names.append(f"BIT{n}")
    return names


def state_name(state: int) -> str:
    try:
        return M.State(state).name
    except ValueError:
        return f"STATE{state}"


@dataclass
class DeviceInfo:
    """What Identify reported."""

    fw_version: int
    schema_hash: int
    board: str
    tick_hz: int
    max_segments: int
    max_payload: int
    baud: int
    reset_cause: str

    @property
    def fw_version_str(self) -> str:
        v = self.fw_version
        return f"{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v & 0xFFFF}"

    def to_dict(self) -> dict[str, Any]:
        return {"fw_version": self.fw_version_str, "schema_hash": f"0x{self.schema_hash:08X}",
                "board": self.board, "tick_hz": self.tick_hz, "max_segments": self.max_segments,
                "max_payload": self.max_payload, "baud": self.baud, "reset_cause": self.reset_cause}


@dataclass
class LinkStats:
    """Counters of the link, host side."""

    telemetry_frames: int = 0
    telemetry_gaps: int = 0        # discontinuities in the telemetry tick sequence
    telemetry_missing: int = 0     # ticks missing in total
    first_tick: int | None = None
    last_tick: int | None = None
    events: int = 0
    texts: int = 0
    commands: int = 0
    retransmissions: int = 0
    duplicate_acks: int = 0        # Acks for a seq already answered (a retransmission crossed the Ack)
    stray_acks: int = 0            # Acks that match no command in flight
    unexpected: int = 0            # well-formed frames of a kind the host does not expect here
    undecodable: int = 0           # good frames whose payload does not decode (unknown id, length)
    heartbeats: int = 0
    heartbeat_acks: int = 0
    heartbeat_naks: int = 0        # e.g. NOT_IDENTIFIED after the device restarted
    heartbeats_withheld: int = 0   # due while the control thread had not vouched (liveness_s)
    nowait_sent: int = 0           # frames sent by send_nowait (their Acks are counted, not waited for)
    nowait_acks: int = 0
    batches: int = 0               # TelemetryBatch frames expanded
    bad_batches: int = 0           # TelemetryBatch frames with a broken records field (dropped)
    setpoints_unknown: int = 0     # ticks whose setpoint could not be rebuilt (no trajectory, a gap)
    debug_frames: int = 0          # per-tick Telemetry of the debug stream
    device_resets: int = 0         # BOOT events after connect: the firmware restarted under us
    last_reset_cause: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


TelemetryCallback = Callable[[M.Telemetry, int], None]
EventCallback = Callable[[M.Event, int], None]
TextCallback = Callable[[M.Text, int], None]


class Device:
    """A connected fivebar device (or simulator) on a pyserial URL.

    ``Device(port, clock)`` opens the port and runs Identify; a device built from another
    protocol schema is refused with both hashes in the message.  Callbacks receive every
    decoded Telemetry/Event/Text with the host receive time in ns (``time.time_ns``).
    """

    def __init__(self, port: "str | Transport | Any", clock: Clock | None = None, *,
                 baud: int | None = None, timeout_s: float = 0.05, retries: int = 5,
                 heartbeat_s: float = 0.025, connect_timeout_s: float = 3.0,
                 on_telemetry: TelemetryCallback | None = None,
                 on_event: EventCallback | None = None, on_text: TextCallback | None = None,
                 keep_telemetry: int = 0, connect: bool = True) -> None:
        self.clock: Clock = clock or WallClock()
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.heartbeat_s = float(heartbeat_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.busy_timeout_s = 5.0  # EEPROM write of a whole Uno trajectory record: ~1.4 s
        self.lockstep_read_wait_s = 0.02
        self.on_telemetry = on_telemetry
        self.on_event = on_event
        self.on_text = on_text
        self.on_debug_telemetry: TelemetryCallback | None = None
        self.stats = LinkStats()
        self.rebuilder = SetpointRebuilder()
        self.sp_known = True          # whether the last telemetry record's setpoint was rebuilt
        self.link_debug = False       # the debug stream was asked for (LinkConfigure)
        self.debug_telemetry: deque[tuple[M.Telemetry, int]] = deque(maxlen=None)
        self.keep_debug = False       # collect debug_telemetry (tests, benchmarks)
        self._auto_baud = baud is None
        self._imu_prev: tuple[int, Any, Any] | None = None   # the last batch's IMU sample
        self.telemetry_buffer: deque[tuple[M.Telemetry, int]] = deque(maxlen=keep_telemetry or None)
        self._keep = keep_telemetry > 0
        self.events: deque[tuple[M.Event, int]] = deque(maxlen=1000)
        self.texts: deque[tuple[M.Text, int]] = deque(maxlen=1000)
        self.last_telemetry: M.Telemetry | None = None
        self.state: int | None = None
        self.info: DeviceInfo | None = None
        self._decoder = framing.FrameDecoder()
        self._seq = random.randrange(256)   # random start: a reconnect never repeats the last seq
        self._pending: tuple[int, int] | None = None   # (cmd_id, seq) awaiting its Ack
        self._ack: M.Ack | None = None
        self._reply_id: int | None = None
        self._reply: Any = None
        self._answered: deque[tuple[int, int]] = deque(maxlen=8)
        self._hb_sent: deque[tuple[int, int]] = deque(maxlen=8)
        self._last_hb = -1e18
        self._hb_thread = threading.get_ident()   # the control thread: the only one that heartbeats
        self._write_lock = threading.Lock()       # a frame goes out whole, whichever thread writes
        self._seq_lock = threading.Lock()
        self._nowait_sent: deque[tuple[int, int]] = deque(maxlen=16)
        self._hb_worker: threading.Thread | None = None
        self._hb_stop = threading.Event()
        self._vouched_s = time.monotonic()        # the control thread's last poll (monotonic s)
        self.liveness_s = 1.0
        self._hb_gaps_s: deque[float] = deque(maxlen=1 << 16)
        self._hb_rt = True
        self.heartbeat_priority = ""   # the heartbeat thread's scheduling (see _raise_thread_priority)
        self._hb_last_sent_s: float | None = None
        self._skip_partial = False    # after discard_input(): drop bytes up to the next frame delimiter
        # a URL opens a pyserial Transport; anything else must offer its read/write/close API
        self._transport = Transport(port, DEFAULT_BAUD if baud is None else baud) if isinstance(port, str) else port
        self.port = getattr(self._transport, "url", "device")
        if connect:
            try:
                self.connect()
            except BaseException:
                self._transport.close()
                raise

    # -- bytes in ---------------------------------------------------------------------------
    def poll(self, timeout_s: float = 0.0) -> int:
        """Read what has arrived (waiting up to ``timeout_s`` of the clock), dispatch every frame,
        send a heartbeat when due.  Returns the number of frames handled."""
        self._heartbeat_if_due()
        if self.clock.realtime:
            data = self._transport.read(timeout_s)
        else:
            data = self._transport.read(0.0)
            if not data and timeout_s > 0:
                self.clock.idle(timeout_s)
                # The pty hands the simulator's bytes over asynchronously (a kernel worker), late
                # on a loaded machine: wait (real time) for the first of them before stepping on,
                # or the pty fills up and the simulated UART drops telemetry.
                data = self._transport.read(self.lockstep_read_wait_s)
        data = self._after_discard(data)
        if not data:
            return 0
        now_ns = time.time_ns()
        n = 0
        for frame in self._decoder.feed(data):
            n += 1
            self._dispatch(frame.id, frame.seq, frame.payload, now_ns)
        return n

    def discard_input(self) -> None:
        """Drop what has arrived but is not read yet, e.g. the telemetry that piled up while the
        host was busy between connect and a session (a real-time device never stops sending).

        The bytes up to the next frame delimiter (the rest of a frame cut in two) are dropped too,
        so the discard never shows up as a bad frame.  Call it only with no command in flight."""
        self._transport.reset_input()
        self._skip_partial = True

    def _after_discard(self, data: bytes) -> bytes:
        if not self._skip_partial or not data:
            return data
        cut = data.find(b"\0")
        if cut < 0:
            return b""
        self._skip_partial = False
        return data[cut + 1:]

    def _dispatch(self, msg_id: int, seq: int, payload: bytes, now_ns: int) -> None:
        try:
            msg = M.decode_payload(msg_id, payload)
        except M.ProtocolError:
            self.stats.undecodable += 1
            return
        if msg_id == _BATCH_ID:
            self._on_batch(msg, now_ns)
        elif msg_id == _TELEMETRY_ID:
            if self.link_debug:
                self.stats.debug_frames += 1
                if self.keep_debug:
                    self.debug_telemetry.append((msg, now_ns))
                if self.on_debug_telemetry:
                    self.on_debug_telemetry(msg, now_ns)
            else:   # a device that sends per-tick Telemetry only (a test double)
                self.sp_known = True
                self._on_telemetry(msg, now_ns)
        elif msg_id == _ACK_ID:
            self._on_ack(msg)
        elif msg_id == _EVENT_ID:
            self.stats.events += 1
            if msg.kind == M.EventKind.BOOT and self.info is not None:
                self.stats.device_resets += 1
                self.stats.last_reset_cause = _enum_name(M.ResetCause, msg.value)
            self.events.append((msg, now_ns))
            self.state = msg.state
            if self.on_event:
                self.on_event(msg, now_ns)
        elif msg_id == _TEXT_ID:
            self.stats.texts += 1
            self.texts.append((msg, now_ns))
            if self.on_text:
                self.on_text(msg, now_ns)
        elif self._pending is not None and msg_id == self._reply_id:
            self._reply = msg
        else:
            self.stats.unexpected += 1

    def _on_batch(self, b: M.TelemetryBatch, now_ns: int) -> None:
        """One Telemetry per record, the setpoint rebuilt (protocol/README.md, Telemetry batches)."""
        rec = b.records
        if not rec or len(rec) % _REC:
            self.stats.bad_batches += 1
            return
        self.stats.batches += 1
        p0, p1 = b.pos
        rb = self.rebuilder
        # The batch's one IMU sample was latched at imu_tick, which may lie inside the batch:
        # the records before it keep the previous sample, as the device's own state was then.
        # (before any: the firmware's own value before its first sample, zeros stamped tick 0)
        prev = self._imu_prev or (0, (0, 0, 0), (0, 0, 0))
        self._imu_prev = (b.imu_tick, b.accel, b.gyro)
        for r in range(len(rec) // _REC):
            o = r * _REC
            if r:
                p0 += rec[o] - 256 if rec[o] > 127 else rec[o]
                p1 += rec[o + 1] - 256 if rec[o + 1] > 127 else rec[o + 1]
                p0 = (p0 + 0x80000000 & 0xFFFFFFFF) - 0x80000000
                p1 = (p1 + 0x80000000 & 0xFFFFFFFF) - 0x80000000
            w = int.from_bytes(rec[o + 2:o + 8], "little")
            f = [(w >> (12 * i)) & 0xFFF for i in range(4)]
            f = [v - 0x1000 if v & 0x800 else v for v in f]
            tick = (b.tick + r) & 0xFFFFFFFF
            newer = ((tick - b.imu_tick) & 0xFFFF) >= 0x8000   # the sample is after this tick
            imu_tick, accel, gyro = prev if newer else (b.imu_tick, b.accel, b.gyro)
            sp = rb.setpoint(tick, b.state, (p0, p1))
            self.sp_known = sp is not None
            if sp is None:
                self.stats.setpoints_unknown += 1
                sp = (p0 << 16 & 0xFFFFFFFF, p1 << 16 & 0xFFFFFFFF)
                sp = tuple(v - (1 << 32) if v >> 31 else v for v in sp)
            # IMU_NEW: this tick latched the sample (the batch's flags are its last tick's)
            flags = b.flags & ~_IMU_NEW | (_IMU_NEW if (tick & 0xFFFF) == imu_tick else 0)
            t = M.Telemetry(tick=tick, state=b.state, flags=flags, sp=sp, pos=(p0, p1),
                            pwm=(f[0], f[1]), accel=accel, gyro=gyro, imu_tick=imu_tick,
                            fault=b.fault, current_mA=(f[2] * 4, f[3] * 4))
            self._on_telemetry(t, now_ns)

    def _on_telemetry(self, msg: M.Telemetry, now_ns: int) -> None:
        st = self.stats
        if st.last_tick is None:
            st.first_tick = msg.tick
        else:
            delta = (msg.tick - st.last_tick) & 0xFFFFFFFF
            if delta != 1:
                st.telemetry_gaps += 1
                if 1 < delta < 0x80000000:
                    st.telemetry_missing += delta - 1
        st.last_tick = msg.tick
        st.telemetry_frames += 1
        self.last_telemetry = msg
        self.state = msg.state
        if self._keep:
            self.telemetry_buffer.append((msg, now_ns))
        if self.on_telemetry:
            self.on_telemetry(msg, now_ns)

    def _on_ack(self, ack: M.Ack) -> None:
        key = (ack.cmd_id, ack.cmd_seq)
        if ack.cmd_id == M.Heartbeat.ID and key in self._hb_sent:
            self._hb_sent.remove(key)
            if ack.result == M.ErrorCode.OK:
                self.stats.heartbeat_acks += 1
            else:
                self.stats.heartbeat_naks += 1
        elif self._pending == key:
            self._ack = ack
        elif key in self._nowait_sent:
            self._nowait_sent.remove(key)
            self.stats.nowait_acks += 1
        elif key in self._answered:
            self.stats.duplicate_acks += 1
        else:
            self.stats.stray_acks += 1

    # -- bytes out --------------------------------------------------------------------------
    def _next_seq(self) -> int:
        with self._seq_lock:
            self._seq = (self._seq + 1) & 0xFF
            return self._seq

    def _write(self, frame: bytes) -> None:
        # the only lock a Heartbeat ever waits on: held for one write() of one frame
        with self._write_lock:
            self._transport.write(frame)

    def _send(self, msg: Any, seq: int) -> bytes:
        frame = framing.encode_frame(msg.ID, seq, msg.pack())
        self._write(frame)
        return frame

    def send_nowait(self, msg: Any) -> int:
        """Send ``msg`` now, from any thread, without waiting for its Ack; returns its seq.

        For STOP (EStop, Stop) from a thread that must not wait behind the control thread (a web
        page's handler) or from inside a job that is itself waiting on the device (homing): the
        frame goes out at once, under the write lock only.  Its Ack is counted
        (``nowait_acks``), not checked, so send the same command reliably afterwards
        (:meth:`command`) where its outcome matters.  (A frame sent between another command and
        that command's retransmission makes the device take the retransmission as new: only
        use it for commands after which a repeated one is harmless, as STOP is.)"""
        seq = self._next_seq()
        self._nowait_sent.append((msg.ID, seq))
        self._send(msg, seq)
        self.stats.nowait_sent += 1
        return seq

    def take_heartbeat(self) -> None:
        """Make the calling thread the control thread: from now on only its polls send Heartbeats
        (or, with the heartbeat thread running, vouch for it).

        ``arm()`` and ``start()`` call it, so the thread that drives the motion is the one whose
        liveness the device's watchdog checks."""
        self._hb_thread = threading.get_ident()
        self._vouched_s = time.monotonic()

    def _heartbeat_if_due(self) -> None:
        # Only the control thread proves that the host is alive: a status poller on another
        # thread keeps no motor on.  (A Heartbeat may go between a command and its
        # retransmission: the device answers it without caching its Ack.)
        if self.info is None or threading.get_ident() != self._hb_thread:
            return
        if self._hb_worker is not None:
            self._vouched_s = time.monotonic()    # the heartbeat thread sends; this poll vouches
            return
        now = self.clock.now_s()
        if now - self._last_hb >= self.heartbeat_s:
            self._last_hb = now
            self._send_heartbeat()

    def _send_heartbeat(self) -> None:
        seq = self._next_seq()
        self._hb_sent.append((M.Heartbeat.ID, seq))  # its Ack is counted, not waited for
        self._send(M.Heartbeat(host_time_ms=int(time.monotonic() * 1000) & 0xFFFFFFFF), seq)
        self.stats.heartbeats += 1
        now = time.monotonic()
        if self._hb_last_sent_s is not None:
            self._hb_gaps_s.append(now - self._hb_last_sent_s)
        self._hb_last_sent_s = now

    def start_heartbeat_thread(self, liveness_s: float = 1.0, realtime_priority: bool = True) -> None:
        """Send the Heartbeats from a thread of their own (wall clock only), every
        ``heartbeat_s``, while the control thread has polled within ``liveness_s`` seconds.
        With ``realtime_priority`` the thread asks for SCHED_FIFO (granted with CAP_SYS_NICE or
        an RLIMIT_RTPRIO; ``heartbeat_priority`` says what it got).

        The thread does nothing but wait for the next due time and write one frame under the
        write lock; it stops on :meth:`stop_heartbeat_thread` or :meth:`close`, and stops
        sending (``heartbeats_withheld``) while the control thread does not vouch for it."""
        if not self.clock.realtime:
            raise FivebarError("the heartbeat thread needs the wall clock (a lockstep clock "
                               "heartbeats from its polls)")
        if not liveness_s > 0:
            raise FivebarError(f"liveness_s must be > 0, got {liveness_s}")
        if self._hb_worker is not None:
            return
        self.liveness_s = float(liveness_s)
        self._hb_rt = bool(realtime_priority)
        self._vouched_s = time.monotonic()
        self._hb_stop.clear()
        self._hb_worker = threading.Thread(target=self._heartbeat_main, name="fivebar-heartbeat",
                                           daemon=True)
        self._hb_worker.start()

    def stop_heartbeat_thread(self) -> None:
        """Stop the heartbeat thread; the control thread's polls send the Heartbeats again."""
        worker = self._hb_worker
        if worker is None:
            return
        self._hb_stop.set()
        if worker is not threading.current_thread():
            worker.join(timeout=2.0)
        self._hb_worker = None

    def _heartbeat_main(self) -> None:
        self.heartbeat_priority = _raise_thread_priority() if self._hb_rt else "ordinary (not asked)"
        period = self.heartbeat_s
        next_s = time.monotonic()
        while not self._hb_stop.is_set():
            now = time.monotonic()
            if now < next_s:
                self._hb_stop.wait(next_s - now)
                continue
            # on schedule, drift-free; after a stall of the whole process one Heartbeat at once,
            # the next half a period later, never a burst to catch up
            next_s = max(next_s + period, now + period * 0.5)
            if self.info is None:
                continue
            if now - self._vouched_s > self.liveness_s:
                self.stats.heartbeats_withheld += 1
                continue
            try:
                self._send_heartbeat()
            except LinkError:
                return      # the port is gone: the control thread finds out from its own reads

    def heartbeat_gaps(self) -> dict[str, float | int]:
        """The intervals between the Heartbeats sent (the last 65,536), in ms: count, mean, p50,
        p99, p99.9 and max; NaN-free (zeros before two were sent)."""
        gaps = sorted(self._hb_gaps_s)
        n = len(gaps)
        if n == 0:
            return {"count": 0, "mean_ms": 0.0, "p50_ms": 0.0, "p99_ms": 0.0, "p999_ms": 0.0, "max_ms": 0.0}

        def q(p: float) -> float:
            return round(gaps[min(n - 1, int(p * n))] * 1e3, 2)
        return {"count": n, "mean_ms": round(sum(gaps) / n * 1e3, 2), "p50_ms": q(0.5), "p99_ms": q(0.99),
                "p999_ms": q(0.999), "max_ms": round(gaps[-1] * 1e3, 2)}

    def reset_heartbeat_gaps(self) -> None:
        """Forget the intervals measured so far (e.g. after connecting)."""
        self._hb_gaps_s.clear()
        self._hb_last_sent_s = None

    def command_when_ready(self, msg: Any, poll_s: float) -> tuple[M.Ack, Any]:
        """:meth:`command`, asked again every ``poll_s`` seconds while the device answers BUSY.

        The device is BUSY for a while at times it announces (an EEPROM write, the current-sense
        zero at power-on); after ``busy_timeout_s`` the BUSY refusal is raised like any other.
        """
        deadline = self.clock.now_s() + self.busy_timeout_s
        while True:
            try:
                return self.command(msg)
            except CommandRefused as exc:
                if exc.code != M.ErrorCode.BUSY or self.clock.now_s() >= deadline:
                    raise
                self.wait(poll_s)

    def command(self, msg: Any, *, reply: type | None = None, timeout_s: float | None = None,
                retries: int | None = None, check: bool = True) -> tuple[M.Ack, Any]:
        """Send a command reliably; returns ``(ack, data_reply)``.

        Retransmits the identical frame (same seq) after each timeout; raises LinkError after
        ``retries`` retransmissions and :class:`CommandRefused` on a non-OK Ack (if ``check``).
        """
        self._heartbeat_if_due()
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        retries = self.retries if retries is None else retries
        seq = self._next_seq()
        self._pending = (msg.ID, seq)
        self._ack = None
        self._reply = None
        self._reply_id = reply.ID if reply is not None else None
        self.stats.commands += 1
        frame = framing.encode_frame(msg.ID, seq, msg.pack())
        try:
            for attempt in range(retries + 1):
                if attempt:
                    self.stats.retransmissions += 1
                self._write(frame)
                deadline = self.clock.now_s() + timeout_s
                while self._ack is None:
                    remaining = deadline - self.clock.now_s()
                    if remaining <= 0:
                        break
                    self.poll(min(remaining, 0.02))
                if self._ack is not None:
                    break
            ack, data = self._ack, self._reply
        finally:
            self._pending = None
            self._answered.append((msg.ID, seq))
        if ack is None:
            raise LinkError(f"no answer from the device on {self.port} to {msg.NAME} after "
                            f"{retries + 1} tries ({timeout_s:g} s each)")
        if check and ack.result != M.ErrorCode.OK:
            raise CommandRefused(msg.NAME, ack.result, ack.detail, self._refusal_hint(ack))
        return ack, data

    def _refusal_hint(self, ack: M.Ack) -> str:
        if ack.result == M.ErrorCode.FAULT_ACTIVE and self.last_telemetry is not None:
            return "latched fault: " + ",".join(fault_names(self.last_telemetry.fault)) + \
                " (clear it with clear-fault)"
        if ack.result == M.ErrorCode.NOT_ZEROED:
            return "run zero with the links at the reference pose first"
        if ack.result == M.ErrorCode.NOT_IDENTIFIED:
            if self.stats.device_resets:
                return (f"the device restarted since connect (reset cause "
                        f"{self.stats.last_reset_cause}); reconnect and check its status")
            return "connect (Identify) first"
        if ack.result == M.ErrorCode.NOT_AT_START:
            return "the joints are not at the trajectory's start (within start_tolerance)"
        return ""

    # -- connect ---------------------------------------------------------------------------
    def connect(self) -> DeviceInfo:
        """Identify; refuse a device built from another schema, or something that is not fivebar.

        Without an explicit baud, the port's present rate is tried first, then each of ``BAUDS``
        (about 0.3 s each), so the user never has to know the device's rate."""
        set_baud = getattr(self._transport, "set_baud", None)
        if not self._auto_baud or set_baud is None:
            return self._identify(self.connect_timeout_s)
        first = int(getattr(self._transport, "baud", DEFAULT_BAUD))
        order = [first] + [b for b in BAUDS if b != first]
        last_exc: LinkError | None = None
        # a quick pass over the rates, then the full timeout at each (a board that resets when
        # the port opens needs a while before it answers)
        for timeout_s in (min(self.connect_timeout_s, 0.3), self.connect_timeout_s):
            for baud in order:
                if baud != self._transport.baud:
                    set_baud(baud)
                try:
                    return self._identify(timeout_s)
                except CommandRefused:
                    raise
                except LinkError as exc:
                    if "schema mismatch" in str(exc):
                        raise
                    last_exc = exc
        set_baud(first)
        assert last_exc is not None
        raise LinkError(f"{last_exc} (tried {', '.join(str(b) for b in order)} baud)") from None

    def _identify(self, connect_timeout_s: float) -> DeviceInfo:
        self._transport.reset_input()
        deadline = self.clock.now_s() + connect_timeout_s
        tries = max(1, int(connect_timeout_s / self.timeout_s))
        ack = reply = None
        for _ in range(tries):
            try:
                ack, reply = self.command(M.Identify(host_schema_hash=M.SCHEMA_HASH),
                                          reply=M.IdentifyReply, retries=0, check=False)
                # An Ack without its IdentifyReply happens right after a board reset (the
                # reply's bytes are lost while the UART comes up): ask again.
                if reply is not None or ack.result != M.ErrorCode.OK \
                        or self.clock.now_s() >= deadline:
                    break
            except LinkError:
                if self.clock.now_s() >= deadline:
                    break
        if ack is None:
            d = self._decoder
            raise LinkError(
                f"no fivebar device answered on {self.port} within {connect_timeout_s:g} s "
                f"({self._transport.bytes_in} bytes received, {_bad_frames(d)} bad frames): "
                "wrong port or baud rate, or not fivebar firmware")
        theirs = reply.schema_hash if reply is not None else None
        if ack.result == M.ErrorCode.SCHEMA_MISMATCH or (theirs is not None and theirs != M.SCHEMA_HASH):
            dev = f"0x{theirs:08X}" if theirs is not None else "unknown"
            raise LinkError(f"protocol schema mismatch: host 0x{M.SCHEMA_HASH:08X}, device {dev}: "
                            "build host and firmware from the same protocol/schema.toml")
        if ack.result == M.ErrorCode.OK and reply is None:
            raise LinkError(f"the device on {self.port} acknowledged Identify but never sent its "
                            f"IdentifyReply within {connect_timeout_s:g} s")
        if ack.result != M.ErrorCode.OK:
            raise CommandRefused("Identify", ack.result, ack.detail)
        self.info = DeviceInfo(
            fw_version=reply.fw_version, schema_hash=reply.schema_hash,
            board=_enum_name(M.Board, reply.board), tick_hz=reply.tick_hz,
            max_segments=reply.max_segments, max_payload=reply.max_payload, baud=reply.baud,
            reset_cause=_enum_name(M.ResetCause, reply.reset_cause))
        return self.info

    # -- commands ---------------------------------------------------------------------------
    def configure(self, config: Any) -> None:
        """Send a :class:`~fivebar_host.link.config.DeviceConfig` (refused unless DISARMED)."""
        self.command(M.Configure(**config.to_fields()))

    def zero(self) -> None:
        """The links are at the reference pose: set the encoder reference."""
        self.command(M.Zero())

    def upload(self, traj: Any, progress: Callable[[int, int], None] | None = None) -> int:
        """Upload a :class:`~fivebar_host.planning.fixedpoint.FixedTrajectory` in chunks and commit it.

        Returns the number of bytes uploaded.  A failed upload leaves the device's previous
        trajectory active (the device commits atomically)."""
        blob = traj.to_blob()
        seg_size = M.Segment.SIZE
        if len(blob) % seg_size:
            raise FivebarError(f"trajectory blob of {len(blob)} B is not a whole number of segments")
        n_seg = len(blob) // seg_size
        if self.info is not None and n_seg > self.info.max_segments:
            raise FivebarError(f"trajectory has {n_seg} segments, the device holds at most "
                               f"{self.info.max_segments}")
        begin = M.TrajBegin(n_segments=n_seg, total_bytes=len(blob), crc16=traj.crc16)
        # The Uno keeps one trajectory buffer and answers BUSY while it is still writing the
        # previous trajectory to its EEPROM (about 3.4 ms a byte): wait and ask again.
        self.command_when_ready(begin, poll_s=0.05)
        for offset in range(0, len(blob), M.CHUNK_BYTES):
            self.command(M.TrajChunk(offset=offset, data=blob[offset:offset + M.CHUNK_BYTES]))
            if progress:
                progress(min(offset + M.CHUNK_BYTES, len(blob)), len(blob))
        self.command(M.TrajCommit())
        from ..planning.fixedpoint import FixedTrajectory

        self.rebuilder.set_trajectory(traj if isinstance(traj, FixedTrajectory) else None)
        return len(blob)

    def arm(self) -> None:
        """DISARMED -> ARMED; the calling thread becomes the one that sends the Heartbeats."""
        self.take_heartbeat()
        # The device answers BUSY for its first ~17 ms while it calibrates the current-sense
        # zero with the bridge off: wait and ask again.
        deadline = self.clock.now_s() + self.busy_timeout_s
        while True:
            try:
                self.command(M.Arm())
                return
            except CommandRefused as exc:
                if exc.code != M.ErrorCode.BUSY or self.clock.now_s() >= deadline:
                    raise
                self.wait(0.01)

    def disarm(self) -> None:
        self.command(M.Disarm())

    def start(self, cycles: int) -> None:
        """ARMED/HOLD -> RUNNING for ``cycles``; the calling thread becomes the heartbeat sender."""
        if not 1 <= int(cycles) <= 0xFFFF:
            raise FivebarError(f"cycles must be 1..65535, got {cycles}")
        self.take_heartbeat()
        self.rebuilder.started(int(cycles))
        self.command(M.Start(cycles=int(cycles)))

    def stop(self) -> None:
        self.command(M.Stop())

    def estop(self) -> None:
        self.command(M.EStop())

    def clear_fault(self) -> None:
        self.command(M.ClearFault())

    def link_configure(self, baud: int | None = None, debug: bool = False) -> int:
        """Set the device's baud (250000, 500000 or 1000000; None keeps it) and the debug stream
        (its full per-tick Telemetry, 1 Mbaud only), then reconnect at the new rate.  The device
        stores the baud in its EEPROM.  Returns the baud in use."""
        if baud is not None and int(baud) not in BAUDS:
            raise FivebarError(f"baud must be one of {', '.join(str(b) for b in BAUDS)}, got {baud}")
        self.command(M.LinkConfigure(baud=int(baud or 0), debug=1 if debug else 0))
        self.link_debug = bool(debug)
        now = int(self.info.baud) if self.info else DEFAULT_BAUD
        if baud is not None and int(baud) != now:
            set_baud = getattr(self._transport, "set_baud", None)
            if set_baud is None:
                raise FivebarError("this transport cannot change its baud")
            # the device switches once its Ack has left; bytes in flight meanwhile are garbage
            self.wait(0.01)
            set_baud(int(baud))
            self._transport.reset_input()
            self._skip_partial = True
            self._identify(self.connect_timeout_s)
        return int(self.info.baud) if self.info else int(baud or now)

    def read_trajectory(self) -> dict[str, Any]:
        """Read the device's active trajectory back (TrajRead) and hand it to the setpoint rebuilder.

        Returns ``{"traj": FixedTrajectory, "crc16", "segments", "run_tick", "run_cycles"}``;
        LinkError if the blob read back does not match its CRC."""
        from ..planning.fixedpoint import FixedTrajectory, crc16_ccitt_false

        blob = b""
        info: Any = None
        while True:
            _, d = self.command(M.TrajRead(offset=len(blob)), reply=M.TrajData)
            if d is None or d.offset != len(blob):
                raise LinkError("device acknowledged TrajRead without the matching TrajData")
            info = d
            blob += d.data
            if len(blob) >= d.total_bytes or not d.data:
                break
        if len(blob) != info.total_bytes or crc16_ccitt_false(blob) != info.crc16:
            raise LinkError(f"trajectory read back is {len(blob)} of {info.total_bytes} B or fails its "
                            f"CRC 0x{info.crc16:04X}")
        traj = FixedTrajectory(unpack_segments(blob))
        self.rebuilder.set_trajectory(traj)
        self.rebuilder.set_run(info.run_tick, info.run_cycles)
        return {"traj": traj, "crc16": info.crc16, "segments": info.n_segments,
                "run_tick": info.run_tick, "run_cycles": info.run_cycles}

    def status(self) -> dict[str, Any]:
        """GetStatus as a dict, with ``state`` and ``fault`` as names."""
        _, st = self.command(M.GetStatus(), reply=M.Status)
        if st is None:
            raise LinkError("device acknowledged GetStatus without sending a Status")
        d = st.to_dict()
        d["state_id"] = st.state
        d["state"] = state_name(st.state)
        d["fault_bits"] = st.fault
        d["fault"] = fault_names(st.fault)
        d["flags_names"] = [f.name for f in M.Flags if st.flags & f]
        return d

    # -- waiting ---------------------------------------------------------------------------
    def wait(self, duration_s: float) -> None:
        """Let ``duration_s`` of the clock pass while handling frames (and heartbeats)."""
        end = self.clock.now_s() + duration_s
        while self.clock.now_s() < end:
            self.poll(min(0.02, end - self.clock.now_s()))

    def wait_state(self, states: set[int] | int, timeout_s: float) -> int:
        """Wait until the device reports one of ``states``; raises DeviceFault on FAULT."""
        want = {states} if isinstance(states, int) else set(states)
        end = self.clock.now_s() + timeout_s
        while True:
            if self.state in want:
                return int(self.state)
            if self.state == M.State.FAULT and M.State.FAULT not in want:
                bits = self.last_telemetry.fault if self.last_telemetry else 0
                raise DeviceFault(f"device fault: {','.join(fault_names(bits)) or 'unknown'}")
            if self.clock.now_s() >= end:
                raise LinkError(f"device did not reach {[state_name(s) for s in want]} within "
                                f"{timeout_s:g} s (state {state_name(self.state or 0)})")
            self.poll(0.02)

    def iter_telemetry(self, duration_s: float | None = None) -> Iterator[M.Telemetry]:
        """Yield telemetry frames as they arrive (needs ``keep_telemetry``), for ``duration_s``."""
        if not self._keep:
            raise FivebarError("iter_telemetry needs Device(..., keep_telemetry=N)")
        end = None if duration_s is None else self.clock.now_s() + duration_s
        while end is None or self.clock.now_s() < end:
            self.poll(0.02)
            while self.telemetry_buffer:
                yield self.telemetry_buffer.popleft()[0]

    def drain(self, quiet_s: float = 0.05, max_s: float = 2.0) -> int:
        """Read what is still in flight (real time, without stepping a lockstep clock)."""
        n = 0
        end = time.monotonic() + max_s
        while time.monotonic() < end:
            data = self._transport.read(quiet_s)
            if not data:
                break
            data = self._after_discard(data)
            now_ns = time.time_ns()
            for frame in self._decoder.feed(data):
                n += 1
                self._dispatch(frame.id, frame.seq, frame.payload, now_ns)
        return n

    @property
    def decoder(self) -> Any:
        return self._decoder

    def link_counters(self) -> dict[str, Any]:
        """Host link counters plus the frame decoder's and the transport's byte counts."""
        d = self.stats.to_dict()
        d["rx_bad_frames"] = _bad_frames(self._decoder)
        d["bytes_in"] = self._transport.bytes_in
        d["bytes_out"] = self._transport.bytes_out
        return d

    def close(self) -> None:
        self.stop_heartbeat_thread()
        self._transport.close()

    def __enter__(self) -> "Device":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: The real-time priority the heartbeat thread asks for (SCHED_FIFO, 1..99): low, above every
#: ordinary process.  The thread sleeps but for one write per period, so it cannot starve anyone.
HEARTBEAT_RT_PRIORITY = 10


def _raise_thread_priority() -> str:
    """Ask for SCHED_FIFO for the calling thread (Linux: pid 0 is the calling thread); returns
    what it runs with.  Refused without CAP_SYS_NICE or an RLIMIT_RTPRIO grant: then the thread
    stays at the ordinary priority, and a loaded machine can delay it (docs/console.md)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(HEARTBEAT_RT_PRIORITY))
        return f"SCHED_FIFO {HEARTBEAT_RT_PRIORITY}"
    except (AttributeError, OSError) as exc:
        return f"ordinary ({type(exc).__name__}: real-time priority not permitted)"


def _enum_name(enum: Any, value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return str(value)


def _bad_frames(decoder: Any) -> int:
    for name in ("bad_frames", "errors", "dropped"):
        v = getattr(decoder, name, None)
        if isinstance(v, int):
            return v
    return 0
