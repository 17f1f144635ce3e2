// Homing against the mechanical stops: fivebar/homing.h.
#include "fivebar/homing.h"

#include "fivebar/codes.h"
#include "fivebar/core.h"
#include "fivebar/fixed.h"

namespace fivebar {

namespace {

// count << 16, wrapping like the Q16 setpoints (counts are taken mod 2^16 there).
inline int32_t q16_of(int32_t counts) { return static_cast<int32_t>(static_cast<uint32_t>(counts) << 16); }

// |s| as unsigned (defined for INT32_MIN too: a hostile argument must not overflow).
inline uint32_t mag32(int32_t s) { return s < 0 ? 0u - static_cast<uint32_t>(s) : static_cast<uint32_t>(s); }

// Leaves HOMING for HOLD at h.hold.  The Player shares the homing state's bytes: the counts
// are copied out before hold_counts() overwrites them.
void hold_here(Core& c) {
  const int32_t hold[kJoints] = {c.homing.hold[0], c.homing.hold[1]};
  c.player.hold_counts(hold);
  c.sup.set_state(ST_HOLD);
}

// Starts the seek of joint j from where it is.
void seek(Core& c, uint8_t j) {
  Homing& h = c.homing;
  h.joint = j;
  h.phase = HOME_SEEK;
  h.start = c.pos[j];
  h.sp_q16 = q16_of(c.pos[j]);
  h.still = 0;
  h.ticks = 0;
  h.amps_q4 = 0;
  h.moved = 0;
  c.pid[j].reset();
}

}  // namespace

uint8_t home_check(const HomeArgs& a) {
  if (a.first_joint >= kJoints) return 1;
  for (uint8_t j = 0; j < kJoints; ++j)
    if (a.step_q16[j] == 0 || mag32(a.step_q16[j]) > (static_cast<uint32_t>(kEncoderMaxStep) << 16)) return 2;
  if (a.duty_limit == 0 || a.duty_limit > static_cast<uint16_t>(kEncoderFaultDuty)) return 3;
  if (a.detect_ma == 0) return 4;
  if (a.still_ticks == 0) return 5;
  if (a.max_ticks == 0) return 8;
  if (a.min_travel == 0) return 9;
  return 0;
}

uint8_t home_begin(Core& c) {
  const uint8_t st = c.sup.state();
  if (st == ST_FAULT) return E_FAULT_ACTIVE;
  if (st != ST_DISARMED) return E_BAD_STATE;
  if (!c.power.calibrated()) return E_BUSY;  // the sense zero is still being taken
  Homing& h = c.homing;  // its arguments are in place (commands.cpp wrote them in DISARMED)
  for (uint8_t k = 0; k < kJoints; ++k) {
    h.hold[k] = c.pos[k];
    c.pid[k].reset();
  }
  seek(c, h.a.first_joint);
  c.sup.kick_heartbeat(c.cfg.heartbeat_timeout_ms);
  c.sup.set_state(ST_HOMING);
  return E_OK;
}

void home_stop(Core& c) {
  Homing& h = c.homing;
  h.hold[h.joint] = c.pos[h.joint];  // where it is: no jump of the setpoint
  const uint8_t j = h.joint;
  hold_here(c);
  post_event(EV_HOMING_FAILED, j, 2);
}

void home_step(Core& c) {
  Homing& h = c.homing;
  const uint8_t j = h.joint;
  const uint8_t o = static_cast<uint8_t>(1 - j);
  PidInput& po = c.pin[o];
  po.sp_q16 = q16_of(h.hold[o]);
  po.vel_q48 = 0;
  po.g_q20 = 0;
  int32_t step = h.a.step_q16[j];
  PidInput& pj = c.pin[j];
  if (h.phase == HOME_SEEK) {
    const int16_t ma = c.power.current_ma(j);
    const int32_t amps = ma < 0 ? -static_cast<int32_t>(ma) : ma;
    h.amps_q4 += amps - (h.amps_q4 >> 4);
    const int32_t travel = wrap_add32(c.pos[j], wrap_neg32(h.start));
    if (mag32(travel) >= h.a.min_travel) h.moved = 1;
    // The stop: pushing at the low limit (the current is there) and not moving.
    if (h.moved && c.sin.delta[j] == 0 && (h.amps_q4 >> 4) >= static_cast<int32_t>(h.a.detect_ma)) {
      if (h.still != 0xFFFF) ++h.still;
    } else {
      h.still = 0;
    }
    if (h.still >= h.a.still_ticks) {
      // Latch: this count is the stop.  The offset shifts so that pos reads stop_count here,
      // and the setpoint goes to the stop (no push left, nothing to unwind in the PID).
      const int32_t was = c.pos[j];
      const int32_t stop = h.a.stop_count[j];
      c.offset[j] = wrap_add32(c.offset[j], wrap_add32(stop, wrap_neg32(was)));
      c.pos[j] = stop;
      c.sin.pos[j] = stop;
      pj.pos = stop;
      c.pid[j].reset();
      h.sp_q16 = q16_of(stop);
      c.homed = static_cast<uint8_t>(c.homed | (1u << j));
      if (c.homed == (1u << kJoints) - 1u) c.zeroed = true;  // both joints referenced
      post_event(EV_HOMED, j, was);
      h.phase = HOME_BACKOFF;
    } else if (++h.ticks >= h.a.max_ticks) {
      h.hold[j] = c.pos[j];
      pj.sp_q16 = q16_of(h.hold[j]);
      pj.vel_q48 = 0;
      pj.g_q20 = 0;
      hold_here(c);
      post_event(EV_HOMING_FAILED, j, 1);
      return;
    } else {
      h.sp_q16 = static_cast<int32_t>(static_cast<uint32_t>(h.sp_q16) + static_cast<uint32_t>(step));
    }
  }
  if (h.phase == HOME_BACKOFF) {
    const int32_t target = q16_of(h.a.backoff_count[j]);
    const int32_t rem = static_cast<int32_t>(static_cast<uint32_t>(target) - static_cast<uint32_t>(h.sp_q16));
    const int32_t mag = static_cast<int32_t>(mag32(step));  // <= 64 << 16 (home_check)
    if (mag32(rem) <= static_cast<uint32_t>(mag)) {
      h.sp_q16 = target;
      step = 0;
      h.hold[j] = h.a.backoff_count[j];
      if (j == h.a.first_joint) {
        pj.sp_q16 = target;
        pj.vel_q48 = 0;
        pj.g_q20 = 0;
        seek(c, o);  // the other joint's turn; this one holds at its back-off count
        return;
      }
      pj.sp_q16 = target;
      pj.vel_q48 = 0;
      pj.g_q20 = 0;
      hold_here(c);  // both done: HOLD at the back-off pose
      return;
    }
    step = rem < 0 ? -mag : mag;
    h.sp_q16 = static_cast<int32_t>(static_cast<uint32_t>(h.sp_q16) + static_cast<uint32_t>(step));
  }
  pj.sp_q16 = h.sp_q16;
  // No velocity feed-forward: at homing speed it is a few duty (and a 64-bit shift would pull
  // in a libgcc helper the AVR build keeps out).
  pj.vel_q48 = 0;
  pj.g_q20 = 0;
}

int16_t home_clamp(const Core& c, uint8_t j, int16_t duty) {
  if (j != c.homing.joint) return duty;
  const int16_t lim = static_cast<int16_t>(c.homing.a.duty_limit);
  return duty > lim ? lim : (duty < -lim ? static_cast<int16_t>(-lim) : duty);
}

}  // namespace fivebar
