// AVR hardware layer (ATmega328P / ATmega2560 at 16 MHz): every function of
// fivebar/hal.h, plus the interrupt vectors and the boot-time set-up that
// main.cpp calls.  avr-libc only: no Arduino core, so no Timer0 millis() ISR
// steals cycles or adds latency in front of the encoder interrupts.
//
// Interrupt budget (why the encoders never lose an edge): the tick ISR runs
// with interrupts enabled (ISR_NOBLOCK), so the only things that can hold off
// the encoder vector are the other short vectors (UART RX/UDRE, TWI, e-stop,
// each < 100 cycles) and the few-cycle atomic sections below.  At the motors'
// top speed an encoder edge comes every ~2,000 cycles (see docs/avr.md).
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <string.h>
#include <util/delay.h>

#include "fivebar/hal.h"
#include "fivebar/port.h"  // FIVEBAR_PORT_*: this file's asm routines or their C references
#include "hal_avr.h"
#include "pins.h"

#ifndef FIVEBAR_BAUD
#define FIVEBAR_BAUD 250000UL  // the boot rate (protocol DEFAULT_BAUD); fw_init sets the stored one
#endif
#ifndef F_CPU
#error "F_CPU must be defined (16000000UL)"
#endif

namespace fivebar {
void fw_tick();  // firmware/core (declared again here so the HAL builds before the core's header exists)
}

// Ring sizes: powers of two, indices are uint8_t.  TX holds one full TelemetryBatch frame
// (100 B) plus an Ack.  RX: the host sends one command at a time (at most 83 B, Configure),
// and the main loop drains the ring between ticks; at 1 Mbaud a 0.5 ms tick lets ~50 bytes
// in, so the Uno's 64 B (RAM: docs/avr.md) still holds them.
#if defined(FIVEBAR_BOARD_UNO)
#define RX_SIZE 64
#else
#define RX_SIZE 128
#endif
#define TX_SIZE 128
#define CYCLES_PER_TICK (F_CPU / 1000UL)
#define I2C_TIMEOUT_TICKS 3  // a 14-byte MPU-6050 burst takes ~0.4 ms at 400 kHz

// Measurements the simavr harness reads by symbol name (see simavr/harness.cpp).
extern "C" {
__attribute__((used)) volatile fivebar_avr_stats_t fivebar_avr_stats;
// Raw x4 counts of both encoders (the harness compares them with the edges it drove).
__attribute__((used)) volatile int32_t fivebar_avr_enc[2];
// Impossible quadrature jumps per encoder (hal::encoder_errors; the sum is stats.enc_errors).
__attribute__((used)) volatile uint8_t fivebar_avr_enc_err[2];
}

namespace {

// ---- time -----------------------------------------------------------------
volatile uint16_t g_cycle_base;  // + CYCLES_PER_TICK per tick: cycles() = base + 64 TCNT0 (mod 2^16)
volatile uint8_t g_in_tick;      // re-entry guard of the tick ISR (grbl's busy flag)
uint8_t g_reset_cause;
// MCUSR as found at boot; .noinit because .bss is cleared after .init3.
uint8_t g_mcusr __attribute__((section(".noinit")));

// ---- encoders -------------------------------------------------------------
// The last sample of the encoder lines (ENC_PIN & ENC_MASK) is kept in GPIOR1: see ENC_VECT.

// ---- motors ---------------------------------------------------------------
volatile uint8_t g_motors_on;

// Both bridges off (the e-stop ISR, motors_enable(false), boot): EN/DIAG driven low, then
// PWM and direction low, so that both high and both low sides are off and the motors coast.
// Interrupts off or in an ISR.  (The e-stop ISR may land between the two byte writes of a
// motor_pwm() OCR1x write in the tick and spoil that value: harmless, EN/DIAG is low first.)
inline void bridges_off() {
  EN_PORT &= (uint8_t)~EN_MASK;
  EN_DDR |= EN_MASK;
  OCR1A = 0;
  OCR1B = 0;
  INA0_PORT &= ~(1 << INA0_BIT);
  INB0_PORT &= ~(1 << INB0_BIT);
  INA1_PORT &= ~(1 << INA1_BIT);
  INB1_PORT &= ~(1 << INB1_BIT);
  g_motors_on = 0;
}

// ---- serial ---------------------------------------------------------------
volatile uint8_t g_rx[RX_SIZE];
volatile uint8_t g_rx_head, g_rx_tail;  // head written by the ISR
volatile uint8_t g_tx[TX_SIZE];
volatile uint8_t g_tx_head;  // advanced by serial_write
// The TX tail, advanced by the UDRE vector ~48 times per tick, lives in GPIOR2: in/out
// (1 cycle) instead of lds/sts (2) there.
#define TX_TAIL GPIOR2
// Work for fw_poll(): set by the tick, by every received byte and when the TX ring runs
// empty.  Every other interrupt (a UART byte out every 10 us, TWI, encoders) wakes the
// CPU too, and then costs only this one test before it sleeps again.
// The flag is bit 0 of GPIOR0 (an I/O register): set with one `sbi` in the interrupts and
// tested with one `sbic` after each of the ~80 wake-ups per tick (fivebar_avr_idle).
#define WORK_SET() (GPIOR0 |= 1)

// ---- TWI ------------------------------------------------------------------
volatile uint8_t g_tw_status;
uint8_t g_tw_addr;
const uint8_t* g_tw_tx;
volatile uint8_t g_tw_ntx;
uint8_t* g_tw_rx;
uint8_t g_tw_nrx;
volatile uint8_t g_tw_i;
uint32_t g_tw_start_tick;

// Cycles since the tick's compare match, exact, from two timers that fivebar_avr_start()
// starts together: Timer0 (the tick: /64, TOP 249) gives 64 TCNT0 <= c < 64 TCNT0 + 64, and
// Timer2 (/1, CTC at TOP 127, no output, no interrupt) gives c mod 128 = TCNT2 (16,000 =
// 125 x 128, so the two stay in phase); so c = 64 TCNT0 + d with d = (TCNT2 - 64 TCNT0)
// mod 128, taken in -32..95 so that a skew of a few cycles between the two cannot move c
// by 128.  Interrupts off; ~13 cycles.
#define SINCE_TICK_SKEW 1  // TCNT2 is read this many cycles after TCNT0
__attribute__((always_inline)) inline uint16_t since_tick() {
  const uint8_t t0 = TCNT0;
  const uint8_t t2 = TCNT2;
  const uint16_t hi = (uint16_t)(t0 * (uint16_t)64);
  const uint8_t d = (uint8_t)((uint8_t)(t2 - (uint8_t)hi + (32 - SINCE_TICK_SKEW)) & 127);
  return (uint16_t)(hi + d - 32);
}

inline uint32_t ticks_now() {
  uint8_t s = SREG;
  cli();
  uint32_t t = fivebar_avr_stats.ticks;
  SREG = s;
  return t;
}

void twi_init() {
  // SDA/SCL pull-ups come from the MPU-6050 board (to 3.3 V): internal 5 V pull-ups off.
  TWI_PORT &= ~((1 << SDA_BIT) | (1 << SCL_BIT));
  TWSR = 0;                                     // prescaler 1
  TWBR = (uint8_t)((F_CPU / 400000UL - 16) / 2);  // 400 kHz fast mode
  TWCR = (1 << TWEN);
}

inline void twi_stop(uint8_t status) {
  TWCR = (1 << TWEN) | (1 << TWINT) | (1 << TWSTO);
  g_tw_status = status;
}

}  // namespace

