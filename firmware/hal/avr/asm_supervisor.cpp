// AVR port: the supervisor's common pass of one joint as one compare chain over registers.
// Reference: the template Supervisor::joint_flags<J> in firmware/core/src/supervisor.cpp
// (the same arithmetic, step for step: its flags, the Joint record it updates);
// tests/test_supervisor_avr.py runs both over the same random inputs and compares the
// flags and the record bit for bit.  GCC's code for the reference took ~200 cycles a joint,
// most of them register shuffles and saves.
#include "fivebar/supervisor.h"

#include <stddef.h>

#if FIVEBAR_PORT_SUPERVISOR_JOINT
namespace fivebar {

// The flags are supervisor.cpp's K_BIG = 1, K_NEW = 2, K_LIM = 4, K_PUSH = 8, K_SAT = 16
// (static_asserted there), written as literals; so is kEncoderFaultTicks = 150.
static_assert(kEncoderFaultTicks == 150, "the asm has it as a literal");

// X walks the joint's record {still, vel[4], sp_ref[2], sat[2]}, Y the Config + 2J, Z the
// SupervisorInput + 4J.
uint8_t Supervisor::joint_flags(const uint8_t* zp, const uint8_t* yp, Joint* jp, int16_t duty, uint8_t J, bool sat) {
  static_assert(offsetof(Joint, still) == 0 && offsetof(Joint, vel) == 1 && offsetof(Joint, sp_ref) == 5 &&
                    offsetof(Joint, sat) == 7, "the asm walks Joint in this order");
  uint8_t f, k;
  uint32_t a, b;
  asm volatile(
      "ldi %[f], 0\n\t"
      // delta: 0, small (1000*d by MULSU/MULS) or big (joint_rare does it all)
      "ldd %A[a], Z+%[od]\n\t" "ldd %B[a], Z+%[od]+1\n\t" "ldd %C[a], Z+%[od]+2\n\t" "ldd %D[a], Z+%[od]+3\n\t"
      "mov r0, %A[a]\n\t" "or r0, %B[a]\n\t" "or r0, %C[a]\n\t" "or r0, %D[a]\n\t"
      "brne 1f\n\t"
      "clr %A[b]\n\t" "clr %B[b]\n\t" "movw %C[b], %A[b]\n\t"
      "ld %[k], X+\n\t"
      "cpse %[k], __zero_reg__\n\t" "rjmp 3f\n\t"
      "ori %[f], 2\n\t" "rjmp 3f\n"
      "1:\n\t"
      // |delta| <= kEncoderMaxStep: delta + 64 <= 128 unsigned
      "movw %A[b], %A[a]\n\t" "movw %C[b], %C[a]\n\t" "ldi %[k], %[ms]\n\t"
      "add %A[b], %[k]\n\t" "adc %B[b], __zero_reg__\n\t" "adc %C[b], __zero_reg__\n\t" "adc %D[b], __zero_reg__\n\t"
      "ldi %[k], 2*%[ms]+1\n\t"
      "cp %A[b], %[k]\n\t" "cpc %B[b], __zero_reg__\n\t" "cpc %C[b], __zero_reg__\n\t" "cpc %D[b], __zero_reg__\n\t"
      "brcs 2f\n\t"
      "ldi %[f], 1\n\t" "rjmp 99f\n"
      "2:\n\t"
      // 1000 = 3 * 256 + 232; MULSU/MULS leave the product's sign in the carry
      "ldi %[k], 232\n\t" "mulsu %A[a], %[k]\n\t" "movw %A[b], r0\n\t" "sbc %C[b], %C[b]\n\t" "mov %D[b], %C[b]\n\t"
      "ldi %[k], 3\n\t" "muls %A[a], %[k]\n\t" "sbc %[k], %[k]\n\t"
      "add %B[b], r0\n\t" "adc %C[b], r1\n\t" "adc %D[b], %[k]\n\t" "clr __zero_reg__\n\t"
      "adiw r26, 1\n\t" "clr %[k]\n\t" "ori %[f], 2\n"
      "3:\n\t"
      // v += (target - v) >> 3; still = min(still + 1, 255)
      "ld %A[a], X+\n\t" "ld %B[a], X+\n\t" "ld %C[a], X+\n\t" "ld %D[a], X+\n\t"
      "sub %A[b], %A[a]\n\t" "sbc %B[b], %B[a]\n\t" "sbc %C[b], %C[a]\n\t" "sbc %D[b], %D[a]\n\t"
      "asr %D[b]\n\t" "ror %C[b]\n\t" "ror %B[b]\n\t" "ror %A[b]\n\t"
      "asr %D[b]\n\t" "ror %C[b]\n\t" "ror %B[b]\n\t" "ror %A[b]\n\t"
      "asr %D[b]\n\t" "ror %C[b]\n\t" "ror %B[b]\n\t" "ror %A[b]\n\t"
      "add %A[a], %A[b]\n\t" "adc %B[a], %B[b]\n\t" "adc %C[a], %C[b]\n\t" "adc %D[a], %D[b]\n\t"
      "st -X, %D[a]\n\t" "st -X, %C[a]\n\t" "st -X, %B[a]\n\t" "st -X, %A[a]\n\t"
      "cpi %[k], 0xFF\n\t" "breq 4f\n\t" "inc %[k]\n"
      "4:\n\t" "st -X, %[k]\n\t"
      // |v| > vel_limit: v >= 0 compares the limit with v; v < 0 takes the sign of v + limit
      "ldd %A[b], Y+%[ovl]\n\t" "ldd %B[b], Y+%[ovl]+1\n\t"
      "sbrc %D[a], 7\n\t" "rjmp 5f\n\t"
      "cp %A[b], %A[a]\n\t" "cpc %B[b], %B[a]\n\t" "cpc __zero_reg__, %C[a]\n\t" "cpc __zero_reg__, %D[a]\n\t"
      "brcc 6f\n\t" "ori %[f], 4\n\t" "rjmp 6f\n"
      "5:\n\t"
      "mov r0, %A[a]\n\t" "add r0, %A[b]\n\t" "mov r0, %B[a]\n\t" "adc r0, %B[b]\n\t"
      "mov r0, %C[a]\n\t" "adc r0, __zero_reg__\n\t" "mov r0, %D[a]\n\t" "adc r0, __zero_reg__\n\t"
      "sbrc r0, 7\n\t" "ori %[f], 4\n"
      "6:\n\t"
      // a new count (or none yet): the soft limits, and the stall reference = the setpoint
      "ldd %A[b], Z+%[op]\n\t" "ldd %B[b], Z+%[op]+1\n\t" "ldd %C[b], Z+%[op]+2\n\t" "ldd %D[b], Z+%[op]+3\n\t"
      "sbrs %[f], 1\n\t" "rjmp 7f\n\t"
      "sbrc %[j], 0\n\t" "adiw r28, 2\n\t"
      "ldd %A[a], Y+%[osmin]\n\t" "ldd %B[a], Y+%[osmin]+1\n\t" "ldd %C[a], Y+%[osmin]+2\n\t" "ldd %D[a], Y+%[osmin]+3\n\t"
      "cp %A[b], %A[a]\n\t" "cpc %B[b], %B[a]\n\t" "cpc %C[b], %C[a]\n\t" "cpc %D[b], %D[a]\n\t"
      "brge 61f\n\t" "ori %[f], 4\n"
      "61:\n\t"
      "ldd %A[a], Y+%[osmax]\n\t" "ldd %B[a], Y+%[osmax]+1\n\t" "ldd %C[a], Y+%[osmax]+2\n\t" "ldd %D[a], Y+%[osmax]+3\n\t"
      "cp %A[a], %A[b]\n\t" "cpc %B[a], %B[b]\n\t" "cpc %C[a], %C[b]\n\t" "cpc %D[a], %D[b]\n\t"
      "brge 62f\n\t" "ori %[f], 4\n"
      "62:\n\t"
      "sbrc %[j], 0\n\t" "sbiw r28, 2\n\t"
      "ldd %A[a], Z+%[os]+1\n\t" "ldd %B[a], Z+%[os]+2\n\t"
      "adiw r26, 5\n\t" "st X+, %A[a]\n\t" "st X, %B[a]\n\t" "sbiw r26, 6\n"
      "7:\n\t"
      // |round(sp) - pos| > ferr_limit: round = high word of sp + 0x8000 (bit 7 of byte 1 is the
      // carry), sign-extended; e = (C, D, A, B) little-endian
      "ldd %B[a], Z+%[os]+1\n\t" "ldd %C[a], Z+%[os]+2\n\t" "ldd %D[a], Z+%[os]+3\n\t"
      "lsl %B[a]\n\t" "adc %C[a], __zero_reg__\n\t" "adc %D[a], __zero_reg__\n\t"
      "mov %A[a], %D[a]\n\t" "lsl %A[a]\n\t" "sbc %A[a], %A[a]\n\t" "mov %B[a], %A[a]\n\t"
      "sub %C[a], %A[b]\n\t" "sbc %D[a], %B[b]\n\t" "sbc %A[a], %C[b]\n\t" "sbc %B[a], %D[b]\n\t"
      "ldd %A[b], Y+%[ofl]\n\t" "ldd %B[b], Y+%[ofl]+1\n\t"
      "sbrc %B[a], 7\n\t" "rjmp 8f\n\t"
      "cp %A[b], %C[a]\n\t" "cpc %B[b], %D[a]\n\t" "cpc __zero_reg__, %A[a]\n\t" "cpc __zero_reg__, %B[a]\n\t"
      "brcc 9f\n\t" "ori %[f], 4\n\t" "rjmp 9f\n"
      "8:\n\t"
      "mov r0, %C[a]\n\t" "add r0, %A[b]\n\t" "mov r0, %D[a]\n\t" "adc r0, %B[b]\n\t"
      "mov r0, %A[a]\n\t" "adc r0, __zero_reg__\n\t" "mov r0, %B[a]\n\t" "adc r0, __zero_reg__\n\t"
      "sbrc r0, 7\n\t" "ori %[f], 4\n"
      "9:\n\t"
      // |duty| > kEncoderFaultDuty (duty + D > 2 D unsigned), only without a count change (a
      // count change restarts the stall reference: nothing to check)
      "sbrc %[f], 1\n\t" "rjmp 10f\n\t"
      "movw %A[a], %A[du]\n\t"
      "subi %A[a], lo8(-%[fd])\n\t" "sbci %B[a], hi8(-%[fd])\n\t"
      "cpi %A[a], lo8(2*%[fd]+1)\n\t" "ldi %[k], hi8(2*%[fd]+1)\n\t" "cpc %B[a], %[k]\n\t"
      "brcs 10f\n\t"
      // pushing hard without a count: a rule can trip only after kEncoderFaultTicks ticks or
      // with stall_travel counts of travel (Q8) in the duty's direction; else nothing.
      // stall_travel[J] (1..127) is at Y + otr - J: past LDD's reach, so Y moves (nothing
      // reads Y after this); travel >= T * 256 is hi8(travel) >= T, and travel <= -T * 256
      // is travel < (-T) * 256 + 1.
      "ld %[k], X\n\t" "cpi %[k], 151\n\t" "brsh 12f\n\t"
      "ldd %C[a], Z+%[os]+1\n\t" "ldd %D[a], Z+%[os]+2\n\t"
      "adiw r26, 5\n\t" "ld %A[b], X+\n\t" "ld %B[b], X\n\t" "sbiw r26, 6\n\t"
      "sub %C[a], %A[b]\n\t" "sbc %D[a], %B[b]\n\t"
      "subi r28, lo8(-(%[otr]))\n\t" "sbci r29, hi8(-(%[otr]))\n\t"
      "sbrc %[j], 0\n\t" "sbiw r28, 1\n\t"
      "ld %[k], Y\n\t"
      "sbrc %B[du], 7\n\t" "rjmp 13f\n\t"
      "cp %D[a], %[k]\n\t" "brlt 10f\n\t" "rjmp 12f\n"
      "13:\n\t"
      "neg %[k]\n\t" "cpi %C[a], 1\n\t" "cpc %D[a], %[k]\n\t" "brge 10f\n"
      "12:\n\t" "ori %[f], 8\n"
      "10:\n\t"
      // the saturation timer: ++sat > kPwmSaturationTicks, or 0
      "adiw r26, 7\n\t"
      "tst %[sat]\n\t" "brne 11f\n\t"
      "st X+, __zero_reg__\n\t" "st X, __zero_reg__\n\t" "rjmp 99f\n"
      "11:\n\t"
      "ld %A[a], X+\n\t" "ld %B[a], X\n\t" "subi %A[a], 0xFF\n\t" "sbci %B[a], 0xFF\n\t"
      "st X, %B[a]\n\t" "st -X, %A[a]\n\t"
      "cpi %A[a], lo8(%[st]+1)\n\t" "ldi %[k], hi8(%[st]+1)\n\t" "cpc %B[a], %[k]\n\t"
      "brcs 99f\n\t" "ori %[f], 16\n"
      "99:"
      : [f] "=&d"(f), [k] "=&a"(k), [a] "=&a"(a), [b] "=&r"(b), "+x"(jp), "+y"(yp)
      : "z"(zp), [ms] "M"(kEncoderMaxStep), [j] "r"(J), [du] "r"(duty), [sat] "r"(sat),
        [od] "I"(offsetof(SupervisorInput, delta)), [op] "I"(offsetof(SupervisorInput, pos)),
        [os] "I"(offsetof(SupervisorInput, sp_q16)),
        [ovl] "I"(offsetof(Config, vel_limit)), [ofl] "I"(offsetof(Config, ferr_limit)),
        [osmin] "I"(offsetof(Config, soft_min)), [osmax] "I"(offsetof(Config, soft_max)),
        [fd] "i"(kEncoderFaultDuty), [st] "i"(kPwmSaturationTicks), [otr] "i"(offsetof(Config, stall_travel))
      : "memory");
  return f;
}

}  // namespace fivebar
#endif  // FIVEBAR_PORT_SUPERVISOR_JOINT
