// Configure payload <-> Config: a copy (same layout) plus range checks.
#include "fivebar/config.h"
#include "fivebar/protocol_gen.h"
#include "fivebar/supervisor.h"

#include <stddef.h>
#include <string.h>

namespace fivebar {

void config_defaults(Config& c) {
  for (uint8_t j = 0; j < kJoints; ++j) {
    c.kp[j] = 20 * 256;  // 20 duty per count
    c.ki[j] = 0;
    c.kd[j] = 0;
    c.kff[j] = 0;
    c.i_limit[j] = 200L * 256;
    c.pwm_limit[j] = static_cast<int16_t>(proto::PWM_LIMIT_DEFAULT);  // the schema's [power] (shared with the host)
    c.soft_min[j] = -2000;
    c.soft_max[j] = 2000;
    c.vel_limit[j] = 6000;
    c.ferr_limit[j] = 100;
    c.enc_sign[j] = 1;
    c.motor_sign[j] = 1;
    c.zero_offset[j] = 0;
  }
  c.counts_per_rev_milli = 1632672;
  c.heartbeat_timeout_ms = kDefaultHeartbeatMs;
  c.start_tolerance = 20;
  c.gravity_ff = 0;
  // the 34:1 gearmotor's (supervisor.h); after the loop, which GCC unrolls when it grows
  c.stall_travel[0] = c.stall_travel[1] = kEncoderStallTravel;
  c.hold_error[0] = c.hold_error[1] = kEncoderHoldError;
}

namespace {
bool sign_ok(int8_t s) { return s == 1 || s == -1; }

// The stall thresholds, fields 17 and 18 (t: stall_travel, then hold_error), or 0xFF.  Out
// of line: first_bad's registers are all taken.
FIVEBAR_NOINLINE uint8_t stall_bad(const uint8_t* t) {
  static_assert(offsetof(Config, hold_error) == offsetof(Config, stall_travel) + kJoints, "t walks both");
  // 1..127: the stall rule compares the travel in Q8 counts as an int16 (supervisor.cpp)
  for (uint8_t j = 0; j < kJoints; ++j)
    if (static_cast<uint8_t>(t[j] - 1) > 126) return 17;
  for (uint8_t j = kJoints; j < 2 * kJoints; ++j)
    if (t[j] == 0) return 18;
  return 0xFF;
}

// 0-based schema index of the first invalid field, or 0xFF.
uint8_t first_bad(const Config& c) {
  for (uint8_t j = 0; j < kJoints; ++j) {
    if (c.kp[j] < 0) return 0;
    if (c.ki[j] < 0) return 1;
    // kd, kff (fields 2, 3) are unsigned: every value is valid
    if (c.i_limit[j] < 0 || c.i_limit[j] > 1024L * 256) return 4;
    if (c.pwm_limit[j] < 1 || c.pwm_limit[j] > 1024) return 5;
    if (c.soft_min[j] >= c.soft_max[j]) return 6;
    // keeps every position difference of the checks inside int32
    // (soft_min < soft_max here, so the unsigned difference is the exact one: no int64)
    if (static_cast<uint32_t>(c.soft_max[j]) - static_cast<uint32_t>(c.soft_min[j]) > 0x3FFFFFFFu) return 7;
    if (c.vel_limit[j] == 0) return 8;
    if (c.ferr_limit[j] == 0) return 9;
    if (!sign_ok(c.enc_sign[j])) return 10;
    if (!sign_ok(c.motor_sign[j])) return 11;
  }
  if (c.counts_per_rev_milli == 0) return 13;
  if (c.gravity_ff > 1) return 16;
  return stall_bad(c.stall_travel);
}
}  // namespace

bool config_parse(const uint8_t* p, uint8_t n, Config& out, uint8_t& bad_field) {
  bad_field = 0xFF;
  if (n != kConfigBytes) return false;
  Config c;
  memcpy(&c, p, kConfigBytes);
  if (c.heartbeat_timeout_ms == 0) c.heartbeat_timeout_ms = kDefaultHeartbeatMs;  // protocol default
  bad_field = first_bad(c);
  if (bad_field != 0xFF) return false;
  out = c;
  return true;
}

void config_serialize(const Config& c, uint8_t* p) { memcpy(p, &c, kConfigBytes); }

}  // namespace fivebar
