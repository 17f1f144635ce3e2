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
#include "hal_avr.h"
#include "pins.h"

#ifndef FIVEBAR_BAUD
#define FIVEBAR_BAUD 1000000UL
#endif
#ifndef F_CPU
#error "F_CPU must be defined (16000000UL)"
#endif

namespace fivebar {
void fw_tick();  // firmware/core (declared again here so the HAL builds before the core's header exists)
}

// Ring sizes: powers of two, indices are uint8_t.  TX holds two telemetry frames.
#define RX_SIZE 128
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
volatile uint16_t g_cycle_base;  // + CYCLES_PER_TICK per tick: cycles() = base + TCNT1 (mod 2^16)
volatile uint8_t g_in_tick;      // re-entry guard of the tick ISR (grbl's busy flag)
uint8_t g_reset_cause;
// MCUSR as found at boot; .noinit because .bss is cleared after .init3.
uint8_t g_mcusr __attribute__((section(".noinit")));

// ---- encoders -------------------------------------------------------------
volatile uint8_t g_enc_prev;  // last port nibble
// Gray-code step from (old << 2 | new), q = A | B << 1; sequence 0,1,3,2 counts up.
// 2 marks an impossible jump (both lines changed: an edge was lost).
const int8_t kQuad[16] = {0, 1, -1, 2, -1, 0, 2, 1, 1, 2, 0, -1, 2, -1, 1, 0};

// ---- motors ---------------------------------------------------------------
volatile uint8_t g_motors_on;

// ---- serial ---------------------------------------------------------------
volatile uint8_t g_rx[RX_SIZE];
volatile uint8_t g_rx_head, g_rx_tail;  // head written by the ISR
volatile uint8_t g_tx[TX_SIZE];
volatile uint8_t g_tx_head, g_tx_tail;  // tail advanced by the ISR
// Work for fw_poll(): set by the tick, by every received byte and when the TX ring runs
// empty.  Every other interrupt (a UART byte out every 10 us, TWI, encoders) wakes the
// CPU too, and then costs only this one test before it sleeps again.
// The flag is bit 0 of GPIOR0 (an I/O register): set with one `sbi` in the interrupts and
// tested with one `sbis` after each of the ~80 wake-ups per tick.
#define WORK_SET() (GPIOR0 |= 1)
#define WORK_TEST() (GPIOR0 & 1)
#define WORK_CLEAR() (GPIOR0 &= (uint8_t)~1)

// ---- TWI ------------------------------------------------------------------
volatile uint8_t g_tw_status;
uint8_t g_tw_addr;
const uint8_t* g_tw_tx;
volatile uint8_t g_tw_ntx;
uint8_t* g_tw_rx;
uint8_t g_tw_nrx;
volatile uint8_t g_tw_i;
uint32_t g_tw_start_tick;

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

// Tick: Timer1 CTC at exactly F_CPU / 16000 (hardware reload, no drift).
// Interrupts are re-enabled at once (the encoders must never wait), but the UART's
// data-register-empty interrupt is held off while the tick runs: it fires every
// 160 cycles while telemetry streams and would otherwise stretch the tick by a third.
// The UART's own two-byte buffer keeps the line busy meanwhile; the TX ring resumes
// after the tick.
ISR(TIMER1_COMPA_vect, ISR_NAKED) {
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

// The tick proper (an ordinary interrupt handler entered from the vector above, with
// interrupts on).
extern "C" void fivebar_tick_body() __attribute__((signal, used));
extern "C" void fivebar_tick_body() {
  uint16_t entry = TCNT1;  // cycles since the compare match: the tick's latency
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

  uint16_t end = TCNT1;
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
  cli();  // UDRIE back on (no UART interrupt in between) if bytes wait in the ring
  if (g_tx_head != g_tx_tail) UCSR0B |= (1 << UDRIE0);
}

// Both encoders, x4: one port read, a table step for the encoder that changed.
ISR(ENC_VECT) {
  uint8_t now = (uint8_t)((ENC_PIN & ENC_MASK) >> ENC_SHIFT);
  uint8_t prev = g_enc_prev;
  g_enc_prev = now;
  uint8_t changed = (uint8_t)(now ^ prev);
  if (changed & 3) {
    int8_t d = kQuad[((prev & 3) << 2) | (now & 3)];
    if (d == 2) { ++fivebar_avr_stats.enc_errors; ++fivebar_avr_enc_err[0]; }
    else fivebar_avr_enc[0] += d;
  }
  if (changed & 12) {
    int8_t d = kQuad[(prev & 12) | (now >> 2)];
    if (d == 2) { ++fivebar_avr_stats.enc_errors; ++fivebar_avr_enc_err[1]; }
    else fivebar_avr_enc[1] += d;
  }
}

// E-stop edge: cut the driver at once; the core's supervisor latches the fault in its next tick.
ISR(ESTOP_VECT) {
  if (ESTOP_PIN & (1 << ESTOP_BIT)) {
    STBY_PORT &= ~(1 << STBY_BIT);
    OCR2A = 0;
    OCR2B = 0;
    g_motors_on = 0;
  }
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
ISR(UART_UDRE_VECT, ISR_NAKED) {
  asm volatile(
      "push r30\n\t"
      "in r30, __SREG__\n\t"
      "push r30\n\t"
      "push r31\n\t"
      "lds r31, %[tail]\n\t"
      "lds r30, %[head]\n\t"
      "cp r31, r30\n\t"
      "breq 1f\n\t"
      "mov r30, r31\n\t"             // Z = &g_tx[tail]; tail = (tail + 1) & mask
      "inc r31\n\t"
      "andi r31, %[mask]\n\t"
      "sts %[tail], r31\n\t"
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
      : [tail] "i"(&g_tx_tail), [head] "i"(&g_tx_head), [buf] "i"(&g_tx[0]),
        [mask] "n"(TX_SIZE - 1), [udr] "n"(_SFR_MEM_ADDR(UDR0)), [ucsrb] "n"(_SFR_MEM_ADDR(UCSR0B)),
        [noudrie] "n"(0xFF & ~(1 << UDRIE0)), [gpior] "I"(_SFR_IO_ADDR(GPIOR0)));
}

// TWI master: write g_tw_ntx bytes, then (repeated start) read g_tw_nrx bytes.
// The hot case (0x50, a byte received and acked: 13 of the 14-byte burst's 19 interrupts)
// is hand-written: it saves three registers instead of the C handler's nine.  Every other
// status goes on to fivebar_twi_slow() with the registers untouched.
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
      "pop r30\n\t"
      "out __SREG__, r30\n\t"
      "pop r30\n\t"
      "jmp fivebar_twi_slow\n\t"
      :
      : [twsr] "n"(_SFR_MEM_ADDR(TWSR)), [twdr] "n"(_SFR_MEM_ADDR(TWDR)),
        [twcr] "n"(_SFR_MEM_ADDR(TWCR)), [i] "i"(&g_tw_i), [rx] "i"(&g_tw_rx), [nrx] "i"(&g_tw_nrx),
        [go] "n"((1 << TWEN) | (1 << TWIE) | (1 << TWINT)),
        [goack] "n"((1 << TWEN) | (1 << TWIE) | (1 << TWINT) | (1 << TWEA)));
}

