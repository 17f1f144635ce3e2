// Supervisor::check over a fixed pseudo-random tick sequence, printed as digests.  Built twice
// by tests/test_supervisor_avr.py: for the ATmega328P (run in simavr: the AVR port's
// joint_flags, firmware/hal/avr/asm_supervisor.cpp) and natively (the C++ reference in
// supervisor.cpp), which must print the same lines.
//
// Every tick's digest takes the state, the latched faults, the first fault's joint and value,
// every event posted and both joints' records (speed, ticks still, stall reference,
// saturation count).  After a trip the run clears the fault and re-arms, so every limit
// trips many times.  Output: "blk <n> <digest>" every 1,000 ticks, "trip <bit> <count>" per
// fault bit, "ticks <n>", "cycles_max <n>" (AVR only), "end".
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fivebar/config.h"
#include "fivebar/hal.h"
#include "fivebar/supervisor.h"

#if defined(__AVR__)
#include "avr_bare_console.h"
#endif

using namespace fivebar;

namespace {

uint32_t rng = 0x2545F491u;
uint32_t rnd() {  // xorshift32: the same sequence everywhere
  rng ^= rng << 13;
  rng ^= rng >> 17;
  rng ^= rng << 5;
  return rng;
}
int32_t rnd_range(int32_t lo, int32_t hi) {
  return lo + static_cast<int32_t>(rnd() % static_cast<uint32_t>(hi - lo + 1));
}
int32_t sign(int32_t v) { return (rnd() & 1) ? v : -v; }

uint32_t fnv = 2166136261u;
void mix(uint32_t v, uint8_t n) {
  for (uint8_t b = 0; b < n; ++b) {
    fnv ^= (v >> (8 * b)) & 0xFF;
    fnv *= 16777619u;
  }
}

uint8_t g_enc_err[kJoints];
uint16_t g_trips[16];
#if defined(__AVR__)
uint16_t cycles_max = 0;
#endif

}  // namespace

namespace fivebar {
void post_event(uint8_t kind, uint8_t joint, int32_t value) {
  mix(kind, 1);
  mix(joint, 1);
  mix(static_cast<uint32_t>(value), 4);
}
namespace hal {
uint8_t encoder_errors(uint8_t joint) { return g_enc_err[joint]; }
}  // namespace hal
}  // namespace fivebar

namespace {

void random_config(Config& c) {
  config_defaults(c);
  for (uint8_t j = 0; j < kJoints; ++j) {
    c.vel_limit[j] = static_cast<uint16_t>(rnd_range(50, 30000));
    c.ferr_limit[j] = static_cast<uint16_t>((rnd() & 3) ? rnd_range(1, 60) : rnd_range(1, 5000));
    c.soft_min[j] = rnd_range(-30000, 1000);  // setpoints are Q16 counts: |counts| < 2^15
    c.soft_max[j] = c.soft_min[j] + rnd_range(1, 30000);
    // the stall / hold thresholds over their whole Configure range (config.cpp), often small
    c.stall_travel[j] = static_cast<uint8_t>((rnd() & 1) ? rnd_range(1, 6) : rnd_range(1, 127));
    c.hold_error[j] = static_cast<uint8_t>((rnd() & 1) ? rnd_range(1, 12) : rnd_range(1, 255));
  }
}

// A count step: mostly none or one count, sometimes around the +-64 plausibility edge or wild.
int32_t random_delta() {
  const uint8_t r = static_cast<uint8_t>(rnd());
  if (r < 128) return 0;
  if (r < 224) return sign(1);
  if (r < 240) return sign(rnd_range(2, 3));
  if (r < 248) return rnd_range(-70, 70);
  if (r < 254) return sign(rnd_range(62, 66));
  return static_cast<int32_t>(rnd());
}

// Phases of 300..600 ticks: NOISY (every rule gets close to its edge), CALM (nothing trips
// unless a saturation run lasts 250 ticks), STUCK (no count, the duty above the stall
// threshold: the hold rule after 150 ticks).
enum Phase : uint8_t { NOISY, CALM, STUCK };
}  // namespace