// Reset cause: read MCUSR before anything else, then stop a watchdog that a
// watchdog reset leaves running at 15 ms.  Optiboot (Uno) clears MCUSR and
// passes its value in r2, which nothing touches before .init3.
extern "C" void fivebar_early_init() __attribute__((naked, used, section(".init3")));
extern "C" void fivebar_early_init() {
  uint8_t r2;
  asm volatile("mov %0, r2" : "=r"(r2));
  uint8_t m = MCUSR;
  MCUSR = 0;
  wdt_disable();
  if (m == 0) m = r2;
  g_mcusr = m;
}

// Paint the free RAM (end of .bss .. RAMEND) so that the stack's high-water mark can be
// read later (the simavr harness scans for the first overwritten byte).  .init3 runs
// with SP and r1 set and before .data/.bss are initialised, with nothing on the stack.
extern "C" uint8_t _end;
extern "C" void fivebar_paint_stack() __attribute__((naked, used, section(".init3")));
extern "C" void fivebar_paint_stack() {
  for (uint8_t* p = &_end; p <= (uint8_t*)RAMEND; ++p) *p = 0xC5;
}

// ---- interrupt vectors --------------------------------------------------------

// Tick: Timer0 CTC at exactly F_CPU / 64 / 250 (hardware reload, no drift).
// Interrupts are re-enabled at once (the encoders must never wait), but the UART's
// data-register-empty interrupt is held off while the tick runs: it fires every
// 160 cycles while telemetry streams and would otherwise stretch the tick by a third.
// The UART's own two-byte buffer keeps the line busy meanwhile; the TX ring resumes
// after the tick.
#if FIVEBAR_PORT_TICK_VECTOR
ISR(TIMER0_COMPA_vect, ISR_NAKED) {
  asm volatile(
      "push r24\n\t"
      "in r24, __SREG__\n\t"
      "push r24\n\t"
      "lds r24, %[ucsrb]\n\t"
      "andi r24, %[noudrie]\n\t"
      "sts %[ucsrb], r24\n\t"
      "pop r24\n\t"
      "out __SREG__, r24\n\t"
      "pop r24\n\t"
      "sei\n\t"
      "jmp fivebar_tick_body\n\t"
      :
      : [ucsrb] "n"(_SFR_MEM_ADDR(UCSR0B)), [noudrie] "n"(0xFF & ~(1 << UDRIE0)));
}
#else
// Reference: UDRIE off, interrupts on, the tick body (which saves what it uses again).
extern "C" void fivebar_tick_body();
ISR(TIMER0_COMPA_vect) {
  UCSR0B &= (uint8_t)~(1 << UDRIE0);
  sei();
  fivebar_tick_body();
}
#endif  // FIVEBAR_PORT_TICK_VECTOR


// ---- current sense ---------------------------------------------------------
// ADC with the AVCC reference, prescaler 128: 125 kHz, inside the 50-200 kHz of full 10-bit
// accuracy; a conversion is 13 ADC clocks = 104 us, its sample taken 1.5 clocks (12 us) in.
// current_adc_start() (the tick, right after its PWM write) starts joint 0's; this interrupt
// stores it and starts joint 1's (sampled ~116 us after the write); the second one stores
// that.  ~40 cycles each, twice a tick; the tick never waits on the ADC.
volatile uint16_t g_adc[2];
volatile uint8_t g_adc_next = 2;  // 0: joint 0's conversion runs, 1: joint 1's, 2: idle

ISR(ADC_vect) {
  const uint16_t v = ADC;
  if (g_adc_next == 0) {
    g_adc[0] = v;
    ADMUX = (1 << REFS0) | CS_ADC_CH1;
    ADCSRA |= (1 << ADSC);
    g_adc_next = 1;
  } else {
    g_adc[1] = v;
    g_adc_next = 2;
  }
}

static void adc_init() {
  CS_DIDR |= (1 << CS_ADC_CH0) | (1 << CS_ADC_CH1);  // no digital input buffers on the sense pins
  ADMUX = (1 << REFS0) | CS_ADC_CH0;
  ADCSRA = (1 << ADEN) | (1 << ADIE) | (1 << ADPS2) | (1 << ADPS1) | (1 << ADPS0);
}

// The tick proper (an ordinary interrupt handler entered from the vector above, with
// interrupts on).
extern "C" void fivebar_tick_body() __attribute__((signal, used));
extern "C" void fivebar_tick_body() {
  cli();
  uint16_t entry = since_tick();  // cycles since the compare match: the tick's latency
  sei();
  g_cycle_base += (uint16_t)CYCLES_PER_TICK;
  ++fivebar_avr_stats.ticks;
  WORK_SET();
  if (g_in_tick) {  // the previous tick is still running: count it, never nest
    ++fivebar_avr_stats.tick_reentries;
    return;  // the outer tick turns UDRIE back on
  }
  g_in_tick = 1;
  // Status LED: on while the motors are enabled, 1 Hz blink while off, 8 Hz while e-stopped.
  uint16_t ms = (uint16_t)fivebar_avr_stats.ticks;
  bool led = g_motors_on ? true : (ESTOP_PIN & (1 << ESTOP_BIT)) ? (ms & 64) : (ms & 512);
  if (led) LED_PORT |= (1 << LED_BIT); else LED_PORT &= ~(1 << LED_BIT);

  fivebar::fw_tick();

  cli();
  uint16_t end = since_tick();
  // UDRIE back on (no UART interrupt in between) if bytes wait in the ring, before the
  // statistics below: they need not hold the link up
  if (g_tx_head != TX_TAIL) UCSR0B |= (1 << UDRIE0);
  sei();
  volatile fivebar_avr_stats_t& s = fivebar_avr_stats;
  // end < entry: the tick ran past the next compare match (an overrun).
  uint16_t dur = end >= entry ? end : (uint16_t)(end + CYCLES_PER_TICK);
  if (dur < s.tick_cycles_min || s.tick_cycles_min == 0) s.tick_cycles_min = dur;
  if (dur > s.tick_cycles_max) s.tick_cycles_max = dur;
  s.tick_cycles_sum += dur;
  ++s.tick_count;
  if (entry < s.latency_min || s.tick_count == 1) s.latency_min = entry;
  if (entry > s.latency_max) s.latency_max = entry;
  s.tick_cycles_last = dur;
  g_in_tick = 0;
}

