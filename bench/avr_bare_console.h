// Console and end of run of the bare ATmega328P programs that bench/_avr_bare.py builds
// and runs in simavr: stdout on USART0 (polled, at full speed) and TCNT1 counting CPU
// cycles; sleeping with interrupts off ends the simavr run.
#ifndef FIVEBAR_AVR_BARE_CONSOLE_H
#define FIVEBAR_AVR_BARE_CONSOLE_H
#if defined(__AVR__)
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdio.h>

static int bare_putc(char c, FILE*) {
  while (!(UCSR0A & (1 << UDRE0))) {}
  UDR0 = c;
  return 0;
}
static FILE bare_stdout;

static inline void bare_console_init() {
  UBRR0 = 0;
  UCSR0B = 1 << TXEN0;
  fdev_setup_stream(&bare_stdout, bare_putc, 0, _FDEV_SETUP_WRITE);
  stdout = &bare_stdout;
  TCCR1A = 0;
  TCCR1B = 1;  // clk/1: TCNT1 counts CPU cycles
}

[[noreturn]] static inline void bare_exit() {
  sleep_enable();
  cli();
  sleep_cpu();
  for (;;) {}
}
#endif
#endif  // FIVEBAR_AVR_BARE_CONSOLE_H
