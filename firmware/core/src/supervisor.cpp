// Supervisor checks.  All integer: no division, the velocity filter multiplies the
// count delta by the constant 1000 (ticks/s).  Shaped for the ATmega328P's tick budget
// of 2,000 cycles: each limit is one add and one unsigned compare in the common tick, and the
// trips (rare) are out of line.
#include "fivebar/supervisor.h"

#include <stddef.h>
#include <string.h>

#include "fivebar/fixed.h"
#include "fivebar/hal.h"
#include "fivebar/pid.h"

namespace fivebar {

void Supervisor::reset() {
  faults_ = 0;
  fault_value_ = 0;
  fault_joint_ = kNoJoint;
  for (uint8_t j = 0; j < kJoints; ++j) {
    js_[j].vel = 0;
    js_[j].still = 0;
    js_[j].sp_ref = 0;
    js_[j].sat = 0;
  }
  sync_noise();
  hb_left_ = 0;
  state_ = ST_DISARMED;  // motors off at power-on
  set_active();
}

// The noise window starts afresh (at reset and ClearFault): only new impossible
// transitions count.
void Supervisor::sync_noise() {
  for (uint8_t j = 0; j < kJoints; ++j) err_old_[j] = err_new_[j] = hal::encoder_errors(j);
  noise_left_ = kEncoderNoiseHalfWindow;
}

void Supervisor::set_state(uint8_t s) {
  if (s == state_) return;
  const uint8_t old = state_;
  state_ = s;
  set_active();
  if (s == ST_ARMED || s == ST_RUNNING) {
    for (uint8_t j = 0; j < kJoints; ++j) js_[j].sat = 0;
  }
  post_event(EV_STATE_CHANGE, kNoJoint, old);
}

void Supervisor::trip(uint32_t bit, uint8_t joint, int32_t value) {
  if (faults_ & bit) return;  // already latched: no event flood
  if (faults_ == 0) {
    fault_joint_ = joint;
    fault_value_ = value;
  }
  faults_ |= bit;
  if (state_ != ST_FAULT) {
    const uint8_t old = state_;
    state_ = ST_FAULT;
    active_ = 0;
    post_event(EV_FAULT, joint, value);
    post_event(EV_STATE_CHANGE, kNoJoint, old);
  } else {
    post_event(EV_FAULT, joint, value);
  }
}

uint8_t Supervisor::clear(bool estop_input) {
  if (state_ != ST_FAULT) return E_BAD_STATE;
  if (estop_input) return E_FAULT_ACTIVE;  // the cause persists
  faults_ = 0;
  fault_joint_ = kNoJoint;
  fault_value_ = 0;
  sync_noise();
  post_event(EV_FAULT_CLEARED, kNoJoint, 0);
  set_state(ST_DISARMED);
  return E_OK;
}

namespace {

union S32 {  // little-endian views (config.h refuses big-endian targets)
  int32_t s;
  struct { uint16_t lo; int16_t hi; } h;
  uint8_t b[4];
};

// round(sp_q16) in counts: hi16(sp + 0x8000), wrapping like int32 (the high word of a sum:
// three byte additions, no shift).
__attribute__((always_inline)) inline int16_t round_q16(int32_t sp_q16) {
  S32 x;
  x.s = static_cast<int32_t>(static_cast<uint32_t>(sp_q16) + 0x8000u);
  return x.h.hi;
}

// 1000 * sat16(d), out of line: for a step beyond kEncoderMaxStep (which trips anyway) and
// while the motors are off.
FIVEBAR_NOINLINE int32_t mul_1000_big(int32_t d) { return pq::mul_1000_sat16(d); }

template <typename T>
inline T ld(const uint8_t* p) {
  T v;
  memcpy(&v, p, sizeof v);
  return v;
}

// |v| > lim as one add and one unsigned compare: v in [-lim, lim] maps to [0, 2 lim].
__attribute__((always_inline)) inline bool beyond(int32_t v, uint16_t lim) {
  return static_cast<uint32_t>(v) + lim > 2ul * lim;
}

// Following error in counts (setpoint rounded to the nearest count), wrapping like int32.
__attribute__((always_inline)) inline int32_t following_error(int32_t sp_q16, int32_t pos) {
  return static_cast<int32_t>(static_cast<uint32_t>(static_cast<int32_t>(round_q16(sp_q16))) -
                              static_cast<uint32_t>(pos));
}

}  // namespace

// Speed estimate in counts/s: v += (1000*sat16(delta) - v) / 8 (8 ms time constant; a step
// beyond kEncoderMaxStep trips ENCODER anyway).  The joint is a template argument: with LTO
// every address is a constant.

// What a joint's common pass found (joint_rare() acts on it).
enum : uint8_t { K_BIG = 1, K_NEW = 2, K_LIM = 4, K_PUSH = 8, K_SAT = 16 };
static_assert(K_BIG == 1 && K_NEW == 2 && K_LIM == 4 && K_PUSH == 8 && K_SAT == 16,
              "a port's joint_flags writes these values");

#if !FIVEBAR_PORT_SUPERVISOR_JOINT  // else the port's (firmware/hal/avr/asm_supervisor.cpp)
// The common pass of a joint: the speed filter, the count-change bookkeeping, the limits as
// range tests, the duty and saturation tests; what it finds goes to joint_rare().
template <uint8_t J>
__attribute__((always_inline)) inline uint8_t Supervisor::joint_flags(const Config& c, const SupervisorInput& in) {
  Joint& js = js_[J];
  const int32_t delta = in.delta[J];
  uint8_t f = 0;
  int32_t target = 0;
  uint8_t n = js.still;  // 0 = no reference yet (first tick with the motors on)
  if (delta != 0) {
    if (static_cast<uint32_t>(delta) + static_cast<uint32_t>(kEncoderMaxStep) > 2u * kEncoderMaxStep) return K_BIG;
    target = pq::mul_1000_i8(static_cast<int8_t>(delta));
    n = 0;
    f = K_NEW;
  } else if (n == 0) {
    f = K_NEW;
  }
  int32_t v = js.vel;
  v += pq::asr3_32(target - v);
  js.vel = v;
  if (n != 0xFF) ++n;
  js.still = n;
  if (beyond(v, c.vel_limit[J])) f |= K_LIM;
  const int32_t pos = in.pos[J];
  const int32_t sp = in.sp_q16[J];
  if (f & K_NEW) {
    // The position changed (or is new): the soft limits.  An unchanged count passed them
    // last tick, and the limits only change while the motors are off.
    if (pos < c.soft_min[J] || pos > c.soft_max[J]) f |= K_LIM;
    js.sp_ref = static_cast<int16_t>(static_cast<uint32_t>(sp) >> 8);  // the stall reference
  }
  if (beyond(following_error(sp, pos), c.ferr_limit[J])) f |= K_LIM;
  const int16_t duty = in.duty[J];
  // (a count change restarts the stall reference: nothing to check then)
  if (!(f & K_NEW) && static_cast<uint16_t>(static_cast<uint16_t>(duty) + kEncoderFaultDuty) > 2u * kEncoderFaultDuty)
    f |= K_PUSH;
  if (in.saturated[J]) {
    if (++js.sat > kPwmSaturationTicks) f |= K_SAT;
  } else {
    js.sat = 0;
  }
  return f;
}
#endif

template <uint8_t J>
__attribute__((always_inline)) inline void Supervisor::check_joint(const Config& c, const SupervisorInput& in) {
#if FIVEBAR_PORT_SUPERVISOR_JOINT
  // Z: the joint's pos (delta at +8, sp at +16); Y: the Config + 2J (vel_limit at +44,
  // ferr_limit at +48; soft_min at +28 + 2J: the asm steps Y by 2 for joint 1).  Constant
  // addresses here (J is a template argument), so the callee does no index arithmetic.
  const uint8_t f = joint_flags(reinterpret_cast<const uint8_t*>(&in) + 4 * J, reinterpret_cast<const uint8_t*>(&c) + 2 * J,
                                &js_[J], in.duty[J], J, in.saturated[J]);
#else
  const uint8_t f = joint_flags<J>(c, in);
#endif
  if (f) joint_rare(c, in, J, f);
}

// A joint's pass found something (rare): trips in the order of the fault table (the limits
// re-checked one by one, first fault's value kept), or a stall check.
void Supervisor::joint_rare(const Config& c, const SupervisorInput& in, uint8_t j, uint8_t f) {
  if (f & K_BIG) filter_big(in, j);  // a step beyond kEncoderMaxStep: the speed saturates it to int16
  if (f & (K_BIG | K_LIM)) {
    trip_limits(c, in, j);
    return;
  }
  const uint8_t* const in4 = reinterpret_cast<const uint8_t*>(&in) + 4 * j;
  const int16_t duty = ld<int16_t>(in4 - 2 * j + offsetof(SupervisorInput, duty));
  if (f & K_PUSH) {
    // Stall / blind encoder (supervisor.h): the PID pushes hard.
    const int32_t sp = ld<int32_t>(in4 + offsetof(SupervisorInput, sp_q16));
    const int32_t ferr = following_error(sp, ld<int32_t>(in4 + offsetof(SupervisorInput, pos)));
    const Joint& js = js_[j];
    const int16_t travel = static_cast<int16_t>(static_cast<uint16_t>(static_cast<uint32_t>(sp) >> 8) -
                                                static_cast<uint16_t>(js.sp_ref));
    // The thresholds are Configure's (the host scales them by the encoder's counts per degree).
    const uint8_t* const cj = reinterpret_cast<const uint8_t*>(&c) + j;
    const uint8_t tr = *(cj + offsetof(Config, stall_travel));  // 1..127 (config.cpp)
    const int16_t lim = static_cast<int16_t>(static_cast<uint16_t>(tr) << 8);  // Q8
    if (duty > 0 ? (travel >= lim && ferr >= tr)
                 : (travel <= static_cast<int16_t>(-lim) && ferr <= -static_cast<int32_t>(tr))) {
      // the joint does not follow and the count cannot tell why: a stall or a blind encoder
      trip(F_FOLLOWING_ERROR, j, ferr);
      trip(F_ENCODER, j, duty);
    }
    if (js.still > kEncoderFaultTicks && beyond(ferr, *(cj + offsetof(Config, hold_error))))
      trip(F_ENCODER, j, duty);  // a stall while holding
  }
  if (f & K_SAT) trip(F_PWM_SATURATION, j, duty);
}

// The speed estimate for any step (while the motors are off, and for big steps).
void Supervisor::filter_big(const SupervisorInput& in, uint8_t j) {
  int32_t& v = js_[j].vel;
  v += pq::asr3_32(mul_1000_big(in.delta[j]) - v);
}

// Encoder noise (any state): hal::encoder_errors rose by kEncoderNoiseErrors or more since
// the reference taken 50..100 ticks ago, so any 4 impossible transitions within 50 ms trip
// at the 4th (a clean encoder never makes one).  Value: the errors seen in the window.
template <uint8_t J>
__attribute__((always_inline)) inline void Supervisor::check_noise(uint8_t refresh) {
  const uint8_t e = hal::encoder_errors(J);
  const uint8_t seen = static_cast<uint8_t>(e - err_old_[J]);
  if (seen >= kEncoderNoiseErrors) trip(F_ENCODER, J, seen);
  if (refresh) {
    err_old_[J] = err_new_[J];
    err_new_[J] = e;
  }
}

void Supervisor::check(const Config& c, const SupervisorInput& in) {
  if (hb_left_) --hb_left_;
  if (in.estop) trip(F_ESTOP, kNoJoint, 1);
  {
    uint8_t refresh = 0;
    if (--noise_left_ == 0) {
      noise_left_ = kEncoderNoiseHalfWindow;
      refresh = 1;
    }
    check_noise<0>(refresh);
    check_noise<1>(refresh);
  }
  if (!motors_active()) {  // the speed estimate runs in every state
    filter_big(in, 0);
    filter_big(in, 1);
    js_[0].still = js_[1].still = 0;  // the first tick with the motors on checks everything
    return;
  }
  if (in.overrun) trip(F_TICK_OVERRUN, kNoJoint, in.overrun_cycles);
  if (hb_left_ == 0) trip(F_HEARTBEAT, kNoJoint, c.heartbeat_timeout_ms);
  check_joint<0>(c, in);
  check_joint<1>(c, in);
}

void Supervisor::trip_limits(const Config& c, const SupervisorInput& in, uint8_t j) {
  // (Compact rather than fast: one base pointer per array stride.)
  const uint8_t* const c2 = reinterpret_cast<const uint8_t*>(&c) + 2 * j;
  const uint8_t* const c4 = c2 + 2 * j;
  const uint8_t* const in4 = reinterpret_cast<const uint8_t*>(&in) + 4 * j;
  const int32_t pos = ld<int32_t>(in4 + offsetof(SupervisorInput, pos));
  const int32_t delta = ld<int32_t>(in4 + offsetof(SupervisorInput, delta));
  const int32_t ferr = static_cast<int32_t>(
      static_cast<uint32_t>(static_cast<int32_t>(round_q16(ld<int32_t>(in4 + offsetof(SupervisorInput, sp_q16))))) -
      static_cast<uint32_t>(pos));
  const int32_t vel = js_[j].vel;
  if (pos < ld<int32_t>(c4 + offsetof(Config, soft_min)) || pos > ld<int32_t>(c4 + offsetof(Config, soft_max)))
    trip(F_SOFT_LIMIT, j, pos);
  if (beyond(ferr, ld<uint16_t>(c2 + offsetof(Config, ferr_limit)))) trip(F_FOLLOWING_ERROR, j, ferr);
  if (beyond(vel, ld<uint16_t>(c2 + offsetof(Config, vel_limit)))) trip(F_VELOCITY_LIMIT, j, vel);
  if (beyond(delta, static_cast<uint16_t>(kEncoderMaxStep))) trip(F_ENCODER, j, delta);
}

}  // namespace fivebar