// Both encoders, x4 (up to ~15 edges per tick at the motors' top speed, so every cycle
// here counts).  Hand-written: avr-gcc's C handler saved 16 registers and indexed a table;
// this one saves SREG and three registers.  For one encoder with q = A | B << 1 (0, 1, 3, 2
// counts up): if exactly one of its lines changed, the step is +1 when the old A equals the
// new B, else -1; if both changed an edge was lost (counted, the count is left alone).
// The counts change by +-1 in the low byte and carry on only when it wraps (1 in 256).
// The previous port sample lives in GPIOR1 (in/out instead of lds/sts).
#define ENC_PREV GPIOR1
#if FIVEBAR_PORT_ENCODER_ISR
ISR(ENC_VECT, ISR_NAKED) {
  asm volatile(
      "push r24\n\t"
      "in r24, __SREG__\n\t"
      "push r24\n\t"
      "push r25\n\t"
      "push r30\n\t"
      "in r24, %[pin]\n\t"
      "andi r24, %[mask]\n\t"     // r24 = new lines
      "in r25, %[prev]\n\t"       // r25 = old lines
      "out %[prev], r24\n\t"
      "mov r30, r25\n\t"
      "eor r30, r24\n\t"
      "andi r30, %[m0]\n\t"
      "breq 5f\n\t"              // its lines did not change
      "cpi r30, %[m0]\n\t"
      "breq 3f\n\t"              // both changed: an edge was lost
      "mov r30, r25\n\t"
      "lsl r30\n\t"
      "eor r30, r24\n\t"          // bit B = old A ^ new B: 0 counts up
      "sbrc r30, %[b0]\n\t"
      "rjmp 2f\n\t"
      "lds r30, %[e0]\n\t"        // +1 as x - 0xFFFFFFFF: carry set = no wrap
      "subi r30, 0xFF\n\t"
      "sts %[e0], r30\n\t"
      "brcs 5f\n\t"
      "rjmp 10f\n"
      "2:\n\t"
      "lds r30, %[e0]\n\t"        // -1
      "subi r30, 1\n\t"
      "sts %[e0], r30\n\t"
      "brcc 5f\n\t"
      "rjmp 11f\n"
      "3:\n\t"
      "rjmp 12f\n"
      "5:\n\t"
      "mov r30, r25\n\t"
      "eor r30, r24\n\t"
      "andi r30, %[m1]\n\t"
      "breq 9f\n\t"              // its lines did not change
      "cpi r30, %[m1]\n\t"
      "breq 7f\n\t"              // both changed: an edge was lost
      "mov r30, r25\n\t"
      "lsl r30\n\t"
      "eor r30, r24\n\t"          // bit B = old A ^ new B: 0 counts up
      "sbrc r30, %[b1]\n\t"
      "rjmp 6f\n\t"
      "lds r30, %[e1]\n\t"        // +1 as x - 0xFFFFFFFF: carry set = no wrap
      "subi r30, 0xFF\n\t"
      "sts %[e1], r30\n\t"
      "brcs 9f\n\t"
      "rjmp 13f\n"
      "6:\n\t"
      "lds r30, %[e1]\n\t"        // -1
      "subi r30, 1\n\t"
      "sts %[e1], r30\n\t"
      "brcc 9f\n\t"
      "rjmp 14f\n"
      "7:\n\t"
      "rjmp 15f\n"
      "9:\n\t"
      "pop r30\n\t"
      "pop r25\n\t"
      "pop r24\n\t"
      "out __SREG__, r24\n\t"
      "pop r24\n\t"
      "reti\n"
      // rare paths, out of line (a carry past the low byte: 1 step in 256; a lost edge)
      "10:\n\t"                  // +1 carried out of the low byte (SREG.C clear)
      "lds r30, %[e0]+1\n\t"
      "sbci r30, 0xFF\n\t"
      "sts %[e0]+1, r30\n\t"
      "lds r30, %[e0]+2\n\t"
      "sbci r30, 0xFF\n\t"
      "sts %[e0]+2, r30\n\t"
      "lds r30, %[e0]+3\n\t"
      "sbci r30, 0xFF\n\t"
      "sts %[e0]+3, r30\n\t"
      "rjmp 5b\n"
      "11:\n\t"                  // -1 borrowed from the low byte (SREG.C set)
      "lds r30, %[e0]+1\n\t"
      "sbci r30, 0\n\t"
      "sts %[e0]+1, r30\n\t"
      "lds r30, %[e0]+2\n\t"
      "sbci r30, 0\n\t"
      "sts %[e0]+2, r30\n\t"
      "lds r30, %[e0]+3\n\t"
      "sbci r30, 0\n\t"
      "sts %[e0]+3, r30\n\t"
      "rjmp 5b\n"
      "12:\n\t"
      "lds r30, %[err0]\n\t"
      "inc r30\n\t"
      "sts %[err0], r30\n\t"
      "lds r30, %[errs]\n\t"
      "subi r30, 0xFF\n\t"
      "sts %[errs], r30\n\t"
      "lds r30, %[errs]+1\n\t"
      "sbci r30, 0xFF\n\t"
      "sts %[errs]+1, r30\n\t"
      "rjmp 5b\n"
      "13:\n\t"                  // +1 carried out of the low byte (SREG.C clear)
      "lds r30, %[e1]+1\n\t"
      "sbci r30, 0xFF\n\t"
      "sts %[e1]+1, r30\n\t"
      "lds r30, %[e1]+2\n\t"
      "sbci r30, 0xFF\n\t"
      "sts %[e1]+2, r30\n\t"
      "lds r30, %[e1]+3\n\t"
      "sbci r30, 0xFF\n\t"
      "sts %[e1]+3, r30\n\t"
      "rjmp 9b\n"
      "14:\n\t"                  // -1 borrowed from the low byte (SREG.C set)
      "lds r30, %[e1]+1\n\t"
      "sbci r30, 0\n\t"
      "sts %[e1]+1, r30\n\t"
      "lds r30, %[e1]+2\n\t"
      "sbci r30, 0\n\t"
      "sts %[e1]+2, r30\n\t"
      "lds r30, %[e1]+3\n\t"
      "sbci r30, 0\n\t"
      "sts %[e1]+3, r30\n\t"
      "rjmp 9b\n"
      "15:\n\t"
      "lds r30, %[err1]\n\t"
      "inc r30\n\t"
      "sts %[err1], r30\n\t"
      "lds r30, %[errs]\n\t"
      "subi r30, 0xFF\n\t"
      "sts %[errs], r30\n\t"
      "lds r30, %[errs]+1\n\t"
      "sbci r30, 0xFF\n\t"
      "sts %[errs]+1, r30\n\t"
      "rjmp 9b\n"
      :
      : [pin] "I"(_SFR_IO_ADDR(ENC_PIN)), [prev] "I"(_SFR_IO_ADDR(ENC_PREV)), [mask] "M"(ENC_MASK),
        [m0] "M"(3 << ENC_SHIFT), [m1] "M"(12 << ENC_SHIFT), [b0] "I"(ENC_SHIFT + 1),
        [b1] "I"(ENC_SHIFT + 3), [e0] "i"(&fivebar_avr_enc[0]), [e1] "i"(&fivebar_avr_enc[1]),
        [err0] "i"(&fivebar_avr_enc_err[0]), [err1] "i"(&fivebar_avr_enc_err[1]),
        [errs] "i"(&fivebar_avr_stats.enc_errors));
}
#else
// Reference: per encoder, the changed lines c (2 bits) and the direction bit old A ^ new B.
ISR(ENC_VECT) {
  const uint8_t now = (uint8_t)(ENC_PIN & ENC_MASK), old = ENC_PREV;
  ENC_PREV = now;
  const uint8_t changed = (uint8_t)(old ^ now), down = (uint8_t)((uint8_t)(old << 1) ^ now);
  for (uint8_t j = 0; j < 2; ++j) {
    const uint8_t c = (uint8_t)((changed >> (ENC_SHIFT + 2 * j)) & 3);
    if (c == 0) continue;
    if (c == 3) {  // both lines changed: an edge was lost
      ++fivebar_avr_enc_err[j];
      ++fivebar_avr_stats.enc_errors;
    } else if (down & (1 << (ENC_SHIFT + 1 + 2 * j))) {
      fivebar_avr_enc[j] = fivebar_avr_enc[j] - 1;
    } else {
      fivebar_avr_enc[j] = fivebar_avr_enc[j] + 1;
    }
  }
}
#endif  // FIVEBAR_PORT_ENCODER_ISR