int main() {
#if defined(__AVR__)
  bare_console_init();
#endif
  static Config c;
  static Supervisor s;
  static SupervisorInput in;
  static int32_t pos[kJoints];
  static uint8_t sat_run[kJoints];
  uint8_t phase = NOISY;
  uint16_t phase_left = 0;
  random_config(c);
  s.reset();
  s.set_state(ST_RUNNING);
  for (uint8_t j = 0; j < kJoints; ++j) pos[j] = c.soft_min[j] / 2 + c.soft_max[j] / 2;
  const uint16_t kBlocks = 24;
  uint32_t ticks = 0;
  for (uint16_t blk = 0; blk < kBlocks; ++blk) {
    for (uint16_t t = 0; t < 1000; ++t, ++ticks) {
      if ((rnd() & 1023) == 0) random_config(c);
      if (phase_left-- == 0) {
        phase_left = static_cast<uint16_t>(rnd_range(300, 600));
        const uint8_t r = static_cast<uint8_t>(rnd() % 5);  // 2 in 5 noisy, 2 calm, 1 stuck
        phase = r < 2 ? NOISY : (r < 4 ? CALM : STUCK);
        for (uint8_t j = 0; j < kJoints; ++j) sat_run[j] = static_cast<uint8_t>(rnd() & 1);
      }
      const bool noisy = phase == NOISY;
      for (uint8_t j = 0; j < kJoints; ++j) {
        const uint8_t r = static_cast<uint8_t>(rnd() & 63);
        const bool edge = noisy && r < 2;
        if (edge) pos[j] = (r == 0 ? c.soft_min[j] : c.soft_max[j]) + rnd_range(-2, 2);  // at the soft limits
        int32_t d = phase == STUCK ? 0 : (noisy ? random_delta() : ((rnd() & 3) == 0 ? sign(1) : 0));
        in.delta[j] = d;
        pos[j] = static_cast<int32_t>(static_cast<uint32_t>(pos[j]) + static_cast<uint32_t>(d));
        if (!edge && (pos[j] < c.soft_min[j] || pos[j] > c.soft_max[j]))  // back inside, unseen
          pos[j] = c.soft_min[j] / 2 + c.soft_max[j] / 2;
        in.pos[j] = pos[j];
        // The setpoint: near the count (inside and just outside ferr_limit), now and then wild;
        // calm: well inside; stuck: 1..4 counts past hold_error ahead in the duty's direction,
        // when the limit allows.
        const int32_t lim = static_cast<int32_t>(c.ferr_limit[j]);
        int32_t off;
        if (noisy) {
          off = (rnd() & 31) ? rnd_range(-(lim + 4) * 256, (lim + 4) * 256) * 256 + rnd_range(0, 255)
                             : static_cast<int32_t>(rnd());
        } else if (phase == CALM) {
          off = rnd_range(-lim * 128, lim * 128) * 256;
        } else {
          const int32_t h = c.hold_error[j];
          off = rnd_range(lim > h + 4 ? (h + 1) * 256 : 0, lim > h + 4 ? (h + 4) * 256 : lim * 128) * 256;
        }
        const bool push_down = phase == STUCK && (j ^ (phase_left & 1));
        if (push_down) off = -off;
        in.sp_q16[j] = static_cast<int32_t>((static_cast<uint32_t>(pos[j]) << 16) + static_cast<uint32_t>(off));
        if (phase == STUCK && (rnd() & 3) == 0) {
          // exactly stall_travel counts (Q8) from the stall reference, or one Q8 step short: the
          // stall rule's edges (the asm's compare against T * 256 on either side)
          const int32_t t8 = static_cast<int32_t>(c.stall_travel[j]) * 256 - static_cast<int32_t>(rnd() & 1);
          const uint16_t r16 = static_cast<uint16_t>(static_cast<uint16_t>(s.stall_ref(j)) +
                                                     static_cast<uint16_t>(push_down ? -t8 : t8));
          const int32_t base = pos[j] * 256;  // |pos| < 2^15: the Q8 count fits
          const int32_t v = base + static_cast<int16_t>(static_cast<uint16_t>(r16 - static_cast<uint16_t>(base)));
          in.sp_q16[j] = static_cast<int32_t>(static_cast<uint32_t>(v) * 256u + (rnd() & 255));
        }
        if (phase == STUCK) {
          in.duty[j] = static_cast<int16_t>(push_down ? -rnd_range(401, 700) : rnd_range(401, 700));
        } else if (phase == CALM) {
          in.duty[j] = static_cast<int16_t>(rnd_range(-300, 300));
        } else {
          switch (rnd() & 7) {
            case 0: in.duty[j] = 0; break;
            case 1: case 2: in.duty[j] = static_cast<int16_t>(sign(rnd_range(398, 402))); break;
            case 3: in.duty[j] = static_cast<int16_t>(rnd()); break;
            default: in.duty[j] = static_cast<int16_t>(rnd_range(-1024, 1024));
          }
        }
        in.saturated[j] = sat_run[j] ? (phase == CALM || (rnd() & 63) != 0) : (rnd() & 7) == 0;
        if (noisy && (rnd() & 127) == 0) ++g_enc_err[j];
      }
      in.estop = noisy && (rnd() & 4095) == 0;
      in.overrun = noisy && (rnd() & 2047) == 0;
      in.overrun_cycles = static_cast<uint16_t>(rnd());
      if (!noisy || (rnd() & 4095) != 0) s.kick_heartbeat(1000);
#if defined(__AVR__)
      const uint16_t t0 = TCNT1;
#endif
      s.check(c, in);
#if defined(__AVR__)
      const uint16_t dt = static_cast<uint16_t>(TCNT1 - t0);
      if (dt > cycles_max) cycles_max = dt;
#endif
      mix(s.state(), 1);
      mix(s.faults(), 4);
      mix(s.fault_joint(), 1);
      mix(static_cast<uint32_t>(s.fault_value()), 4);
      for (uint8_t j = 0; j < kJoints; ++j) {
        mix(static_cast<uint32_t>(s.speed(j)), 4);
        mix(s.still_ticks(j), 1);
        mix(static_cast<uint16_t>(s.stall_ref(j)), 2);
        mix(s.sat_ticks(j), 2);
      }
      if (s.state() == ST_FAULT) {
        for (uint8_t b = 0; b < 16; ++b)
          if (s.faults() & (1ul << b)) ++g_trips[b];
        s.clear(false);
        s.set_state((rnd() & 3) == 0 ? ST_ARMED : ((rnd() & 1) ? ST_RUNNING : ST_HOLD));
      } else if ((rnd() & 255) == 0) {
        s.set_state(ST_DISARMED);  // a few ticks with the motors off (the speed filter only)
      } else if (s.state() == ST_DISARMED && (rnd() & 7) == 0) {
        s.set_state(ST_RUNNING);
      }
    }
    printf("blk %u %08lx\n", blk, static_cast<unsigned long>(fnv));
  }
  for (uint8_t b = 0; b < 16; ++b) printf("trip %u %u\n", b, g_trips[b]);
  printf("ticks %lu\n", static_cast<unsigned long>(ticks));
#if defined(__AVR__)
  printf("cycles_max %u\n", cycles_max);
  printf("end\n");
  bare_exit();
#else
  printf("end\n");
  return 0;
#endif
}
