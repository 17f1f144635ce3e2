"""A device on the wall clock for the link's and the console's threading tests."""

from __future__ import annotations

import threading
import time

from fivebar_host.protocol import framing
from fivebar_host.protocol import messages as M


class WallFake:
    """A device on the wall clock: answers Identify and every command, stamps Heartbeats."""

    url = "wallfake://device"

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._out = bytearray()
        self._dec = framing.FrameDecoder()
        self.heartbeats_s: list[float] = []
        self.received: list[tuple[str, float]] = []
        self.bad_frames = 0
        self.bytes_in = 0
        self.bytes_out = 0

    def write(self, data: bytes) -> None:
        now = time.monotonic()
        self.bytes_out += len(data)
        for fr in self._dec.feed(data):
            try:
                msg = M.decode_payload(fr.id, fr.payload)
            except M.ProtocolError:
                self.bad_frames += 1
                continue
            self.received.append((msg.NAME, now))
            if isinstance(msg, M.Heartbeat):
                self.heartbeats_s.append(now)
            if isinstance(msg, M.Identify):
                self._emit(M.IdentifyReply(fw_version=0x00010002, schema_hash=M.SCHEMA_HASH, board=0,
                                           tick_hz=1000, max_segments=16, max_payload=96, baud=1000000,
                                           reset_cause=1), fr.seq)
            self._emit(M.Ack(cmd_id=fr.id, cmd_seq=fr.seq, result=M.ErrorCode.OK), fr.seq)

    def _emit(self, msg, seq: int) -> None:
        with self._lock:
            self._out += framing.encode_frame(msg.ID, seq, msg.pack())

    def read(self, timeout_s: float = 0.0) -> bytes:
        end = time.monotonic() + timeout_s
        while True:
            with self._lock:
                data, self._out = bytes(self._out), bytearray()
            if data or time.monotonic() >= end:
                self.bytes_in += len(data)
                return data
            time.sleep(0.001)

    def reset_input(self) -> None:
        with self._lock:
            self._out.clear()

    def close(self) -> None:
        pass