// E-stop edge: cut the driver at once; the core's supervisor latches the fault in its next tick.
ISR(ESTOP_VECT) {
  if (ESTOP_PIN & (1 << ESTOP_BIT)) bridges_off();
}

ISR(UART_RX_VECT) {
  uint8_t st = UCSR0A;
  uint8_t c = UDR0;
  if (st & (1 << DOR0)) ++fivebar_avr_stats.uart_overruns;
  if (st & (1 << FE0)) ++fivebar_avr_stats.uart_frame_errors;
  uint8_t h = g_rx_head;
  uint8_t n = (uint8_t)((h + 1) & (RX_SIZE - 1));
  if (n == g_rx_tail) {
    ++fivebar_avr_stats.uart_rx_dropped;  // ring full: counted, never silent
    return;
  }
  g_rx[h] = c;
  g_rx_head = n;
  WORK_SET();
}

// One byte out per interrupt (~100 kB/s at 1 Mbaud: the hottest vector, ~48 per tick at
// full-rate telemetry).  Hand-written: avr-gcc's prologue saves r0, r1, SREG and five
// more registers for these few lines; this one saves SREG, r30 and r31 only.
#if FIVEBAR_PORT_UDRE_ISR
ISR(UART_UDRE_VECT, ISR_NAKED) {
  asm volatile(
      "push r30\n\t"
      "in r30, __SREG__\n\t"
      "push r30\n\t"
      "push r31\n\t"
      "in r31, %[tail]\n\t"
      "lds r30, %[head]\n\t"
      "cp r31, r30\n\t"
      "breq 1f\n\t"
      "mov r30, r31\n\t"             // Z = &g_tx[tail]; tail = (tail + 1) & mask
      "inc r31\n\t"
      "andi r31, %[mask]\n\t"
      "out %[tail], r31\n\t"
      "ldi r31, 0\n\t"
      "subi r30, lo8(-(%[buf]))\n\t"
      "sbci r31, hi8(-(%[buf]))\n\t"
      "ld r30, Z\n\t"
      "sts %[udr], r30\n\t"
      "pop r31\n\t"
      "pop r30\n\t"
      "out __SREG__, r30\n\t"
      "pop r30\n\t"
      "reti\n"
      "1:\n\t"                       // ring empty: UDRIE off, fw_poll() has room for frames
      "lds r30, %[ucsrb]\n\t"
      "andi r30, %[noudrie]\n\t"
      "sts %[ucsrb], r30\n\t"
      "sbi %[gpior], 0\n\t"
      "pop r31\n\t"
      "pop r30\n\t"
      "out __SREG__, r30\n\t"
      "pop r30\n\t"
      "reti\n\t"
      :
      : [tail] "I"(_SFR_IO_ADDR(TX_TAIL)), [head] "i"(&g_tx_head), [buf] "i"(&g_tx[0]),
        [mask] "n"(TX_SIZE - 1), [udr] "n"(_SFR_MEM_ADDR(UDR0)), [ucsrb] "n"(_SFR_MEM_ADDR(UCSR0B)),
        [noudrie] "n"(0xFF & ~(1 << UDRIE0)), [gpior] "I"(_SFR_IO_ADDR(GPIOR0)));
}
#else
// Reference: the next byte of the ring, or (ring empty) UDRIE off and work for fw_poll().
ISR(UART_UDRE_VECT) {
  const uint8_t t = TX_TAIL;
  if (t == g_tx_head) {
    UCSR0B &= (uint8_t)~(1 << UDRIE0);
    WORK_SET();
    return;
  }
  TX_TAIL = (uint8_t)((t + 1) & (TX_SIZE - 1));
  UDR0 = g_tx[t];
}
#endif  // FIVEBAR_PORT_UDRE_ISR


