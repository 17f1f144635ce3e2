// Controller configuration: gains, limits, encoder setup (the Configure message).
#ifndef FIVEBAR_CONFIG_H
#define FIVEBAR_CONFIG_H

#include <stdint.h>

namespace fivebar {

constexpr uint8_t kJoints = 2;

// Capacities: the Uno has 2 KB of RAM, so its trajectory buffers are small.
// kTelemetryRing: per-tick debug Telemetry snapshots; kBatchRing: TelemetryBatch buffers (the
// Uno has room for one: fw_poll() then holds replies back while a batch is about to close).
#if defined(FIVEBAR_BATCH_RING)  // the native unit tests of the Uno's variant
constexpr uint8_t kBatchRing = FIVEBAR_BATCH_RING;
#define FIVEBAR_BATCH_RING_SET 1
#endif
#if defined(__AVR_ATmega328P__)
constexpr uint8_t kMaxSegments = 4;
constexpr uint8_t kTelemetryRing = 1;
#if !defined(FIVEBAR_BATCH_RING_SET)
constexpr uint8_t kBatchRing = 1;
#endif
constexpr uint8_t kEventRing = 2;
#elif defined(__AVR__)
constexpr uint8_t kMaxSegments = 24;
constexpr uint8_t kTelemetryRing = 4;
#if !defined(FIVEBAR_BATCH_RING_SET)
constexpr uint8_t kBatchRing = 2;
#endif
constexpr uint8_t kEventRing = 4;
#else
constexpr uint8_t kMaxSegments = 64;
constexpr uint8_t kTelemetryRing = 8;
#if !defined(FIVEBAR_BATCH_RING_SET)
constexpr uint8_t kBatchRing = 4;
#endif
constexpr uint8_t kEventRing = 4;
#endif

constexpr uint16_t kTickHz = 1000;
constexpr uint32_t kFirmwareVersion = 0x00010000u;  // 0xMMmmpppp: 1.0.0

// Fixed supervisor parameters (not in Configure; documented in README.md).
constexpr uint16_t kPwmSaturationTicks = 250;   // at the limit this long -> PWM_SATURATION
constexpr int16_t kEncoderFaultDuty = 400;      // |duty| above this with no count change: the stall checks run
constexpr uint8_t kEncoderFaultTicks = 150;     // ... this long without a count and a large error -> ENCODER
constexpr int32_t kEncoderMaxStep = 64;         // counts in one tick: implausible (noise, bad wire)
constexpr uint8_t kEncoderNoiseErrors = 4;      // impossible transitions within 50..100 ticks -> ENCODER
constexpr uint8_t kEncoderNoiseHalfWindow = 50; // ticks: the noise window's reference moves on this often
constexpr uint8_t kStopShift = 5;               // controlled stop: v -= v/32 per tick (32 ms)
constexpr uint16_t kDefaultHeartbeatMs = 500;

// The configuration, laid out exactly as the Configure payload (little-endian, packed),
// so parsing and the EEPROM record are a copy plus range checks.  Arrays: [joint 0, 1].
struct __attribute__((packed)) Config {
  int16_t kp[kJoints];          // duty/count, Q8
  int16_t ki[kJoints];          // duty/(count*tick), Q8
  uint16_t kd[kJoints];         // duty/(count/tick), Q8 unsigned, on the velocity error
  uint16_t kff[kJoints];        // duty/(count/tick), Q8 unsigned, on the trajectory's d[1]
  int32_t i_limit[kJoints];     // duty, Q8 (clamp of the integral term)
  int16_t pwm_limit[kJoints];   // duty, 1..1024
  int32_t soft_min[kJoints];    // counts
  int32_t soft_max[kJoints];    // counts
  uint16_t vel_limit[kJoints];  // counts/s
  uint16_t ferr_limit[kJoints]; // counts
  int8_t enc_sign[kJoints];     // +1/-1
  int8_t motor_sign[kJoints];   // +1/-1
  int32_t zero_offset[kJoints]; // counts at the reference pose
  uint32_t counts_per_rev_milli;
  uint16_t heartbeat_timeout_ms;
  uint16_t start_tolerance;     // counts
  uint8_t gravity_ff;           // 0/1
  uint8_t stall_travel[kJoints];  // counts, 1..127: the stall rule (supervisor.h)
  uint8_t hold_error[kJoints];    // counts, 1..255: the hold rule (supervisor.h)
};

// Size of the Configure payload (and of the EEPROM config record's payload).
constexpr uint8_t kConfigBytes = 77;
static_assert(sizeof(Config) == kConfigBytes, "Config must mirror the Configure payload");
#if defined(__BYTE_ORDER__) && (__BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__)
#error "Config is copied from the little-endian wire format"
#endif

void config_defaults(Config& c);
// Parses a Configure payload; false (and `bad_field` = the 0-based schema index of
// the first invalid field, for Ack.detail) when a value is out of range.  `c` is
// only written when the whole payload is valid.
bool config_parse(const uint8_t* p, uint8_t n, Config& c, uint8_t& bad_field);
void config_serialize(const Config& c, uint8_t out[kConfigBytes]);

}  // namespace fivebar

#endif  // FIVEBAR_CONFIG_H
