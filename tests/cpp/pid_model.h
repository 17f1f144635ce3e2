// The README's PID formula in plain 64-bit arithmetic (floor divisions): the model that
// tests/cpp/test_pid.cpp and tests/avr/pid_vectors.cpp (native half) check Pid::update
// against.  The one wrap is made explicit: kd*verr + kff*vsp is summed as int32, as the
// firmware does (with kd, kff up to 65535 it can pass 2^31).
#ifndef FIVEBAR_TESTS_PID_MODEL_H
#define FIVEBAR_TESTS_PID_MODEL_H

#include <stdint.h>

#include "fivebar/config.h"
#include "fivebar/pid.h"

namespace pid_model {

inline int64_t floor_div(int64_t a, int64_t b) {  // b > 0
  const int64_t q = a / b;
  return (a % b != 0 && a < 0) ? q - 1 : q;
}
inline int64_t clamp64(int64_t v, int64_t lo, int64_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

struct Model {
  int64_t i_q16 = 0, v_q12 = 0;
  int16_t update(const fivebar::Config& c, int j, const fivebar::PidInput& in, bool& sat) {
    const int64_t e = clamp64(floor_div(int64_t(in.sp_q16) - int64_t(in.pos) * 65536, 256), -32768, 32767);  // Q8
    const int64_t vsp = clamp64(floor_div(in.vel_q48, int64_t(1) << 36), -32768, 32767);  // Q48 -> Q12
    v_q12 += floor_div(clamp64(in.vel, -3, 3) * 4096 - v_q12, 8);
    const int64_t verr = clamp64(vsp - v_q12, -32768, 32767);
    const int64_t dff = static_cast<int32_t>(static_cast<uint32_t>(int64_t(c.kd[j]) * verr + int64_t(c.kff[j]) * vsp));
    int64_t u = int64_t(c.kp[j]) * e + floor_div(dff, 16);
    if (in.gravity) u += floor_div(in.g_q20, 16);
    const int64_t lim = c.pwm_limit[j];
    const int64_t pre = floor_div(u + i_q16, 65536);
    if (!((e > 0 && pre >= lim) || (e < 0 && pre < -lim)))
      i_q16 = clamp64(i_q16 + int64_t(c.ki[j]) * e, -int64_t(c.i_limit[j]) * 256, int64_t(c.i_limit[j]) * 256);
    const int64_t duty = floor_div(u + i_q16, 65536);
    sat = duty >= lim || duty < -lim;
    return static_cast<int16_t>(clamp64(duty, -lim, lim));
  }
};

}  // namespace pid_model

#endif  // FIVEBAR_TESTS_PID_MODEL_H