// TWI master: write g_tw_ntx bytes, then (repeated start) read g_tw_nrx bytes.
// Every status of a good transfer is hand-written (a 14-byte burst takes 19 interrupts per
// tick: ~45 cycles each here against ~115 through the C handler's prologue): 0x50 (a byte
// received and acked, 13 of them) first, then START, repeated START, SLA+W and data acked,
// SLA+R acked and the last byte.  NACKs, errors and the write-only STOP go on to
// fivebar_twi_slow() with the registers untouched.  r1 is not assumed to be zero.
#if FIVEBAR_PORT_TWI_ISR
ISR(TWI_vect, ISR_NAKED) {
  asm volatile(
      "push r30\n\t"
      "in r30, __SREG__\n\t"
      "push r30\n\t"
      "lds r30, %[twsr]\n\t"
      "andi r30, 0xF8\n\t"
      "cpi r30, 0x50\n\t"
      "brne 1f\n\t"
      "push r31\n\t"
      "push r24\n\t"
      "push r25\n\t"
      "lds r24, %[i]\n\t"       // Z = g_tw_rx + g_tw_i (no r1: it may be non-zero here)
      "lds r30, %[rx]\n\t"
      "lds r31, %[rx]+1\n\t"
      "add r30, r24\n\t"
      "brcc 2f\n\t"
      "subi r31, 0xFF\n"
      "2:\n\t"
      "lds r25, %[twdr]\n\t"    // g_tw_rx[g_tw_i++] = TWDR
      "st Z, r25\n\t"
      "inc r24\n\t"
      "sts %[i], r24\n\t"
      "inc r24\n\t"             // ack the next byte unless it is the last: i + 1 < nrx
      "lds r25, %[nrx]\n\t"
      "ldi r30, %[go]\n\t"
      "cp r24, r25\n\t"
      "brsh 3f\n\t"
      "ldi r30, %[goack]\n"
      "3:\n\t"
      "sts %[twcr], r30\n\t"
      "pop r25\n\t"
      "pop r24\n\t"
      "pop r31\n\t"
      "pop r30\n\t"
      "out __SREG__, r30\n\t"
      "pop r30\n\t"
      "reti\n"
      "1:\n\t"
      "push r31\n\t"
      "cpi r30, 0x08\n\t"
      "breq 10f\n\t"
      "cpi r30, 0x10\n\t"
      "breq 10f\n\t"
      "cpi r30, 0x40\n\t"
      "breq 40f\n\t"
      "cpi r30, 0x58\n\t"
      "breq 58f\n\t"
      "cpi r30, 0x18\n\t"
      "breq 20f\n\t"
      "cpi r30, 0x28\n\t"
      "breq 20f\n\t"
      "98:\n\t"  // NACK, error, write-only STOP: the C handler, registers as on entry
      "pop r31\n\t"
      "pop r30\n\t"
      "out __SREG__, r30\n\t"
      "pop r30\n\t"
      "jmp fivebar_twi_slow\n\t"
      "10:\n\t"  // (repeated) START: TWDR = addr << 1 | (ntx ? 0 : 1)
      "lds r30, %[addr]\n\t"
      "lsl r30\n\t"
      "lds r31, %[ntx]\n\t"
      "cpi r31, 0\n\t"
      "brne 11f\n\t"
      "ori r30, 1\n\t"
      "11:\n\t"
      "sts %[twdr], r30\n\t"
      "ldi r30, %[go]\n\t"
      "sts %[twcr], r30\n\t"
      "rjmp 99f\n\t"
      "40:\n\t"  // SLA+R acked: ack the first byte unless it is the only one
      "lds r31, %[nrx]\n\t"
      "ldi r30, %[go]\n\t"
      "cpi r31, 2\n\t"
      "brlo 41f\n\t"
      "ldi r30, %[goack]\n\t"
      "41:\n\t"
      "sts %[twcr], r30\n\t"
      "rjmp 99f\n\t"
      "58:\n\t"  // last byte (nacked): g_tw_rx[g_tw_i++] = TWDR, STOP, idle
      "push r24\n\t"
      "push r25\n\t"
      "lds r24, %[i]\n\t"
      "lds r30, %[rx]\n\t"
      "lds r31, %[rx]+1\n\t"
      "add r30, r24\n\t"
      "brcc 59f\n\t"
      "subi r31, 0xFF\n\t"
      "59:\n\t"
      "lds r25, %[twdr]\n\t"
      "st Z, r25\n\t"
      "inc r24\n\t"
      "sts %[i], r24\n\t"
      "pop r25\n\t"
      "pop r24\n\t"
      "ldi r30, %[stop]\n\t"
      "sts %[twcr], r30\n\t"
      "ldi r30, %[idle]\n\t"
      "sts %[status], r30\n\t"
      "rjmp 99f\n\t"
      "20:\n\t"  // SLA+W or data acked: the next byte, else a repeated START to read
      "lds r31, %[i]\n\t"
      "lds r30, %[ntx]\n\t"
      "cp r31, r30\n\t"
      "brsh 21f\n\t"
      "push r24\n\t"
      "mov r24, r31\n\t"
      "inc r24\n\t"
      "sts %[i], r24\n\t"
      "lds r30, %[tx]\n\t"
      "lds r24, %[tx]+1\n\t"
      "add r30, r31\n\t"
      "mov r31, r24\n\t"
      "brcc 22f\n\t"
      "subi r31, 0xFF\n\t"
      "22:\n\t"
      "ld r24, Z\n\t"
      "sts %[twdr], r24\n\t"
      "pop r24\n\t"
      "ldi r30, %[go]\n\t"
      "sts %[twcr], r30\n\t"
      "rjmp 99f\n\t"
      "21:\n\t"
      "lds r30, %[nrx]\n\t"
      "cpi r30, 0\n\t"
      "brne 24f\n\t"
      "rjmp 98b\n\t"  // nothing to read: STOP, in C (breq cannot reach)
      "24:\n\t"
      "ldi r30, 0\n\t"
      "sts %[ntx], r30\n\t"
      "sts %[i], r30\n\t"
      "ldi r30, %[gosta]\n\t"
      "sts %[twcr], r30\n\t"
      "99:\n\t"
      "pop r31\n\t"
      "pop r30\n\t"
      "out __SREG__, r30\n\t"
      "pop r30\n\t"
      "reti\n\t"
      :
      : [twsr] "n"(_SFR_MEM_ADDR(TWSR)), [twdr] "n"(_SFR_MEM_ADDR(TWDR)),
        [twcr] "n"(_SFR_MEM_ADDR(TWCR)), [i] "i"(&g_tw_i), [rx] "i"(&g_tw_rx), [nrx] "i"(&g_tw_nrx),
        [tx] "i"(&g_tw_tx), [ntx] "i"(&g_tw_ntx), [addr] "i"(&g_tw_addr), [status] "i"(&g_tw_status),
        [go] "n"((1 << TWEN) | (1 << TWIE) | (1 << TWINT)),
        [goack] "n"((1 << TWEN) | (1 << TWIE) | (1 << TWINT) | (1 << TWEA)),
        [gosta] "n"((1 << TWEN) | (1 << TWIE) | (1 << TWINT) | (1 << TWSTA)),
        [stop] "n"((1 << TWEN) | (1 << TWINT) | (1 << TWSTO)), [idle] "n"(fivebar::hal::I2C_IDLE));
}
#else
// Reference: a byte received and acked (0x50) here, every other status in twi_slow_body().
static void twi_slow_body();
ISR(TWI_vect) {
  if ((TWSR & 0xF8) == 0x50) {
    uint8_t i = g_tw_i;
    g_tw_rx[i] = TWDR;
    g_tw_i = ++i;
    const uint8_t go = (1 << TWEN) | (1 << TWIE) | (1 << TWINT);
    TWCR = (uint8_t)(i + 1 < g_tw_nrx ? go | (1 << TWEA) : go);  // ack unless the next is the last
    return;
  }
  twi_slow_body();
}
#endif  // FIVEBAR_PORT_TWI_ISR


