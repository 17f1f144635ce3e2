#!/usr/bin/env python3
"""One broken instruction per AVR asm routine: its vector test must fail.

Each mutant below changes one instruction of one routine of the AVR port (firmware/hal/avr),
runs the routine's simavr vector test, and restores the file (also on Ctrl-C).  A mutant
that the test does not kill is a test that guards nothing:

    python3 bench/bench_asm_mutants.py --json      # all (~3 min)
    python3 bench/bench_asm_mutants.py pid_update  # one

Exit status 1 when a mutant survives.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PORT = "firmware/hal/avr/"

# name: (file, the exact text, its replacement, what breaks, the tests that must fail)
MUTANTS: dict[str, tuple[str, str, str, str, list[str]]] = {
    "pid_update": (PORT + "asm_pid.cpp", '"sbc %D[u], %[z]\\n\\t"  // carry = the partial\'s sign',
                   '"adc %D[u], %[z]\\n\\t"  // carry = the partial\'s sign',
                   "kff * vsp: the sign of a partial product (sbc -> adc)", ["tests/test_pid_avr.py"]),
    "supervisor_still": (PORT + "asm_supervisor.cpp", '"cpi %[k], 0xFF\\n\\t"', '"cpi %[k], 0xFE\\n\\t"',
                         "ticks-still saturates at 254, not 255 (cpi)", ["tests/test_supervisor_avr.py"]),
    "supervisor_soft_min": (PORT + "asm_supervisor.cpp", '"brge 61f\\n\\t" "ori %[f], 4\\n"',
                            '"brge 61f\\n\\t" "ori %[f], 0\\n"', "soft_min never flags (ori 4 -> 0)",
                            ["tests/test_supervisor_avr.py"]),
    "supervisor_travel_joint": (PORT + "asm_supervisor.cpp", '"sbrc %[j], 0\\n\\t" "sbiw r28, 1\\n\\t"',
                                '"sbrc %[j], 0\\n\\t" "sbiw r28, 0\\n\\t"',
                                "joint 1 reads the wrong Configure stall_travel (sbiw 1 -> 0)",
                                ["tests/test_supervisor_avr.py"]),
    "supervisor_travel_edge": (PORT + "asm_supervisor.cpp", '"cpi %C[a], 1\\n\\t"', '"cpi %C[a], 0\\n\\t"',
                               "a travel of exactly -stall_travel counts is not flagged (cpi 1 -> 0)",
                               ["tests/test_supervisor_avr.py"]),
    "player_advance": (PORT + "asm_player.cpp",
                       '"2:\\n\\t"\n      "ld __tmp_reg__, Z+\\n\\t" "ld r25, X\\n\\t" "add r25',
                       '"2:\\n\\t"\n      "ld __tmp_reg__, Z+\\n\\t" "ld r25, X\\n\\t" "adc r25',
                       "d1 += d2 .. d4 += d5 start with a stale carry (add -> adc)", ["tests/test_player_avr.py"]),
    "player_load": (PORT + "fivebar_port.h", '".if \\\\signs\\n\\t" "lsl r24\\n\\t"',
                    '".if \\\\signs\\n\\t" "lsr r24\\n\\t"', "segment load: no sign extension (lsl -> lsr)",
                    ["tests/test_port_kernels_avr.py", "tests/test_player_avr.py"]),
    "stop_decay": (PORT + "fivebar_port.h", '"asr r25\\n\\t" "ror r24\\n\\t" "ror r23\\n\\t"',
                   '"lsr r25\\n\\t" "ror r24\\n\\t" "ror r23\\n\\t"',
                   "controlled stop: logical shift of a negative speed (asr -> lsr)",
                   ["tests/test_port_kernels_avr.py", "tests/test_player_avr.py"]),
    "add64": (PORT + "fivebar_port.h",
              '"ld __tmp_reg__, Z+\\n\\t" "ld r25, X\\n\\t" "adc r25, __tmp_reg__\\n\\t" "st X+, r25\\n\\t"\n'
              '      ".endr\\n\\t"\n      : "+x"(a), "+z"(b)',
              '"ld __tmp_reg__, Z+\\n\\t" "ld r25, X\\n\\t" "add r25, __tmp_reg__\\n\\t" "st X+, r25\\n\\t"\n'
              '      ".endr\\n\\t"\n      : "+x"(a), "+z"(b)',
              "add64_to drops the carry between bytes (adc -> add)",
              ["tests/test_port_kernels_avr.py", "tests/test_player_avr.py"]),
    "crc_step": (PORT + "fivebar_port.h", '"andi " H ", 0xF0\\n\\t"', '"andi " H ", 0xE0\\n\\t"',
                 "CRC step: (y << 4) masked wrong (andi 0xF0 -> 0xE0)",
                 ["tests/test_port_kernels_avr.py", "tests/test_avr_framing.py"]),
    "frame_encode": (PORT + "asm_framing.cpp", '"inc %[b]\\n\\t"\n      "st -Y, %[b]\\n\\t"',
                     '"dec %[b]\\n\\t"\n      "st -Y, %[b]\\n\\t"', "the last COBS block's code (inc -> dec)",
                     ["tests/test_avr_framing.py"]),
    "copy_words": (PORT + "fivebar_port.h",
                   '"ld __tmp_reg__, Z+\\n\\t" "st X+, __tmp_reg__\\n\\t"\n      "dec %[n]\\n\\t"',
                   '"ld __tmp_reg__, Z\\n\\t" "st X+, __tmp_reg__\\n\\t"\n      "dec %[n]\\n\\t"',
                   "copy_words repeats a byte (ld Z+ -> ld Z)", ["tests/test_port_kernels_avr.py"]),
    "be16_words": (PORT + "fivebar_port.h", '"st X+, r25\\n\\t" "st X+, r24\\n\\t"',
                   '"st X+, r24\\n\\t" "st X+, r24\\n\\t"', "be16_words stores the low byte twice",
                   ["tests/test_port_kernels_avr.py"]),
    "encoder_isr": (PORT + "hal_avr.cpp", '"brcs 5f\\n\\t"\n      "rjmp 10f\\n"', '"rjmp 5f\\n\\t"\n      "rjmp 10f\\n"',
                    "encoder 0 counting up never carries past its low byte (brcs -> rjmp)",
                    ["tests/test_avr_encoder_isr.py"]),
    "udre_isr": (PORT + "hal_avr.cpp", '"inc r31\\n\\t"\n      "andi r31, %[mask]\\n\\t"',
                 '"subi r31, 0xFE\\n\\t"\n      "andi r31, %[mask]\\n\\t"',
                 "UART vector: the tail steps by 2 (inc -> subi 0xFE)", ["tests/test_avr_uart_tx.py"]),
    "copy_bytes": (PORT + "hal_avr.cpp", '"sbrs %[k], 0\\n\\t"', '"sbrc %[k], 0\\n\\t"',
                   "serial_write's copy: odd and even counts swapped (sbrs -> sbrc)", ["tests/test_avr_uart_tx.py"]),
    "twi_isr": (PORT + "hal_avr.cpp", '"inc r24\\n\\t"\n      "sts %[i], r24\\n\\t"\n      "inc r24\\n\\t"             // ack',
                '"nop\\n\\t"\n      "sts %[i], r24\\n\\t"\n      "inc r24\\n\\t"             // ack',
                "TWI vector: a received byte does not advance the index (inc -> nop)",
                ["tests/test_simavr.py::test_real_elf_samples_the_imu_every_tick[uno]"]),
    "tick_vector": (PORT + "hal_avr.cpp", '"sei\\n\\t"\n      "jmp fivebar_tick_body', '"nop\\n\\t"\n      "jmp fivebar_tick_body',
                    "the tick vector leaves interrupts off: no encoder edge nests in the tick (sei -> nop)",
                    ["tests/test_simavr.py::test_no_watchdog_reset_when_armed_with_the_encoders_spinning[uno]"]),
    "idle": (PORT + "hal_avr.cpp", '"cbi %[gpior], 0\\n\\t"   // WORK_CLEAR()',
             '"nop\\n\\t"   // WORK_CLEAR()', "the idle loop never clears its work flag (cbi -> nop)",
             ["tests/test_avr_idle.py"]),
}


def run_one(name: str) -> dict[str, Any]:
    """Apply one mutant, run its tests, restore; ``killed`` when every listed test failed."""
    rel, old, new, what, tests = MUTANTS[name]
    path = ROOT / rel
    text = path.read_text()
    if text.count(old) != 1:
        raise SystemExit(f"bench_asm_mutants.py: error: mutant {name}: the text occurs "
                         f"{text.count(old)} times in {rel} (expected once)")
    results = {}
    t0 = time.monotonic()
    try:
        path.write_text(text.replace(old, new))
        for t in tests:
            p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", t],
                               cwd=ROOT, capture_output=True, text=True)
            results[t] = "failed" if p.returncode == 1 else ("passed" if p.returncode == 0 else f"error {p.returncode}")
    finally:
        path.write_text(text)
    return {"mutant": name, "file": rel, "change": what, "tests": results,
            "killed": all(r == "failed" for r in results.values()), "seconds": round(time.monotonic() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"mutants (default all: {', '.join(MUTANTS)})")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    bad = [n for n in args.names if n not in MUTANTS]
    if bad:
        print(f"bench_asm_mutants.py: error: unknown mutant {bad[0]} (have: {', '.join(MUTANTS)})", file=sys.stderr)
        return 2
    rows = []
    for n in args.names or list(MUTANTS):
        r = run_one(n)
        rows.append(r)
        if not args.json:
            print(f"{n:20s} {'killed' if r['killed'] else 'SURVIVED'}  {r['change']}  {r['tests']}", flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0 if all(r["killed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