extern "C" void fivebar_twi_slow() __attribute__((signal, used));
extern "C" void fivebar_twi_slow() {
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

// ---- boot-time set-up (main.cpp) --------------------------------------------------

void fivebar_avr_init() {
  // Motors off first: STBY low, direction low, PWM pins low outputs.
  STBY_PORT &= ~(1 << STBY_BIT);
  STBY_DDR |= (1 << STBY_BIT);
  AIN1_PORT &= ~(1 << AIN1_BIT); AIN1_DDR |= (1 << AIN1_BIT);
  AIN2_PORT &= ~(1 << AIN2_BIT); AIN2_DDR |= (1 << AIN2_BIT);
  BIN1_PORT &= ~(1 << BIN1_BIT); BIN1_DDR |= (1 << BIN1_BIT);
  BIN2_PORT &= ~(1 << BIN2_BIT); BIN2_DDR |= (1 << BIN2_BIT);
  OCR2A = 0;
  OCR2B = 0;
  PWMA_DDR |= (1 << PWMA_BIT);
  PWMB_DDR |= (1 << PWMB_BIT);
  // Timer2 phase-correct 8-bit PWM, no prescaler: 16 MHz / 510 = 31.4 kHz (inaudible).
  TCCR2A = (1 << COM2A1) | (1 << COM2B1) | (1 << WGM20);
  TCCR2B = (1 << CS20);
  g_motors_on = 0;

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
  g_enc_prev = (uint8_t)((ENC_PIN & ENC_MASK) >> ENC_SHIFT);
  ENC_PCMSK |= ENC_MASK;
  PCIFR = (1 << ENC_PCIE);
  PCICR |= (1 << ENC_PCIE);

  // UART0: 1 Mbaud with U2X (UBRR = 1, exact at 16 MHz), 8N1, RX interrupt.
  UCSR0A = (1 << U2X0);
  UBRR0 = (uint16_t)(F_CPU / (8UL * FIVEBAR_BAUD) - 1);
  UCSR0C = (1 << UCSZ01) | (1 << UCSZ00);
  UCSR0B = (1 << RXEN0) | (1 << TXEN0) | (1 << RXCIE0);

  twi_init();

  uint8_t m = g_mcusr;
  fivebar_avr_stats.mcusr = m;
  // Optiboot leaves EXTRF with PORF on power-up; power-on wins.
  g_reset_cause = (m & (1 << PORF)) ? 1 : (m & (1 << WDRF)) ? 4 : (m & (1 << BORF)) ? 3
                : (m & (1 << EXTRF)) ? 2 : 0;  // protocol ResetCause
}

void fivebar_avr_start() {
  // Timer1 CTC, TOP = OCR1A = 15999, prescaler 1: the 1 kHz tick; TCNT1 counts CPU cycles.
  TCCR1A = 0;
  TCCR1B = 0;
  TCNT1 = 0;
  OCR1A = (uint16_t)(CYCLES_PER_TICK - 1);
  TIFR1 = (1 << OCF1A);
  TIMSK1 = (1 << OCIE1A);
  TCCR1B = (1 << WGM12) | (1 << CS10);
  set_sleep_mode(SLEEP_MODE_IDLE);
  sleep_enable();
  wdt_enable(WDTO_120MS);
  sei();
}

void fivebar_avr_idle() {
  // Sleep (SLEEP_MODE_IDLE, enabled in fivebar_avr_start) until there is work.  The test
  // runs with interrupts off and "sei; sleep" is atomic, so no wake-up is ever missed.
  // The simavr harness counts the cycles spent asleep as idle: the CPU load is the rest.
  for (;;) {
    cli();
    if (WORK_TEST()) {
      WORK_CLEAR();
      sei();
      return;
    }
    sei();
    sleep_cpu();
    // An interrupt that was already pending stops SLEEP at once; the NOP is the window in
    // which it is taken (simavr only takes it there, not between SLEEP and the CLI).
    __asm__ __volatile__("nop");
  }
}

// ---- the HAL interface ---------------------------------------------------------------
namespace fivebar {
namespace hal {

uint16_t cycles() {
  uint8_t s = SREG;
  cli();
  uint16_t t = TCNT1;
  uint16_t base = g_cycle_base;
  // The counter wrapped but the tick ISR has not run yet (we are inside a higher ISR or
  // the tick is blocked): account for the wrap once.
  if ((TIFR1 & (1 << OCF1A)) && t < (uint16_t)(CYCLES_PER_TICK / 2)) base += (uint16_t)CYCLES_PER_TICK;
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
  uint16_t mag = (uint16_t)(duty < 0 ? -duty : duty);
  uint8_t ocr = (uint8_t)(((uint32_t)mag * 255u + 512u) >> 10);
  // Forward (duty > 0): IN1 high, IN2 low.  Zero: both high, the TB6612FNG's short brake,
  // which is what the PID's model of "zero volts" is (motors off = STBY low = coast).
  if (joint == 0) {
    if (duty > 0) { AIN2_PORT &= ~(1 << AIN2_BIT); AIN1_PORT |= (1 << AIN1_BIT); }
    else if (duty < 0) { AIN1_PORT &= ~(1 << AIN1_BIT); AIN2_PORT |= (1 << AIN2_BIT); }
    else { AIN1_PORT |= (1 << AIN1_BIT); AIN2_PORT |= (1 << AIN2_BIT); }
    OCR2A = ocr;
  } else {
    if (duty > 0) { BIN2_PORT &= ~(1 << BIN2_BIT); BIN1_PORT |= (1 << BIN1_BIT); }
    else if (duty < 0) { BIN1_PORT &= ~(1 << BIN1_BIT); BIN2_PORT |= (1 << BIN2_BIT); }
    else { BIN1_PORT |= (1 << BIN1_BIT); BIN2_PORT |= (1 << BIN2_BIT); }
    OCR2B = ocr;
  }
}

void motors_enable(bool on) {
  uint8_t s = SREG;
  cli();  // against the e-stop ISR: it must win
  if (on && !(ESTOP_PIN & (1 << ESTOP_BIT))) {
    g_motors_on = 1;
    STBY_PORT |= (1 << STBY_BIT);
  } else {
    g_motors_on = 0;
    STBY_PORT &= ~(1 << STBY_BIT);
    OCR2A = 0;
    OCR2B = 0;
  }
  SREG = s;
}

bool estop_active() { return (ESTOP_PIN & (1 << ESTOP_BIT)) != 0; }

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

int16_t serial_read() {
  uint8_t t = g_rx_tail;
  if (t == g_rx_head) return -1;
  uint8_t c = g_rx[t];
  g_rx_tail = (uint8_t)((t + 1) & (RX_SIZE - 1));
  return c;
}

uint16_t serial_tx_free() {
  return (uint16_t)((g_tx_tail - g_tx_head - 1) & (TX_SIZE - 1));
}

uint16_t serial_write(const uint8_t* data, uint16_t n) {
  uint16_t room = serial_tx_free();
  if (n > room) n = room;
  // The slots from head on belong to us until head is published: plain copies, no volatile.
  uint8_t h = g_tx_head;
  uint8_t* ring = const_cast<uint8_t*>(g_tx);
  uint16_t first = (uint16_t)(TX_SIZE - h);
  if (first > n) first = n;
  memcpy(ring + h, data, first);
  memcpy(ring, data + first, n - first);
  g_tx_head = (uint8_t)((h + n) & (TX_SIZE - 1));
  if (n) UCSR0B |= (1 << UDRIE0);
  return n;
}

uint16_t nv_size() { return (uint16_t)(E2END + 1); }

void nv_read(uint16_t addr, uint8_t* data, uint16_t n) {
  eeprom_read_block(data, (const void*)addr, n);  // waits for a write in progress (<= 3.4 ms)
}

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
