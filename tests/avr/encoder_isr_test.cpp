// The Uno's encoder vector (firmware/hal/avr/hal_avr.cpp, hand-written) on simavr: the
// encoder pins are switched to outputs, so writing PORTD makes the pin-change interrupt
// fire as an encoder would.  tests/test_avr_encoder_isr.py generates encoder_isr_ops.h
// (kOps: per op the new Gray index of both encoders, 0..3 each) and checks the counts.
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <avr/sleep.h>
#include <stdio.h>
#include <util/delay.h>

#include "avr_bare_console.h"
#include "hal_avr.h"

#include "encoder_isr_ops.h"

extern "C" volatile int32_t fivebar_avr_enc[2];
extern "C" volatile uint8_t fivebar_avr_enc_err[2];
namespace fivebar {
void fw_tick() {}  // the HAL's tick calls it; the tick is never started here
}


int main() {
  fivebar_avr_init();  // pins, UART (1 Mbaud), encoder pin-change interrupt
  fdev_setup_stream(&bare_stdout, bare_putc, 0, _FDEV_SETUP_WRITE);  // (the HAL set the UART up)
  stdout = &bare_stdout;
  static const uint8_t kGray[4] = {0, 1, 3, 2};  // index -> line levels (A | B << 1)
  PORTD = (uint8_t)((PORTD & 0x0F) | (kGray[kStart0] << 4) | (kGray[kStart1] << 6));
  DDRD |= 0xF0;  // the encoder lines are ours now
  _delay_us(5);
  PCIFR = (1 << PCIF2);
  sei();
  uint16_t checkpoint = 0;
  for (uint16_t i = 0; i < kNumOps; ++i) {
    const uint8_t op = pgm_read_byte(&kOps[i]);
    if (op == 0xFF) {  // print the counts here
      cli();
      const int32_t c0 = fivebar_avr_enc[0], c1 = fivebar_avr_enc[1];
      sei();
      printf("E %u %ld %ld %u %u %u\n", checkpoint++, (long)c0, (long)c1, fivebar_avr_enc_err[0],
             fivebar_avr_enc_err[1], fivebar_avr_stats.enc_errors);
      continue;
    }
    PORTD = (uint8_t)((PORTD & 0x0F) | (kGray[op & 3] << 4) | (kGray[(op >> 2) & 3] << 6));
    _delay_us(8);  // the vector has run
  }
  printf("done\n");
  bare_exit();
}