static inline void twi_slow_body() {
  const uint8_t go = (1 << TWEN) | (1 << TWIE) | (1 << TWINT);
  const uint8_t st = TWSR & 0xF8;
  switch (st) {
    case 0x08:  // START
    case 0x10:  // repeated START
      TWDR = (uint8_t)((g_tw_addr << 1) | (g_tw_ntx ? 0 : 1));
      TWCR = go;
      break;
    case 0x18:  // SLA+W acked
    case 0x28:  // data acked
      if (g_tw_i < g_tw_ntx) {
        TWDR = g_tw_tx[g_tw_i++];
        TWCR = go;
      } else if (g_tw_nrx) {
        g_tw_ntx = 0;
        g_tw_i = 0;
        TWCR = go | (1 << TWSTA);
      } else {
        twi_stop(fivebar::hal::I2C_IDLE);
      }
      break;
    case 0x40:  // SLA+R acked
      TWCR = go | (g_tw_nrx > 1 ? (1 << TWEA) : 0);
      break;
    // 0x50 (byte received, acked) never gets here: the vector handles it.
    case 0x58:  // last byte received, nacked
      g_tw_rx[g_tw_i++] = TWDR;
      twi_stop(fivebar::hal::I2C_IDLE);
      break;
    case 0x20:  // SLA+W nacked
    case 0x30:  // data nacked
    case 0x48:  // SLA+R nacked
      ++fivebar_avr_stats.i2c_nacks;
      twi_stop(fivebar::hal::I2C_NACK);
      break;
    default:  // arbitration lost, bus error
      TWCR = (1 << TWEN) | (1 << TWINT) | (1 << TWSTO);
      ++fivebar_avr_stats.i2c_errors;
      g_tw_status = fivebar::hal::I2C_ERROR;
      break;
  }
}

#if FIVEBAR_PORT_TWI_ISR
// Entered by a jump from the asm vector, registers as on entry: a handler of its own.
extern "C" void fivebar_twi_slow() __attribute__((signal, used));
extern "C" void fivebar_twi_slow() { twi_slow_body(); }
#endif

// ---- boot-time set-up (main.cpp) --------------------------------------------------

void fivebar_avr_init() {
  // Motors off first: EN/DIAG driven low, direction and PWM pins low outputs (the external
  // pull-downs held them low until now; EN/DIAG was released, pulled up by the shield).
  bridges_off();
  INA0_DDR |= (1 << INA0_BIT);
  INB0_DDR |= (1 << INB0_BIT);
  INA1_DDR |= (1 << INA1_BIT);
  INB1_DDR |= (1 << INB1_BIT);
  PWM0_DDR |= (1 << PWM0_BIT);  // PORT bits 0: low until Timer1's outputs take over
  PWM1_DDR |= (1 << PWM1_BIT);

  // Motor supply sense: an input, no pull-up (the divider drives it).
  SUPPLY_DDR &= ~(1 << SUPPLY_BIT);
  SUPPLY_PORT &= ~(1 << SUPPLY_BIT);

  LED_DDR |= (1 << LED_BIT);

  // E-stop: normally-closed switch to GND; a press or a cut wire lets the pull-up win.
  ESTOP_DDR &= ~(1 << ESTOP_BIT);
  ESTOP_PORT |= (1 << ESTOP_BIT);
  ESTOP_EICR |= ESTOP_ISC;
  EIFR = (1 << ESTOP_INT);
  EIMSK |= (1 << ESTOP_INT);

  // Encoders: inputs with pull-ups (open-collector Hall sensors), pin-change interrupt.
  ENC_DDR &= ~ENC_MASK;
  ENC_PORT |= ENC_MASK;
  _delay_us(10);
  GPIOR1 = (uint8_t)(ENC_PIN & ENC_MASK);  // ENC_PREV of the encoder vector
  ENC_PCMSK |= ENC_MASK;
  PCIFR = (1 << ENC_PCIE);
  PCICR |= (1 << ENC_PCIE);

  // UART0: 250 kbaud with U2X (UBRR = 7, exact at 16 MHz), 8N1, RX interrupt; the core then
  // sets the stored rate (hal::serial_set_baud).
  UCSR0A = (1 << U2X0);
  UBRR0 = (uint16_t)(F_CPU / (8UL * FIVEBAR_BAUD) - 1);
  UCSR0C = (1 << UCSZ01) | (1 << UCSZ00);
  UCSR0B = (1 << RXEN0) | (1 << TXEN0) | (1 << RXCIE0);
  TX_TAIL = 0;  // (an I/O register: zero after any reset, and g_tx_head is in .bss)

  twi_init();
  adc_init();

  uint8_t m = g_mcusr;
  fivebar_avr_stats.mcusr = m;
  // Optiboot leaves EXTRF with PORF on power-up; power-on wins.
  g_reset_cause = (m & (1 << PORF)) ? 1 : (m & (1 << WDRF)) ? 4 : (m & (1 << BORF)) ? 3
                : (m & (1 << EXTRF)) ? 2 : 0;  // protocol ResetCause
}

void fivebar_avr_start() {
  // Timer1: fast PWM mode 14, TOP = ICR1 = 799, prescaler 1: 16 MHz / 800 = 20.0 kHz (the
  // VNH5019's limit), OC1A/OC1B non-inverting.  No interrupt.
  ICR1 = 799;
  TCCR1A = (1 << COM1A1) | (1 << COM1B1) | (1 << WGM11);
  TCCR1B = (1 << WGM13) | (1 << WGM12) | (1 << CS10);
  // Timer0: CTC, TOP = OCR0A = 249, prescaler 64: 16 MHz / 64 / 250 = the 1 kHz tick.
  // Timer2: CTC, TOP = OCR2A = 127, prescaler 1: the cycles within 64 (since_tick()).
  // Both halted (TSM holds the prescalers in reset), zeroed, and started in the same cycle.
  GTCCR = (1 << TSM) | (1 << PSRSYNC) | (1 << PSRASY);
  TCCR0A = (1 << WGM01);
  OCR0A = 249;
  TCCR2A = (1 << WGM21);
  OCR2A = 127;
  TCNT0 = 0;
  TCNT2 = 0;
  TIFR0 = (1 << OCF0A);
  TIMSK0 = (1 << OCIE0A);
  TCCR2B = (1 << CS20);
  TCCR0B = (1 << CS01) | (1 << CS00);
  GTCCR = 0;
  set_sleep_mode(SLEEP_MODE_IDLE);
  sleep_enable();
  wdt_enable(WDTO_120MS);
  sei();
}

