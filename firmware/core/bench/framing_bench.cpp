// The frame layer on the ATmega328P, byte for byte and cycle for cycle (simavr, no
// interrupts, TCNT1 at F_CPU).  Built and run by bench/bench_framing.py, which generates
// framing_bench_cases.h: kCases (PROGMEM) = per case id, seq, len, cap_slack, payload bytes,
// and kCrcData (PROGMEM) = per CRC case len, bytes.  For every case the program prints the
// cycles and the bytes frame_encode wrote, and what a FrameDecoder makes of them; for every
// CRC case the CRC.  The Python side compares all of it with its own implementation.
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <avr/sleep.h>
#include <stdio.h>
#include <string.h>

#include "avr_bare_console.h"
#include "fivebar/framing.h"

#include "framing_bench_cases.h"

using namespace fivebar;


// One call, not inlined into the timing, so every case times the same code.
__attribute__((noinline)) static uint16_t encode(uint8_t id, uint8_t seq, const uint8_t* p, uint16_t n,
                                                 uint8_t* o, uint16_t cap) {
  return frame_encode(id, seq, p, n, o, cap);
}

static void print_hex(char tag, uint16_t k, const uint8_t* p, uint16_t n) {
  // short lines: simavr's console buffers a line of limited length
  for (uint16_t i = 0; i < n; i += 32) {
    printf("%c %u %u ", tag, k, i);
    for (uint16_t j = i; j < n && j < i + 32; ++j) printf("%02x", p[j]);
    printf("\n");
  }
}

static FrameDecoder dec;  // static: its constructor runs once at start-up on the native side

int main() {
  bare_console_init();
  static uint8_t payload[256];
  static uint8_t buf[proto::MAX_WIRE + 8];
  uint16_t at = 0;
  for (uint16_t k = 0; k < kNumCases; ++k) {
    const uint8_t id = pgm_read_byte(&kCases[at]);
    const uint8_t seq = pgm_read_byte(&kCases[at + 1]);
    const uint8_t len = pgm_read_byte(&kCases[at + 2]);
    const int8_t slack = (int8_t)pgm_read_byte(&kCases[at + 3]);  // cap = len + 6 + slack
    at += 4;
    for (uint8_t i = 0; i < len; ++i) payload[i] = pgm_read_byte(&kCases[at + i]);
    at += len;
    memset(buf, 0xA5, sizeof(buf));
    const uint16_t cap = (uint16_t)(len + 6 + slack);
    cli();
    const uint16_t t0 = TCNT1;
    const uint16_t n = encode(id, seq, payload, len, buf, cap);
    const uint16_t t1 = TCNT1;
    printf("F %u %u %u\n", k, n, (uint16_t)(t1 - t0));
    // the bytes written, plus one beyond (it must be untouched: 0xA5)
    print_hex('H', k, buf, n ? (uint16_t)(n + 1) : 0);
    if (n) {
      uint8_t good = 0;
      for (uint16_t i = 0; i < n; ++i) good = dec.feed(buf[i]) ? 1 : good;
      printf("D %u %u %u %u %u\n", k, good, good ? dec.id() : 0, good ? dec.seq() : 0,
             good ? dec.len() : 0);
      if (good) print_hex('P', k, dec.payload(), dec.len());
    }
  }
  at = 0;
  for (uint16_t k = 0; k < kNumCrc; ++k) {
    const uint16_t len = pgm_read_word(&kCrcData[at]);
    at += 2;
    for (uint16_t i = 0; i < len; ++i) payload[i] = pgm_read_byte(&kCrcData[at + i]);
    at += len;
    const uint16_t half = (uint16_t)(len / 2);  // and continued from a first part, as store.cpp does
    printf("C %u %u %u\n", k, crc16_ccitt(payload, len),
           crc16_ccitt(payload + half, (uint16_t)(len - half), crc16_ccitt(payload, half)));
  }
  printf("done\n");
  bare_exit();
}
