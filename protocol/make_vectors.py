#!/usr/bin/env python3
"""Write protocol/vectors.json, the shared test vectors of the Python and C++ codecs.

Independent of the code under test on purpose: payloads are packed here with explicit
``struct`` formats written from the message table of docs/architecture.md, frames are
built with the ``cobs`` package and ``binascii.crc_hqx`` (CRC-16/CCITT-FALSE), the CRC
values are the published catalogue values, and the COBS cases are the examples of the
COBS paper/Wikipedia article.  Nothing here imports fivebar_host.

    python3 protocol/make_vectors.py && python3 protocol/generate.py
"""

from __future__ import annotations

import binascii
import json
import struct
import sys
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as the tomli package
    import tomli as tomllib  # type: ignore[no-redef]
from pathlib import Path

from cobs import cobs

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "protocol"))
import generate  # noqa: E402  (only for the schema hash, recorded so a stale vector file is noticed)


def frame(msg_id: int, seq: int, payload: bytes) -> bytes:
    body = bytes((msg_id, seq)) + payload
    return cobs.encode(body + binascii.crc_hqx(body, 0xFFFF).to_bytes(2, "little")) + b"\x00"


def main() -> None:
    with open(ROOT / "protocol" / "schema.toml", "rb") as fh:
        h = generate.schema_hash(tomllib.load(fh))

    # CRC-16/CCITT-FALSE catalogue values (init 0xFFFF: the empty string gives the init value).
    crc = [
        {"name": "empty", "data_hex": "", "crc": "0xFFFF"},
        {"name": "A", "data_hex": b"A".hex(), "crc": "0xB915"},
        {"name": "check 123456789", "data_hex": b"123456789".hex(), "crc": "0x29B1"},
        {"name": "256 x A", "data_hex": (b"A" * 256).hex(), "crc": "0xEA0B"},
    ]

    seq254 = bytes(range(1, 255))            # 01..FE
    cobs_cases = [
        ("empty", b"", b"\x01"),
        ("one zero", b"\x00", b"\x01\x01"),
        ("two zeros", b"\x00\x00", b"\x01\x01\x01"),
        ("zero data zero", b"\x00\x11\x00", b"\x01\x02\x11\x01"),
        ("zero inside", b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        ("no zero", b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
        ("trailing zeros", b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
        ("254 non-zero", seq254, b"\xff" + seq254),
        ("zero then 254", b"\x00" + seq254, b"\x01\xff" + seq254),
        ("255 non-zero", seq254 + b"\xff", b"\xff" + seq254 + b"\x02\xff"),
        ("254 then zero", bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
        ("253 zero 1", bytes(range(3, 256)) + b"\x00\x01", b"\xfe" + bytes(range(3, 256)) + b"\x02\x01"),
    ]
    for name, raw, enc in cobs_cases:       # the examples must agree with the package
        assert cobs.encode(raw) == enc, name

    # Messages: fields, and the payload packed by hand from the architecture table.
    tel = dict(tick=123456, state=2, flags=0x8F, sp=[65536 * 100 + 32768, -65536 * 250], pos=[100, -250],
               pwm=[512, -1024], accel=[-16384, 0, 16384], gyro=[131, -131, 0], imu_tick=0xE240,
               fault=(1 << 11) | (1 << 14), current_mA=[1999, -32768])
    tel_payload = struct.pack("<IBB2i2i2h3h3hHH2h", tel["tick"], tel["state"], tel["flags"], *tel["sp"],
                              *tel["pos"], *tel["pwm"], *tel["accel"], *tel["gyro"], tel["imu_tick"],
                              tel["fault"], *tel["current_mA"])
    cfg = dict(kp=[2560, 2304], ki=[16, 8], kd=[512, 65535], kff=[256, 34400], i_limit=[65536, 1 << 20],
               pwm_limit=[900, 1024], soft_min=[-2000, -2147483648], soft_max=[2000, 2147483647],
               vel_limit=[6000, 65535], ferr_limit=[200, 150], enc_sign=[1, -1], motor_sign=[-1, 1],
               zero_offset=[0, -123], counts_per_rev_milli=1632672, heartbeat_timeout_ms=500,
               start_tolerance=20, gravity_ff=1, stall_travel=[3, 127], hold_error=[8, 255])
    cfg_payload = (struct.pack("<2h2h2H2H", *cfg["kp"], *cfg["ki"], *cfg["kd"], *cfg["kff"])
                   + struct.pack("<2i2h2i2i", *cfg["i_limit"], *cfg["pwm_limit"], *cfg["soft_min"],
                                 *cfg["soft_max"])
                   + struct.pack("<2H2H2b2b2i", *cfg["vel_limit"], *cfg["ferr_limit"], *cfg["enc_sign"],
                                 *cfg["motor_sign"], *cfg["zero_offset"])
                   + struct.pack("<IHHB", cfg["counts_per_rev_milli"], cfg["heartbeat_timeout_ms"],
                                 cfg["start_tolerance"], cfg["gravity_ff"])
                   + struct.pack("<2B2B", *cfg["stall_travel"], *cfg["hold_error"]))
    ident_reply = dict(fw_version=0x00010002, schema_hash=h, board=0, tick_hz=1000, max_segments=16,
                       max_payload=96, baud=1000000, reset_cause=1)
    chunk_data = bytes([0, 0, 1, 0, 0, 0, 0xFF, 0]) + bytes(40)
    status = dict(tick=4000000000, state=4, fault=(1 << 2) | (1 << 10), fault_joint=1, flags=0x0107,
                  zeroed=1, traj_valid=1, cycle=3, segment=2, overruns=0, tick_cycles_max=9000,
                  tick_cycles_mean=4500, rx_bad_frames=7, tx_dropped=65535, imu_errors=1, pos=[-5, 5],
                  traj_crc16=0xC0DE, traj_segments=4, current_mA=[-4001, 32767], sense_offset=[2, 1023],
                  thermal_pct=[99, 255])
    messages = [
        ("Identify", 0x01, 0, {"host_schema_hash": h}, struct.pack("<I", h)),
        ("Configure", 0x02, 1, cfg, cfg_payload),
        ("Zero", 0x03, 2, {}, b""),
        ("TrajBegin", 0x04, 3, {"n_segments": 4, "total_bytes": 296, "crc16": 0xBEEF},
         struct.pack("<BHH", 4, 296, 0xBEEF)),
        ("TrajChunk", 0x05, 4, {"offset": 48, "data": chunk_data.hex()}, struct.pack("<H", 48) + chunk_data),
        ("TrajChunk", 0x05, 5, {"offset": 0, "data": ""}, struct.pack("<H", 0)),
        ("Start", 0x09, 255, {"cycles": 4}, struct.pack("<H", 4)),
        ("EStop", 0x0B, 0, {}, b""),
        ("Heartbeat", 0x0D, 17, {"host_time_ms": 0xDEADBEEF}, struct.pack("<I", 0xDEADBEEF)),
        ("IdentifyReply", 0x81, 0, ident_reply,
         struct.pack("<IIBHBHIB", *ident_reply.values())),
        ("Ack", 0x82, 9, {"cmd_id": 0x05, "cmd_seq": 4, "result": 7, "detail": 0x1234},
         struct.pack("<BBBH", 5, 4, 7, 0x1234)),
        ("Status", 0x83, 10, status,
         struct.pack("<IBIBHBBHBHHHHHH2iHB2h2H2B",
                     *[v for k, v in status.items()
                       if k not in ("pos", "traj_crc16", "traj_segments", "current_mA", "sense_offset", "thermal_pct")],
                     *status["pos"], status["traj_crc16"], status["traj_segments"], *status["current_mA"],
                     *status["sense_offset"], *status["thermal_pct"])),
        ("Telemetry", 0x84, 200, tel, tel_payload),
        ("Event", 0x85, 11, {"tick": 77, "kind": 2, "state": 4, "fault": 4, "joint": 0, "value": -321},
         struct.pack("<IBBIBi", 77, 2, 4, 4, 0, -321)),
        ("Text", 0x86, 12, {"level": 1, "text": b"fivebar 1.2 ready".hex()}, b"\x01fivebar 1.2 ready"),
    ]
    msg_vectors = [{"name": n, "id": i, "seq": s, "fields": f, "payload_hex": p.hex(),
                    "frame_hex": frame(i, s, p).hex()} for n, i, s, f, p in messages]

    # Streams: byte strings with their expected good frames and counters, by construction.
    def good(i: int, s: int, p: bytes) -> dict:
        return {"id": i, "seq": s, "payload_hex": p.hex()}

    hb = struct.pack("<I", 0x11223344)            # no zero byte: the frame is one COBS block
    f_hb = frame(0x0D, 1, hb)
    f_hb2 = frame(0x0D, 2, hb)
    bad_crc = bytearray(f_hb2)
    bad_crc[-3] ^= 0x01                           # flip a bit of the CRC's high byte
    max_pl = bytes(range(1, 97))                  # 96 B, no zeros: 101 encoded bytes
    over_pl = bytes(range(1, 98))                 # 97 B: 102 encoded bytes > MAX_ENCODED
    big_raw = bytes([0x12, 0x34]) + over_pl
    big_frame = cobs.encode(big_raw + binascii.crc_hqx(big_raw, 0xFFFF).to_bytes(2, "little")) + b"\x00"
    zeros_pl = bytes(48)
    C0 = {"crc_errors": 0, "cobs_errors": 0, "oversize": 0, "runts": 0}

    def ctr(**kw: int) -> dict:
        return {**C0, **kw}

    streams = [
        ("two good frames", f_hb + f_hb2, [good(0x0D, 1, hb), good(0x0D, 2, hb)], ctr()),
        ("idle delimiters", b"\x00\x00\x00" + f_hb + b"\x00\x00", [good(0x0D, 1, hb)], ctr()),
        ("bad crc between good", f_hb + bytes(bad_crc) + f_hb, [good(0x0D, 1, hb)] * 2, ctr(crc_errors=1)),
        ("truncated frame", f_hb[:5] + b"\x00" + f_hb2, [good(0x0D, 2, hb)], ctr(cobs_errors=1)),
        ("ascii garbage", b"hello world\x00" + f_hb, [good(0x0D, 1, hb)], ctr(cobs_errors=1)),
        ("runts", b"\x01\x00\x02\x41\x00\x04\x01\x02\x03\x00" + f_hb, [good(0x0D, 1, hb)], ctr(runts=3)),
        ("oversize garbage", b"\x55" * 300 + b"\x00" + f_hb, [good(0x0D, 1, hb)], ctr(oversize=1)),
        ("max payload", frame(0x42, 7, max_pl), [good(0x42, 7, max_pl)], ctr()),
        ("one byte over max", big_frame + f_hb, [good(0x0D, 1, hb)], ctr(oversize=1)),
        ("zeros payload", frame(0x05, 3, zeros_pl), [good(0x05, 3, zeros_pl)], ctr()),
        ("no leading delimiter, partial tail", f_hb + f_hb2[:4], [good(0x0D, 1, hb)], ctr()),
    ]
    stream_vectors = [{"name": n, "stream_hex": b.hex(), "frames": fr, "counters": c} for n, b, fr, c in streams]

    doc = {
        "format": "fivebar-protocol-vectors", "version": 1,
        "schema_hash": f"0x{h:08X}",
        "notes": "crc: CRC-16/CCITT-FALSE; cobs: raw <-> encoded (no delimiter); messages: fields -> "
                 "payload -> frame (with delimiter); streams: bytes fed to a FrameDecoder -> good frames "
                 "and counters (frames not listed are dropped). Written by protocol/make_vectors.py.",
        "crc": crc,
        "cobs": [{"name": n, "raw_hex": r.hex(), "enc_hex": e.hex()} for n, r, e in cobs_cases],
        "messages": msg_vectors,
        "streams": stream_vectors,
    }
    (ROOT / "protocol" / "vectors.json").write_text(json.dumps(doc, indent=1) + "\n")
    print("wrote protocol/vectors.json")


if __name__ == "__main__":
    main()
