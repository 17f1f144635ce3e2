// Safety supervisor: the state machine and the per-tick fault checks.  Faults are
// latched bits naming their cause, with the joint and the value that tripped
// (first fault wins); the tick writes PWM 0 and disables the driver in the same tick.
#ifndef FIVEBAR_SUPERVISOR_H
#define FIVEBAR_SUPERVISOR_H

#include <stdint.h>

#include "fivebar/codes.h"
#include "fivebar/config.h"
#include "fivebar/fixed.h"
#include "fivebar/pid.h"

namespace fivebar {

// Stall / blind-encoder checks (constants in config.h, thresholds in Configure).  The count
// is the only motion sensor, so a jammed joint and a cut encoder wire look the same: high
// duty, no count.  Per joint the supervisor keeps the setpoint (Q8 counts) of the tick of the
// last count change.  Without a count change since then, while |duty| > kEncoderFaultDuty:
// (a) STALL: the setpoint has moved Config::stall_travel counts or more away from there in
//     the direction the PID pushes, and the rounded error is stall_travel counts or more on
//     that side.  A joint that follows crosses a count boundary about once per count of
//     travel; this PID's stick-slip stretches that past 2 counts on healthy runs with the
//     34:1 gearmotor (2 counts tripped bench/bench_tracking.py at 2.3 and 2.6 counts of error;
//     docs/safety.md H-STALL), so 3 there, and both conditions are needed.  Latches
//     FOLLOWING_ERROR (value: the error) and ENCODER (the count may be what failed: the zero
//     is dropped).
// (b) HOLD: more than kEncoderFaultTicks ticks since the last count and |following error|
//     above Config::hold_error counts (a stall while holding): ENCODER, value the duty.
// Stick-slip is an angle of the link, not a number of counts: a finer encoder (a higher gear
// ratio) needs more counts for the same angle, so the host sends both thresholds in Configure
// scaled by its counts per degree (host/fivebar_host/link/config.py).  The defaults (no
// Configure) are the 34:1 gearmotor's (4.535 counts/deg):
constexpr uint8_t kEncoderStallTravel = 3;   // counts (0.66 deg) of setpoint travel without a count
constexpr uint8_t kEncoderHoldError = 8;     // counts (1.8 deg) of following error while holding

// What the tick measured, for the checks.
struct SupervisorInput {
  int32_t pos[kJoints];     // counts
  int32_t delta[kJoints];   // counts in this tick
  int32_t sp_q16[kJoints];  // setpoint, counts Q16
  int16_t duty[kJoints];    // PID output (before the motor sign)
  bool saturated[kJoints];  // PID output at its limit
  bool estop;               // e-stop input
  bool overrun;             // a tick overran since the last check
  uint16_t overrun_cycles;  // the overrunning tick's length (0 = re-entry)
};

// Event sink (implemented by firmware.cpp: the tick's event ring).
void post_event(uint8_t kind, uint8_t joint, int32_t value);

static_assert(ST_ARMED + 1 == ST_RUNNING && ST_RUNNING + 1 == ST_HOLD, "motors_active() tests a range");

class Supervisor {
 public:
  void reset();
  uint8_t state() const { return state_; }
  // ARMED, RUNNING, HOLD or HOMING: kept by every state change (set_active), so the tick's
  // several tests are one load each (the AVR's main loop has few cycles to spare).
  bool motors_active() const { return active_ != 0; }
  uint32_t faults() const { return faults_; }
  uint8_t fault_joint() const { return fault_joint_; }
  int32_t fault_value() const { return fault_value_; }
  // A joint's record of the checks (read-only; the vector test compares them bit for bit).
  int32_t speed(uint8_t j) const { return js_[j].vel; }           // counts/s, filtered
  uint8_t still_ticks(uint8_t j) const { return js_[j].still; }   // since the last count change
  int16_t stall_ref(uint8_t j) const { return js_[j].sp_ref; }    // setpoint Q8 (low 16 bits) then
  uint16_t sat_ticks(uint8_t j) const { return js_[j].sat; }      // consecutive ticks at the PWM limit

  void set_state(uint8_t s);
  // Latches a fault: state FAULT, the bit added, the first cause's joint and value kept.
  void trip(uint32_t bit, uint8_t joint, int32_t value);
  // ClearFault: only when no cause persists; returns an ErrorCode.
  uint8_t clear(bool estop_input);
  // Restarts the heartbeat countdown (a command arrived).
  void kick_heartbeat(uint16_t timeout_ms) { hb_left_ = timeout_ms; }
  bool host_alive() const { return hb_left_ != 0; }

  // The per-tick checks; trips on every violation (the first one's joint and value are kept).
  // The common tick (nothing trips) is one pass of cheap range tests per joint (a template on
  // the joint: constant addresses under LTO); the trips are out of line.
  FIVEBAR_NOINLINE void check(const Config& c, const SupervisorInput& in);

 private:
  template <uint8_t J> void check_joint(const Config& c, const SupervisorInput& in);
#if FIVEBAR_PORT_SUPERVISOR_JOINT  // the port's (firmware/hal/avr/asm_supervisor.cpp)
  struct Joint;
  FIVEBAR_NOINLINE static uint8_t joint_flags(const uint8_t* zp, const uint8_t* yp, Joint* jp, int16_t duty,
                                              uint8_t j, bool sat);
#else
  template <uint8_t J> uint8_t joint_flags(const Config& c, const SupervisorInput& in);
#endif
  FIVEBAR_NOINLINE void joint_rare(const Config& c, const SupervisorInput& in, uint8_t j, uint8_t f);
  FIVEBAR_NOINLINE void filter_big(const SupervisorInput& in, uint8_t j);
  FIVEBAR_NOINLINE void trip_limits(const Config& c, const SupervisorInput& in, uint8_t j);
  template <uint8_t J> void check_noise(uint8_t refresh);
  void sync_noise();
  uint32_t faults_;
  int32_t fault_value_;
  // Per joint, laid out for the AVR fast path's sequential X accesses (supervisor.cpp).
  struct Joint {
    uint8_t still;   // ticks since the last count change (0 = no reference yet; saturates at 255)
    int32_t vel;     // counts/s, first-order filter of the count deltas
    int16_t sp_ref;  // setpoint (Q8 counts, low 16 bits) at the last count change
    uint16_t sat;    // consecutive ticks at the PWM limit
  };
  Joint js_[kJoints];
  uint8_t err_old_[kJoints];      // hal::encoder_errors 50..100 ticks ago
  uint8_t err_new_[kJoints];      // ... and 0..50 ticks ago
  uint8_t noise_left_;            // ticks until the noise references move on
  uint16_t hb_left_;              // ticks until the heartbeat times out
  uint8_t fault_joint_;
  volatile uint8_t state_;
  volatile uint8_t active_;       // motors_active() of state_
  void set_active() {
    const uint8_t s = state_;
    active_ = (static_cast<uint8_t>(s - ST_ARMED) <= ST_HOLD - ST_ARMED || s == ST_HOMING) ? 1 : 0;
  }
};

}  // namespace fivebar

#endif  // FIVEBAR_SUPERVISOR_H
