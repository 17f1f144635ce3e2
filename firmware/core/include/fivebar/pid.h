// Per-joint position controller in encoder counts: P + I (conditional integration)
// + D (on the velocity error, measured velocity low-pass filtered) + velocity feed-forward (trajectory d[1]) + optional
// gravity feed-forward, output-limited.  Only 16x16->32 multiplies, no division.
#ifndef FIVEBAR_PID_H
#define FIVEBAR_PID_H

#include <stdint.h>

#include "fivebar/config.h"
#include "fivebar/fixed.h"

namespace fivebar {

// Integer kernels shared by pid.cpp and supervisor.cpp (the tick's hot path).  On the AVR
// they are short MUL/MULS/MULSU and shift sequences: avr-gcc 5.4 calls libgcc for
// 16x16->32 products (pinning operands to fixed registers) and emits a loop for every
// constant shift; elsewhere they are the plain C++ expressions they stand for.
namespace pq {

// a * b, signed 16 x signed 16 -> 32.
__attribute__((always_inline)) inline int32_t mul_ss(int16_t a, int16_t b) {
#if defined(__AVR__) && defined(__AVR_HAVE_MUL__)
  // Four 8x8 partial products; MULSU's carry (bit 15 of the product) is its sign, which
  // SBC extends into the top byte.  MULS/MULSU only take r16..r23 ("a").
  int32_t r;
  uint8_t z;
  asm("clr %[z]\n\t"
      "muls %B[a], %B[b]\n\t" "movw %C[r], r0\n\t"
      "mul %A[a], %A[b]\n\t" "movw %A[r], r0\n\t"
      "mulsu %B[a], %A[b]\n\t" "sbc %D[r], %[z]\n\t"
      "add %B[r], r0\n\t" "adc %C[r], r1\n\t" "adc %D[r], %[z]\n\t"
      "mulsu %B[b], %A[a]\n\t" "sbc %D[r], %[z]\n\t"
      "add %B[r], r0\n\t" "adc %C[r], r1\n\t" "adc %D[r], %[z]\n\t"
      "clr __zero_reg__"
      : [r] "=&r"(r), [z] "=&r"(z)
      : [a] "a"(a), [b] "a"(b));
  return r;
#else
  return static_cast<int32_t>(a) * static_cast<int32_t>(b);
#endif
}

// a * b, unsigned 16 x signed 16 -> 32.
__attribute__((always_inline)) inline int32_t mul_us(uint16_t a, int16_t b) {
#if defined(__AVR__) && defined(__AVR_HAVE_MUL__)
  int32_t r;
  uint8_t z;
  asm("clr %[z]\n\t"
      "mulsu %B[b], %B[a]\n\t" "movw %C[r], r0\n\t"
      "mul %A[a], %A[b]\n\t" "movw %A[r], r0\n\t"
      "mulsu %B[b], %A[a]\n\t" "sbc %D[r], %[z]\n\t"
      "add %B[r], r0\n\t" "adc %C[r], r1\n\t" "adc %D[r], %[z]\n\t"
      "mul %B[a], %A[b]\n\t"
      "add %B[r], r0\n\t" "adc %C[r], r1\n\t" "adc %D[r], %[z]\n\t"
      "clr __zero_reg__"
      : [r] "=&r"(r), [z] "=&r"(z)
      : [a] "a"(a), [b] "a"(b));
  return r;
#else
  return static_cast<int32_t>(static_cast<uint32_t>(a)) * static_cast<int32_t>(b);
#endif
}

// v >> 4 and v >> 3 (arithmetic, i.e. floor): unrolled on the AVR, where avr-gcc -Os
// emits a shift loop (7 cycles a bit for 32 bits).
__attribute__((always_inline)) inline int32_t asr4(int32_t v) {
#if defined(__AVR__)
  asm("asr %D0\n\t" "ror %C0\n\t" "ror %B0\n\t" "ror %A0\n\t"
      "asr %D0\n\t" "ror %C0\n\t" "ror %B0\n\t" "ror %A0\n\t"
      "asr %D0\n\t" "ror %C0\n\t" "ror %B0\n\t" "ror %A0\n\t"
      "asr %D0\n\t" "ror %C0\n\t" "ror %B0\n\t" "ror %A0"
      : "+r"(v));
  return v;
#else
  return v >> 4;
#endif
}
__attribute__((always_inline)) inline int16_t asr3(int16_t v) {
#if defined(__AVR__)
  asm("asr %B0\n\t" "ror %A0\n\t" "asr %B0\n\t" "ror %A0\n\t" "asr %B0\n\t" "ror %A0" : "+r"(v));
  return v;
#else
  return static_cast<int16_t>(v >> 3);
#endif
}

// 1000 * d for |d| < 128 (counts per tick -> counts/s): two MULs on the AVR.
__attribute__((always_inline)) inline int32_t mul_1000_i8(int8_t d) {
#if defined(__AVR__) && defined(__AVR_HAVE_MUL__)
  // 1000 = 3 * 256 + 232: d * 232 (MULSU) + (d * 3) << 8 (MULS), sign-extended.
  // MULS/MULSU leave the product's sign in the carry: SBC x,x turns it into the sign byte.
  int32_t r;
  uint8_t k;
  asm("ldi %[k], 232\n\t" "mulsu %[d], %[k]\n\t" "movw %A[r], r0\n\t"
      "sbc %C[r], %C[r]\n\t" "mov %D[r], %C[r]\n\t"
      "ldi %[k], 3\n\t" "muls %[d], %[k]\n\t" "sbc %[k], %[k]\n\t"
      "add %B[r], r0\n\t" "adc %C[r], r1\n\t" "adc %D[r], %[k]\n\t"
      "clr __zero_reg__"
      : [r] "=&r"(r), [k] "=&a"(k)
      : [d] "a"(d));
  return r;
#else
  return static_cast<int32_t>(d) * 1000;
#endif
}

// 1000 * sat16(d), any d.
inline int32_t mul_1000_sat16(int32_t d) {
  if (static_cast<uint32_t>(d) + 128u < 256u) return mul_1000_i8(static_cast<int8_t>(d));
  return mul_ss(d > 32767 ? 32767 : (d < -32768 ? -32768 : static_cast<int16_t>(d)), 1000);
}

// v >> 3 (arithmetic) of an int32.
__attribute__((always_inline)) inline int32_t asr3_32(int32_t v) {
#if defined(__AVR__)
  asm("asr %D0\n\t" "ror %C0\n\t" "ror %B0\n\t" "ror %A0\n\t"
      "asr %D0\n\t" "ror %C0\n\t" "ror %B0\n\t" "ror %A0\n\t"
      "asr %D0\n\t" "ror %C0\n\t" "ror %B0\n\t" "ror %A0"
      : "+r"(v));
  return v;
#else
  return v >> 3;
#endif
}

}  // namespace pq

// Time constant of the measured-velocity filter: 2^kPidVelShift ticks.
constexpr uint8_t kPidVelShift = 3;

struct PidInput {
  int32_t sp_q16;   // setpoint, counts Q16
  int64_t vel_q48;  // setpoint velocity, Q48 counts/tick
  int32_t g_q20;    // gravity feed-forward, Q20 duty
  int32_t pos;      // measured counts
  int32_t vel;      // measured counts in this tick (pos - previous pos); filtered inside
  bool gravity;     // add g_q20
};

class Pid {
 public:
  void reset() { i_q16_ = 0; v_q12_ = 0; }  // at rest: arming starts from standstill
  // Returns the duty in [-pwm_limit, pwm_limit]; `saturated` when the unlimited
  // output was beyond the limit.
  FIVEBAR_NOINLINE int16_t update(const Config& c, uint8_t joint, const PidInput& in, bool& saturated);
  int32_t integral_q16() const { return i_q16_; }
  int16_t velocity_q12() const { return v_q12_; }

 private:
  // The AVR path of update() walks these with one pointer: v_q12_ first, then i_q16_.
  int16_t v_q12_;  // filtered measured velocity, Q12 counts/tick
  int32_t i_q16_;  // integral term, Q16 duty
};

}  // namespace fivebar

#endif  // FIVEBAR_PID_H