void fivebar_avr_idle() {
  // Sleep (SLEEP_MODE_IDLE, enabled in fivebar_avr_start) until there is work.  The test
  // runs with interrupts off and "sei; sleep" is atomic, so no wake-up is ever missed.
  // The simavr harness counts the cycles spent asleep as idle: the CPU load is the rest.
  // ~80 interrupts per tick wake the CPU, each running this loop once: by hand, 7 cycles
  // per wake-up (the C loop took 11).  An interrupt that was already pending stops SLEEP
  // at once; the RJMP after it is the window in which it is taken (simavr takes it only
  // after one more instruction, not between SLEEP and the CLI).
#if FIVEBAR_PORT_IDLE
  asm volatile(
      "1:\n\t"
      "cli\n\t"
      "sbic %[gpior], 0\n\t"
      "rjmp 2f\n\t"
      "sei\n\t"
      "sleep\n\t"
      "rjmp 1b\n"
      "2:\n\t"
      "cbi %[gpior], 0\n\t"   // WORK_CLEAR()
      "sei\n\t"
      :
      : [gpior] "I"(_SFR_IO_ADDR(GPIOR0))
      : "memory");
#else
  // Reference: the same loop in C.
  for (;;) {
    cli();
    if (GPIOR0 & 1) {
      GPIOR0 &= (uint8_t)~1;
      sei();
      return;
    }
    sei();
    sleep_cpu();
    // simavr takes an interrupt that ended the sleep only after one more instruction: if
    // avr-gcc places the loop's CLI right here (it does, depending on what else is inlined
    // into main), the tick would never be taken there and the loop would spin
    asm volatile("nop");
  }
#endif
}

