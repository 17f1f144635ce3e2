// Homing against the mechanical stops (the Home message, state HOMING).
//
// The device does the homing itself, so that a stop is latched in the tick that sees it (a
// host on a USB link would see it tens of ms late).  One Home homes both joints, first_joint
// first: the joint's setpoint moves step_q16 per tick towards its stop with the PID's output
// held within duty_limit (a low current: the push on the stop stays small); the other joint
// holds where it is.  The stop is |current| >= detect_ma with no count change for still_ticks
// ticks (the current low-pass filtered over 16 ticks: at a low duty one sense count is a few
// hundred mA of winding current, so single readings scatter by that much), once the joint has
// moved min_travel counts.  There the joint's count becomes stop_count (the offset
// shifts; the count it read before goes out in the HOMED event), then its setpoint moves to
// backoff_count at the same speed; then the other joint.  After both: zeroed, HOLD.  The host
// plans nothing but the arguments (host/fivebar_host/link/homing.py): the stops' angles and
// sides come from the design file.
//
// RAM: the state shares its bytes with the Player (core.h), which is idle from DISARMED until
// homing ends with hold_counts(); so Home is accepted only in DISARMED, and nothing reads
// Core::homing outside HOMING.
#ifndef FIVEBAR_HOMING_H
#define FIVEBAR_HOMING_H

#include <stdint.h>

#include "fivebar/config.h"
#include "fivebar/fixed.h"

namespace fivebar {

struct Core;

// The Home message's arguments (validated by commands.cpp).
struct HomeArgs {
  uint8_t first_joint;
  int32_t step_q16[kJoints];     // counts/tick Q16, signed towards each stop
  uint16_t duty_limit;           // 1..kEncoderFaultDuty
  uint16_t detect_ma;
  uint16_t still_ticks;
  int32_t stop_count[kJoints];
  int32_t backoff_count[kJoints];
  uint16_t max_ticks;
  uint16_t min_travel;           // counts, not 0 (below)
};

struct Homing {
  HomeArgs a;
  uint8_t phase;           // HOME_SEEK, HOME_BACKOFF (HOMING only)
  uint8_t joint;           // the joint being homed now
  uint8_t moved;           // it has moved kHomeMinTravel counts since its seek began
  int32_t sp_q16;          // its setpoint
  int32_t hold[kJoints];   // counts the other joint holds (and where each one ends)
  int32_t start;           // its count when its seek began
  uint16_t still;          // ticks at detect_ma without a count change
  uint16_t ticks;          // ticks of seeking
  int32_t amps_q4;         // |current| low-pass filtered (16 ticks), mA x 16
};

enum : uint8_t { HOME_SEEK = 1, HOME_BACKOFF = 2 };

// A stop counts only after the joint has moved min_travel counts since its seek began: a
// joint that cannot move at all (already at its stop, jammed, or the chain held at a singular
// boundary) is not taken for one at its stop; its homing fails after max_ticks.  An angle of
// the link (a gearbox's backlash is one), so the host sends it in the encoder's counts: 0.9 deg,
// 4 counts with the 34:1 gearmotor (host/fivebar_host/link/homing.py).

// Checks the arguments; 0 if good, else the 1-based index of the bad field (BAD_ARGUMENT).
// (All out of line: inlined into the tick they cost it registers, hence cycles, in every tick.)
FIVEBAR_NOINLINE uint8_t home_check(const HomeArgs& a);
// REQ_HOME in the tick: DISARMED -> HOMING.  Returns an ErrorCode.
FIVEBAR_NOINLINE uint8_t home_begin(Core& c);
// Stage 3 while HOMING: writes both joints' setpoints into the PID inputs.
FIVEBAR_NOINLINE void home_step(Core& c);
// Stage 4 while HOMING: the homed joint's duty held within duty_limit.
FIVEBAR_NOINLINE int16_t home_clamp(const Core& c, uint8_t j, int16_t duty);
// Stop while HOMING: hold where it is, HOLD, HOMING_FAILED (value 2).
FIVEBAR_NOINLINE void home_stop(Core& c);

}  // namespace fivebar

#endif  // FIVEBAR_HOMING_H