// ---- the HAL interface ---------------------------------------------------------------
namespace fivebar {
namespace hal {

// In steps of 64 cycles (Timer0's count): the core takes ~10 stage times per tick, and the
// exact count (since_tick(), ~13 cycles) would cost ~70 cycles more per tick than this one
// (~6), which the Uno's telemetry budget at 1 Mbaud did not have (frames were dropped).  The
// HAL's own tick statistics (latency, duration: fivebar_avr_stats) are exact.
uint16_t cycles() {
  uint8_t s = SREG;
  cli();
  uint16_t t = (uint16_t)(TCNT0 * (uint16_t)64);
  uint16_t base = g_cycle_base;
  // The counter wrapped but the tick ISR has not run yet (we are inside a higher ISR or
  // the tick is blocked): account for the wrap once.
  if ((TIFR0 & (1 << OCF0A)) && t < (uint16_t)(CYCLES_PER_TICK / 2)) base += (uint16_t)CYCLES_PER_TICK;
  SREG = s;
  return (uint16_t)(base + t);
}

uint32_t cycles_per_tick() { return CYCLES_PER_TICK; }

uint8_t encoder_errors(uint8_t joint) { return fivebar_avr_enc_err[joint & 1]; }

int32_t encoder_count(uint8_t joint) {
  uint8_t s = SREG;
  cli();
  int32_t c = fivebar_avr_enc[joint & 1];
  SREG = s;
  return c;
}

void motor_pwm(uint8_t joint, int16_t duty) {
  if (duty > 1024) duty = 1024;
  if (duty < -1024) duty = -1024;
  const uint16_t mag = (uint16_t)(duty < 0 ? -duty : duty);
  // OCR1x = round(mag x 800 / 1024) = (25 mag + 16) / 32, 0..800 (800 > TOP: always on).
  // Zero: INA = INB = 0 with PWM on, both low sides on, the short brake, which is what the
  // PID's model of "zero volts" is (motors off = EN/DIAG low = coast).
  uint16_t ocr = 800;
  if (mag) {
    ocr = (uint16_t)(25 * mag + 16);
    // >> 5 by nibble swaps (8 cycles; avr-gcc shifts a 16-bit value one bit per loop pass)
    asm("swap %A0\n\tswap %B0\n\tandi %A0, 0x0F\n\teor %A0, %B0\n\tandi %B0, 0x0F\n\t"
        "eor %A0, %B0\n\tlsr %B0\n\tror %A0"
        : "+d"(ocr));
  }
  // (sbi/cbi and OCR1x writes: with EN/DIAG low, what they set does not reach the motors)
  {
    if (joint == 0) {
      if (duty > 0) { INB0_PORT &= ~(1 << INB0_BIT); INA0_PORT |= (1 << INA0_BIT); }
      else if (duty < 0) { INA0_PORT &= ~(1 << INA0_BIT); INB0_PORT |= (1 << INB0_BIT); }
      else { INA0_PORT &= ~(1 << INA0_BIT); INB0_PORT &= ~(1 << INB0_BIT); }
      OCR1A = ocr;
    } else {
      if (duty > 0) { INB1_PORT &= ~(1 << INB1_BIT); INA1_PORT |= (1 << INA1_BIT); }
      else if (duty < 0) { INA1_PORT &= ~(1 << INA1_BIT); INB1_PORT |= (1 << INB1_BIT); }
      else { INA1_PORT &= ~(1 << INA1_BIT); INB1_PORT &= ~(1 << INB1_BIT); }
      OCR1B = ocr;
    }
  }
}

void motors_enable(bool on) {
  uint8_t s = SREG;
  cli();  // against the e-stop ISR: it must win
  if (on && !(ESTOP_PIN & (1 << ESTOP_BIT))) {
    if (!g_motors_on) {
      g_motors_on = 1;
      EN_DDR &= (uint8_t)~EN_MASK;  // released: the shield's pull-up enables both bridges
    }
  } else {
    bridges_off();
  }
  SREG = s;
}

bool estop_active() { return (ESTOP_PIN & (1 << ESTOP_BIT)) != 0; }

// The supply after the relay, divided to 3.6 V at 6 V (firmware/README.md): high = present.
bool motor_supply_present() { return (SUPPLY_PIN & (1 << SUPPLY_BIT)) != 0; }

// EN/DIAG released but read low: a VNH5019 pulls it down on a fault (thermal shutdown, an
// output shorted).  While the AVR drives it low it says nothing.
uint8_t driver_fault() {
  if (!g_motors_on) return 0;
  return (uint8_t)EN_CHANNELS((uint8_t)(~EN_PINR & EN_MASK));
}

// The tick reads these ~1 ms after the conversions that wrote them finished (both take
// 0.2 ms), so the ISR never writes one while the tick reads it.
uint16_t current_adc(uint8_t joint) { return g_adc[joint & 1]; }

void current_adc_start() {
  if (g_adc_next != 2) return;  // the last pair is still running (a tick late by 0.8 ms): skip
  g_adc_next = 0;
  ADMUX = (1 << REFS0) | CS_ADC_CH0;
  ADCSRA |= (1 << ADSC);
}

bool i2c_start(uint8_t addr7, const uint8_t* tx, uint8_t ntx, uint8_t* rx, uint8_t nrx) {
  if (g_tw_status == I2C_BUSY) return false;
  if (TWCR & (1 << TWSTO)) return false;  // previous STOP still on the bus
  if (ntx == 0 && nrx == 0) return false;
  g_tw_addr = addr7;
  g_tw_tx = tx;
  g_tw_ntx = ntx;
  g_tw_rx = rx;
  g_tw_nrx = nrx;
  g_tw_i = 0;
  g_tw_start_tick = ticks_now();
  g_tw_status = I2C_BUSY;
  TWCR = (1 << TWEN) | (1 << TWIE) | (1 << TWINT) | (1 << TWSTA);
  return true;
}

uint8_t i2c_status() {
  if (g_tw_status == I2C_BUSY && ticks_now() - g_tw_start_tick > I2C_TIMEOUT_TICKS) {
    TWCR = 0;  // abandon the transfer; the core calls i2c_recover()
    ++fivebar_avr_stats.i2c_timeouts;
    g_tw_status = I2C_ERROR;
  }
  return g_tw_status;
}

void i2c_recover() {
  // Release a slave that holds SDA low: up to 9 SCL pulses (open drain via DDR), then STOP.
  // ~45 us with interrupts on; only ever after an error.
  TWCR = 0;
  TWI_PORT &= ~((1 << SDA_BIT) | (1 << SCL_BIT));
  TWI_DDR &= ~((1 << SDA_BIT) | (1 << SCL_BIT));
  for (uint8_t i = 0; i < 9 && !(TWI_PINR & (1 << SDA_BIT)); ++i) {
    TWI_DDR |= (1 << SCL_BIT);
    _delay_us(2.5);
    TWI_DDR &= ~(1 << SCL_BIT);
    _delay_us(2.5);
  }
  TWI_DDR |= (1 << SDA_BIT);  // STOP: SDA rises while SCL is high
  _delay_us(2.5);
  TWI_DDR &= ~(1 << SDA_BIT);
  ++fivebar_avr_stats.i2c_recoveries;
  twi_init();
  g_tw_status = I2C_IDLE;
}

// Copies k bytes, two per loop (5.5 cycles per byte against memcpy's 8): every telemetry
// frame goes through here into the TX ring.
inline void copy_bytes(uint8_t* dst, const uint8_t* src, uint8_t k) {
#if FIVEBAR_PORT_COPY_BYTES
  asm volatile(
      "sbrs %[k], 0\n\t"
      "rjmp 1f\n\t"
      "ld __tmp_reg__, Z+\n\t"
      "st X+, __tmp_reg__\n"
      "1:\n\t"
      "lsr %[k]\n\t"
      "breq 3f\n"
      "2:\n\t"
      "ld __tmp_reg__, Z+\n\t"
      "st X+, __tmp_reg__\n\t"
      "ld __tmp_reg__, Z+\n\t"
      "st X+, __tmp_reg__\n\t"
      "dec %[k]\n\t"
      "brne 2b\n"
      "3:\n\t"
      : [d] "+x"(dst), [s] "+z"(src), [k] "+r"(k)
      :
      : "memory");
#else
  memcpy(dst, src, k);  // the reference
#endif
}

int16_t serial_read() {
  uint8_t t = g_rx_tail;
  if (t == g_rx_head) return -1;
  uint8_t c = g_rx[t];
  g_rx_tail = (uint8_t)((t + 1) & (RX_SIZE - 1));
  return c;
}

uint16_t serial_tx_free() {
  return (uint16_t)((TX_TAIL - g_tx_head - 1) & (TX_SIZE - 1));
}

bool serial_tx_idle() { return TX_TAIL == g_tx_head && (UCSR0A & (1 << UDRE0)); }

void serial_set_baud(uint32_t baud) {
  // U2X: UBRR = F_CPU / (8 baud) - 1, exact for 250k (7), 500k (3) and 1M (1) at 16 MHz.
  if (baud < 250000UL || baud > 1000000UL) return;
  const uint16_t ubrr = (uint16_t)(F_CPU / (8UL * baud) - 1);
  if (UBRR0 == ubrr) return;
  // UDR is empty (serial_tx_idle): at most one byte is still in the shift register, 40 us at
  // 250 kbaud (the slowest rate).  The main loop's caller can wait that long (the tick and
  // the encoder interrupts preempt it).
  _delay_us(45);
  UBRR0 = ubrr;
}

uint8_t* serial_reserve(uint16_t n) {
  // The free stretch from head on that does not wrap: up to the tail (one slot kept
  // empty) or up to the end of the buffer, whichever comes first.
  const uint8_t h = g_tx_head, t = TX_TAIL;
  const uint8_t run = t > h ? (uint8_t)(t - h - 1) : (uint8_t)(TX_SIZE - h - (t == 0 ? 1 : 0));
  return n <= run ? const_cast<uint8_t*>(g_tx) + h : nullptr;
}

void serial_commit(uint16_t k) {
  g_tx_head = (uint8_t)((g_tx_head + k) & (TX_SIZE - 1));
  if (k) UCSR0B |= (1 << UDRIE0);
}

uint16_t serial_write(const uint8_t* data, uint16_t n) {
  uint16_t room = serial_tx_free();
  if (n > room) n = room;
  // The slots from head on belong to us until head is published: plain copies, no volatile.
  uint8_t h = g_tx_head;
  uint8_t* ring = const_cast<uint8_t*>(g_tx);
  uint8_t k = (uint8_t)n;  // <= TX_SIZE - 1
  uint8_t first = (uint8_t)(TX_SIZE - h);
  if (first > k) first = k;
  copy_bytes(ring + h, data, first);
  copy_bytes(ring, data + first, (uint8_t)(k - first));
  g_tx_head = (uint8_t)((h + k) & (TX_SIZE - 1));
  if (k) UCSR0B |= (1 << UDRIE0);
  return k;
}

uint16_t nv_size() { return (uint16_t)(E2END + 1); }

void nv_read(uint16_t addr, uint8_t* data, uint16_t n) {
  eeprom_read_block(data, (const void*)addr, n);  // waits for a write in progress (<= 3.4 ms)
}

bool nv_ready() { return !(EECR & (1 << EEPE)); }

bool nv_write_byte(uint16_t addr, uint8_t value) {
  if (EECR & (1 << EEPE)) return false;
  if (addr > E2END) return false;
  EEAR = addr;
  EECR |= (1 << EERE);
  if (EEDR == value) return true;  // spare the cell
  EEDR = value;
  uint8_t s = SREG;
  cli();  // EEMPE then EEPE within four cycles
  EECR = (1 << EEMPE);
  EECR |= (1 << EEPE);
  SREG = s;
  return true;
}

void watchdog_kick() { wdt_reset(); }

uint8_t board_id() {
#if defined(FIVEBAR_BOARD_UNO)
  return 1;  // protocol Board.UNO
#else
  return 2;  // protocol Board.MEGA2560
#endif
}

uint8_t reset_cause() { return g_reset_cause; }

}  // namespace hal
}  // namespace fivebar
