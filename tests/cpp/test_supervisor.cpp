// Supervisor: every state transition (allowed and refused, with its ErrorCode) and
// every fault trip, with PWM 0 and the driver disabled in the tripping tick and the
// fault named (bit, joint, value).
#include <string.h>

#include "fake_hal.h"
#include "fivebar/core.h"
#include "fivebar/firmware.h"

using namespace fivebar;
using fake::hw;

namespace {

const uint8_t DISARMED = 0, ARMED = 1, RUNNING = 2, HOLD = 3, FAULT = 4;

uint8_t cmd0(uint8_t id) { return fake::command_raw(id, fake::next_seq(), 0, 0).result; }
uint8_t start(uint16_t cycles) {
  proto::Start s;
  s.cycles = cycles;
  return fake::command(s, fake::next_seq()).result;
}
const uint8_t ARM = 0x07, DISARM = 0x08, STOP = 0x0A, ESTOP = 0x0B, CLEAR = 0x0C, ZERO = 0x03, COMMIT = 0x06;

// Runs ticks (with a heartbeat every 50) until the state is FAULT or max ticks; checks that
// the tripping tick itself wrote PWM 0 and disabled the driver.  Returns the ticks run.
int run_until_fault(int max, void (*each)(int) = 0) {
  for (int k = 0; k < max; ++k) {
    if (each) each(k);
    fw_tick();
    if (fake::state() == FAULT) {
      CHECK(hw.pwm[0] == 0 && hw.pwm[1] == 0, "PWM %d/%d in the tripping tick", hw.pwm[0], hw.pwm[1]);
      CHECK(!hw.enabled, "driver still enabled in the tripping tick");
      fw_poll();
      return k + 1;
    }
    fw_poll();
    if (k % 50 == 49) {
      proto::Heartbeat h;
      h.host_time_ms = k;
      fake::send(h, fake::next_seq());
    }
  }
  return -1;
}

void expect_fault(const char* what, uint32_t bit, uint8_t joint) {
  CHECK(fake::faults() & bit, "%s: fault bits 0x%x lack 0x%x", what, fake::faults(), bit);
  CHECK(g_core.sup.fault_joint() == joint, "%s: fault joint %u, expected %u", what, g_core.sup.fault_joint(), joint);
  proto::Status s = fake::status();
  CHECK(s.state == FAULT && (s.fault & bit), "%s: Status state %u fault 0x%x", what, s.state, s.fault);
}

void test_power_on() {
  fake::reset();
  hw.enabled = true;  // whatever the pin was before
  hw.pwm[0] = 77;
  fw_init();
  CHECK(!hw.enabled && hw.pwm[0] == 0 && hw.pwm[1] == 0, "motors not off at power-on");
  fake::run(20);
  CHECK(!hw.enabled, "driver enabled while DISARMED");
  CHECK_EQ(fake::state(), DISARMED);
  // A watchdog reset latches POWER_ON.
  fake::reset();
  hw.reset_cause = 4;
  fw_init();
  CHECK_EQ(fake::state(), FAULT);
  CHECK(fake::faults() & proto::FaultBit::POWER_ON, "POWER_ON not latched after a watchdog reset");
}

// n ticks with the encoder of joint 0 following the setpoint and a heartbeat every 50.
void run_following(int n) {
  for (int k = 0; k < n; ++k) {
    hw.enc[0] = (g_core.sp_q16[0] + 0x8000) >> 16;
    fake::run(1);
    if (k % 50 == 0) fake::command_raw(0x0D, fake::next_seq(), (const uint8_t*)"\0\0\0\0", 4);
  }
}

void test_transitions() {
  proto::Configure cfg = fake::test_config();
  fake::reset();
  fake::init_calibrated();
  CHECK_EQ(cmd0(ARM), 13);  // NOT_IDENTIFIED
  proto::Identify id;
  id.host_schema_hash = proto::SCHEMA_HASH;
  CHECK_EQ(fake::command(id, fake::next_seq()).result, 0);
  CHECK_EQ(fake::command(cfg, fake::next_seq()).result, 0);
  CHECK_EQ(cmd0(ARM), 2);   // NOT_ZEROED
  CHECK_EQ(cmd0(ZERO), 0);
  CHECK_EQ(cmd0(ARM), 3);   // NO_TRAJECTORY
  CHECK_EQ(start(1), 1);    // BAD_STATE: not armed
  CHECK_EQ(cmd0(STOP), 1);  // BAD_STATE in DISARMED
  CHECK_EQ(cmd0(CLEAR), 1); // BAD_STATE: no fault
  uint8_t blob[2 * 74];
  uint16_t len = fake::make_blob(blob, 0, 0, 100, 1 << 22, 100);  // hold, then joint 0 at 0.25 count/tick
  CHECK_EQ(fake::upload(blob, len), 0);
  hw.enc[1] = 11;  // start_tolerance is 10
  fake::run(1);
  proto::Ack a = fake::command_raw(ARM, fake::next_seq(), 0, 0);
  CHECK(a.result == 8 && a.detail == 1, "Arm away from the start: result %u detail %u", a.result, a.detail);
  hw.enc[1] = 10;
  fake::run(1);
  CHECK_EQ(cmd0(ARM), 0);
  CHECK_EQ(fake::state(), ARMED);
  CHECK(hw.enabled, "driver not enabled when ARMED");
  CHECK_EQ(cmd0(ARM), 1);   // BAD_STATE: already armed
  CHECK_EQ(cmd0(ZERO), 1);  // BAD_STATE: zero only with the motors off
  CHECK_EQ(fake::command(cfg, fake::next_seq()).result, 1);  // Configure refused while armed
  CHECK_EQ(start(0), 4);    // BAD_ARGUMENT
  hw.enc[1] = 0;
  CHECK_EQ(start(2), 0);
  CHECK_EQ(fake::state(), RUNNING);
  CHECK_EQ(cmd0(COMMIT), 1);  // BAD_STATE while running
  run_following(150);  // into the moving segment: 50 ticks at 0.25 count/tick
  CHECK(fake::state() == RUNNING, "state %u faults 0x%x value %d", fake::state(), fake::faults(), g_core.sup.fault_value());
  const int32_t sp_a = g_core.sp_q16[0];
  CHECK_EQ(cmd0(STOP), 0);
  CHECK_EQ(fake::state(), HOLD);
  // The controlled stop: the velocity decays by 1/32 per tick, so the setpoint moves
  // on by about v * 32 = 0.25 * 32 = 8 counts, then stands still.
  run_following(400);
  const int32_t sp_b = g_core.sp_q16[0];
  run_following(10);
  CHECK(g_core.sp_q16[0] == sp_b, "setpoint still moving long after Stop");
  const double moved = (sp_b - sp_a) / 65536.0;
  CHECK(moved > 7.5 && moved < 8.5, "stop distance %.3f counts, expected about 8", moved);
  CHECK_EQ(cmd0(STOP), 0);  // Stop in HOLD: nothing to do
  // Start again from HOLD (at the start point): runs to the end, then HOLD by itself.
  for (int j = 0; j < 2; ++j) hw.enc[j] = 0;
  fake::run(1);
  CHECK_EQ(start(1), 0);
  run_following(205);
  CHECK_EQ(fake::state(), HOLD);
  CHECK_EQ(g_core.sp_q16[0], 25 << 16);  // 100 ticks at 0.25 count/tick
  CHECK_EQ(cmd0(DISARM), 0);
  CHECK_EQ(fake::state(), DISARMED);
  CHECK(!hw.enabled && hw.pwm[0] == 0, "motors not off after Disarm");
  CHECK_EQ(cmd0(DISARM), 0);  // idempotent
  // FAULT: everything but ClearFault/EStop is refused with FAULT_ACTIVE.
  CHECK_EQ(cmd0(ESTOP), 0);
  CHECK_EQ(fake::state(), FAULT);
  CHECK_EQ(cmd0(ARM), 9);
  CHECK_EQ(start(1), 9);
  CHECK_EQ(cmd0(STOP), 9);
  CHECK_EQ(cmd0(DISARM), 9);
  hw.estop = true;
  fake::run(1);
  CHECK_EQ(cmd0(CLEAR), 9);  // the e-stop input is still active
  hw.estop = false;
  fake::run(1);
  CHECK_EQ(cmd0(CLEAR), 0);
  CHECK_EQ(fake::state(), DISARMED);
  CHECK_EQ(fake::faults(), 0u);
}

// ---- faults: each from ARMED, holding 0 ----
proto::Configure base() {
  proto::Configure c = fake::test_config();
  c.heartbeat_timeout_ms = 200;
  return c;
}

void ramp1(int k) { hw.enc[0] = k + 1; }
void ramp6(int k) { hw.enc[1] = 6 * (k + 1); }
// Ramp to 45 counts at 1 count/tick, then wiggle by one count (the encoder is alive).
void wiggle(int k) { hw.enc[0] = k < 45 ? k + 1 : 45 + (k & 1); }

void test_faults() {
  // Heartbeat: no command for longer than the timeout.
  fake::bring_up(base());
  CHECK_EQ(fake::state(), ARMED);
  int ticks = 0;
  for (; ticks < 1000 && fake::state() != FAULT; ++ticks) fw_tick();
  CHECK(ticks >= 195 && ticks <= 205, "heartbeat tripped after %d ticks (timeout 200 ms)", ticks);
  CHECK(hw.pwm[0] == 0 && !hw.enabled, "motors on after the heartbeat fault");
  fw_poll();
  expect_fault("heartbeat", proto::FaultBit::HEARTBEAT, 255);

  // Following error: joint 0 pushed away 1 count per tick (slow: no velocity fault).
  fake::bring_up(base());
  ticks = run_until_fault(200, ramp1);
  CHECK(ticks == 51, "following error (limit 50) tripped after %d ticks", ticks);
  expect_fault("following error", proto::FaultBit::FOLLOWING_ERROR, 0);
  CHECK_EQ(g_core.sup.fault_value(), -51);

  // Soft limit: soft_max 30 on joint 0.
  proto::Configure c = base();
  c.soft_max[0] = 30;
  fake::bring_up(c);
  ticks = run_until_fault(200, ramp1);
  CHECK(ticks == 31, "soft limit tripped after %d ticks", ticks);
  expect_fault("soft limit", proto::FaultBit::SOFT_LIMIT, 0);
  CHECK_EQ(g_core.sup.fault_value(), 31);

  // Velocity limit: joint 1 at 6 counts/tick = 6000 counts/s > 5000.
  c = base();
  c.ferr_limit[1] = 1000;
  fake::bring_up(c);
  ticks = run_until_fault(200, ramp6);
  // v_k = 6000 (1 - (7/8)^k) exceeds 5000 first at k = 14.
  CHECK(ticks >= 13 && ticks <= 15, "velocity limit tripped after %d ticks", ticks);
  expect_fault("velocity", proto::FaultBit::VELOCITY_LIMIT, 1);

  // PWM saturation: error 45 counts * 20 = 900 > limit 800, encoder alive.  The output
  // saturates once the error exceeds 40 counts (tick 41) and trips 250 ticks later.
  fake::bring_up(base());
  ticks = run_until_fault(400, wiggle);
  CHECK(ticks >= 290 && ticks <= 293, "PWM saturation tripped after %d ticks", ticks);
  expect_fault("pwm saturation", proto::FaultBit::PWM_SATURATION, 0);

  // Encoder: duty 600 (> 400) but the count never moves (cut wire / stall).
  fake::bring_up(base());
  hw.enc[1] = 30;
  ticks = run_until_fault(400);
  CHECK(ticks >= 150 && ticks <= 153, "encoder stall tripped after %d ticks", ticks);
  expect_fault("encoder stall", proto::FaultBit::ENCODER, 1);
  CHECK_EQ(g_core.sup.fault_value(), -600);
  // After an encoder fault the zero reference is lost.
  hw.enc[1] = 0;
  CHECK_EQ(cmd0(CLEAR), 0);
  CHECK_EQ(cmd0(ARM), 2);  // NOT_ZEROED

  // Encoder: an implausible step.
  c = base();
  c.ferr_limit[0] = 1000;
  c.vel_limit[0] = 65000;
  fake::bring_up(c);
  hw.enc[0] = 100;
  ticks = run_until_fault(5);
  CHECK_EQ(ticks, 1);
  expect_fault("encoder step", proto::FaultBit::ENCODER, 0);

  // E-stop input: trips in the very tick it is seen.
  fake::bring_up(base());
  hw.estop = true;
  ticks = run_until_fault(5);
  CHECK_EQ(ticks, 1);
  expect_fault("e-stop input", proto::FaultBit::ESTOP, 255);
  hw.estop = false;

  // E-stop command: the motors go off in fw_poll(), before any tick runs.
  fake::bring_up(base());
  CHECK(hw.enabled, "armed");
  fake::send_raw(0x0B, fake::next_seq(), 0, 0);
  fw_poll();
  CHECK(!hw.enabled && hw.pwm[0] == 0 && hw.pwm[1] == 0, "EStop did not cut the motors at once");
  fw_tick();
  CHECK(!hw.enabled, "driver enabled after EStop");
  fw_poll();
  expect_fault("e-stop command", proto::FaultBit::ESTOP, 255);

  // Tick overrun: a tick longer than its budget.
  fake::bring_up(base());
  hw.cycles_step = 3000;  // 9 stage stamps * 3000 > 16000 cycles
  ticks = run_until_fault(3);
  CHECK_EQ(ticks, 1);
  expect_fault("tick overrun (budget)", proto::FaultBit::TICK_OVERRUN, 255);
  CHECK(fake::status().overruns >= 1, "overrun not counted");
  CHECK(fake::status().tick_cycles_max > 16000, "tick_cycles_max %u", fake::status().tick_cycles_max);
  hw.cycles_step = 10;

  // Tick overrun: a tick that starts while the previous one still runs (re-entry).
  fake::bring_up(base());
  g_core.step_running = 1;  // as if fw_tick() were interrupted by the next timer interrupt
  fw_tick();
  CHECK_EQ(g_core.overruns, 1);
  g_core.step_running = 0;
  ticks = run_until_fault(3);
  CHECK_EQ(ticks, 1);
  expect_fault("tick overrun (re-entry)", proto::FaultBit::TICK_OVERRUN, 255);

  // Faults are latched: the cause going away does not clear them.
  fake::run(100);
  CHECK_EQ(fake::state(), FAULT);
}

void test_timing_reported() {
  fake::bring_up(base());
  fake::run(10);
  proto::Status s = fake::status();
  // The fake counter advances 10 per hal::cycles() call: a start stamp and 8 stage
  // stamps per tick -> 80 cycles.
  CHECK(s.tick_cycles_max == 80, "tick_cycles_max %u", s.tick_cycles_max);
  CHECK(s.tick_cycles_mean == 80, "tick_cycles_mean %u", s.tick_cycles_mean);
}

// ---- the encoder rule, on the Supervisor alone ----
// One joint (0) checked per tick with |duty| = 600 (> kEncoderFaultDuty = 400) throughout;
// `sp(k)` and `pos(k)` give the setpoint (counts) and the count.  Returns the tick of the
// first fault (1-based) or 0, and the fault bits in `faults`.
int encoder_rule(int n, double (*sp)(int), int32_t (*pos)(int), uint32_t& faults) {
  Config c;
  config_defaults(c);
  c.ferr_limit[0] = c.ferr_limit[1] = 1000;  // only the encoder check can trip
  Supervisor s;
  s.reset();
  s.set_state(ST_ARMED);
  int32_t prev = pos(0);
  for (int k = 0; k < n; ++k) {
    SupervisorInput in;
    memset(&in, 0, sizeof in);
    in.pos[0] = pos(k);
    in.delta[0] = pos(k) - prev;
    prev = pos(k);
    in.sp_q16[0] = static_cast<int32_t>(sp(k) * 65536.0);
    in.duty[0] = 600;
    s.kick_heartbeat(1000);
    s.check(c, in);
    if (s.state() == ST_FAULT) { faults = s.faults(); return k + 1; }
  }
  faults = s.faults();
  return 0;
}

// Slow motion against a load: 1 count per 200 ticks (1.1 deg/s), the joint 0.5 count behind.
double slow_sp(int k) { return k / 200.0; }
int32_t slow_pos(int k) { return static_cast<int32_t>(k / 200.0 - 0.5 + 1000.0) - 1000; }
// A brisk motion (0.5 count/tick = 110 deg/s) with the count frozen (cut wire / stalled joint).
double fast_sp(int k) { return k * 0.5; }
int32_t frozen(int) { return 0; }
// Holding still against a load: the setpoint at 0, the joint 3 counts off (carried by the
// integrator) and not moving.
double hold_sp(int) { return 0.0; }
int32_t off3(int) { return 3; }
int32_t off30(int) { return 30; }

void test_encoder_rule() {
  uint32_t f = 0;
  // The old rule (150 ticks of high duty without a count) tripped here after 151 ticks.
  int t = encoder_rule(3000, slow_sp, slow_pos, f);
  CHECK(t == 0, "slow motion against a load tripped (faults 0x%x) after %d ticks", (unsigned)f, t);
  // Frozen count, moving setpoint: trips when the setpoint has travelled kEncoderStallTravel
  // (T) counts from where the count last changed (the first tick: sp 0), i.e. at tick 2T + 1
  // (sp T at 0.5 a tick), pushing towards it.
  // A stall and a blind encoder look alike: FOLLOWING_ERROR (the cause seen) + ENCODER.
  t = encoder_rule(200, fast_sp, frozen, f);
  CHECK(t == 2 * kEncoderStallTravel + 1, "blind encoder in motion tripped after %d ticks (expected %d)", t,
        2 * kEncoderStallTravel + 1);
  CHECK(f == (proto::FaultBit::FOLLOWING_ERROR | proto::FaultBit::ENCODER), "blind encoder: faults 0x%x", (unsigned)f);
  // Holding with a small error (3 counts <= kEncoderHoldError 8): no fault, however long.
  t = encoder_rule(3000, hold_sp, off3, f);
  CHECK(t == 0, "holding against a load tripped after %d ticks", t);
  // Holding with a large error (30 counts) and no count change: a stall, after 151 ticks.
  t = encoder_rule(400, hold_sp, off30, f);
  CHECK(t == 151, "stall while holding tripped after %d ticks (expected 151)", t);
  CHECK(f == proto::FaultBit::ENCODER, "stall while holding: faults 0x%x", (unsigned)f);
}

// ---- Supervisor::check on its own: every limit at its edge (no trip) and one past it ----
// Expected values follow the README's rules: |round(sp) - pos| > ferr_limit, pos outside
// [soft_min, soft_max], |v| > vel_limit with v += floor((1000*sat16(delta) - v) / 8),
// |delta| > 64, and the first fault's joint and value kept.
struct Bench {
  Config c;
  Supervisor s;
  SupervisorInput in;
  Bench() {
    config_defaults(c);
    for (int j = 0; j < 2; ++j) {
      c.soft_min[j] = -1000; c.soft_max[j] = 1000; c.ferr_limit[j] = 100; c.vel_limit[j] = 60000;
    }
    s.reset();
    s.set_state(ST_ARMED);
    s.kick_heartbeat(1000);
    memset(&in, 0, sizeof in);
  }
  // One tick with joint j at pos (delta counts this tick), setpoint sp counts.
  uint32_t tick(uint8_t j, int32_t pos, double sp, int32_t delta = 0) {
    in.pos[j] = pos;
    in.delta[j] = delta;
    in.sp_q16[j] = static_cast<int32_t>(sp * 65536.0);
    s.check(c, in);
    return s.faults();
  }
};

void test_limit_edges() {
  for (uint8_t j = 0; j < 2; ++j) {
    { Bench b; CHECK_EQ(b.tick(j, 1000, 1000), 0u); }                 // at soft_max
    { Bench b; CHECK_EQ(b.tick(j, 1001, 1001), (uint32_t)F_SOFT_LIMIT);
      CHECK_EQ(b.s.fault_joint(), j); CHECK_EQ(b.s.fault_value(), 1001); }
    { Bench b; CHECK_EQ(b.tick(j, -1000, -1000), 0u); }               // at soft_min
    { Bench b; CHECK_EQ(b.tick(j, -1001, -1001), (uint32_t)F_SOFT_LIMIT); CHECK_EQ(b.s.fault_value(), -1001); }
    // Following error on the rounded setpoint: 150.49 -> 150, 150.5 -> 151 (pos 50, limit 100).
    { Bench b; CHECK_EQ(b.tick(j, 50, 150.49), 0u); }
    { Bench b; CHECK_EQ(b.tick(j, 50, 150.5), (uint32_t)F_FOLLOWING_ERROR); CHECK_EQ(b.s.fault_value(), 101); }
    { Bench b; CHECK_EQ(b.tick(j, 50, -50.5), 0u); }                  // round(-50.5) = -50: error -100
    { Bench b; CHECK_EQ(b.tick(j, 50, -50.51), (uint32_t)F_FOLLOWING_ERROR); CHECK_EQ(b.s.fault_value(), -101); }
    // The largest ferr_limit (65535) and an error of 65536.
    { Bench b; b.c.ferr_limit[j] = 65535; b.c.soft_min[j] = -200000;
      CHECK_EQ(b.tick(j, -65535, 0), 0u); CHECK_EQ(b.tick(j, -65536, 0), (uint32_t)F_FOLLOWING_ERROR); }
    // Encoder step: 64 counts in a tick pass, 65 trip (value = the step).
    { Bench b; CHECK_EQ(b.tick(j, 64, 64, 64), 0u); }
    { Bench b; CHECK_EQ(b.tick(j, -65, -65, -65), (uint32_t)F_ENCODER); CHECK_EQ(b.s.fault_value(), -65); }
    // Speed: one step of 40 from rest -> v = 40000/8 = 5000 counts/s.
    { Bench b; b.c.vel_limit[j] = 5000; CHECK_EQ(b.tick(j, 40, 40, 40), 0u); }
    { Bench b; b.c.vel_limit[j] = 4999; CHECK_EQ(b.tick(j, -40, -40, -40), (uint32_t)F_VELOCITY_LIMIT);
      CHECK_EQ(b.s.fault_value(), -5000); }
    // The filter floors: +-1 count from rest -> +-125; then a still tick: 125 - 16 = 109 and
    // -125 + 15 = -110 (floor of -125/8 and 125/8).
    { Bench b; b.tick(j, 1, 1, 1); b.c.vel_limit[j] = 1; b.tick(j, 1, 1, 0); CHECK_EQ(b.s.fault_value(), 109); }
    { Bench b; b.tick(j, -1, -1, -1); b.c.vel_limit[j] = 1; b.tick(j, -1, -1, 0); CHECK_EQ(b.s.fault_value(), -110); }
  }
}

// Steps too large for the fast path: the speed estimate saturates the step to int16, and the
// speed limit (checked before the step) names the fault.
void test_large_steps() {
  { Bench b; b.c.vel_limit[1] = 20000; b.c.ferr_limit[1] = 65535;
    CHECK_EQ(b.tick(1, 200, 200, 200), (uint32_t)(F_VELOCITY_LIMIT | F_ENCODER));
    CHECK_EQ(b.s.fault_joint(), 1); CHECK_EQ(b.s.fault_value(), 25000); }     // 200000 / 8
  { Bench b;  // (a step inconsistent with pos: the unit only sees the numbers)
    b.tick(0, 100, 100, -40000);
    CHECK_EQ(b.s.fault_value(), -4096000); }                                   // -32768000 / 8
  { Bench b;
    b.tick(0, 100, 100, 5000000);
    CHECK_EQ(b.s.fault_value(), 4095875); }                                    // 32767000 / 8
}

// Several limits in one tick: every bit latched, the first one (joint 0 before 1; soft
// limit, following error, speed, step in that order) keeps the joint and the value.
void test_first_fault_wins() {
  { Bench b; b.in.pos[0] = 0; b.in.sp_q16[0] = 500 << 16;  // joint 0: following error 500
    b.in.pos[1] = 2000; b.in.sp_q16[1] = 2000 << 16;          // joint 1: soft limit
    b.s.check(b.c, b.in);
    CHECK_EQ(b.s.faults(), (uint32_t)(F_FOLLOWING_ERROR | F_SOFT_LIMIT));
    CHECK_EQ(b.s.fault_joint(), 0); CHECK_EQ(b.s.fault_value(), 500); }
  { Bench b; b.c.vel_limit[1] = 100;
    CHECK_EQ(b.tick(1, 1500, 0, 50), (uint32_t)(F_SOFT_LIMIT | F_FOLLOWING_ERROR | F_VELOCITY_LIMIT));
    CHECK_EQ(b.s.fault_joint(), 1); CHECK_EQ(b.s.fault_value(), 1500); }
}

// While DISARMED nothing but the e-stop trips, and the speed estimate still runs.
void test_disarmed_filter() {
  Bench b;
  b.s.set_state(ST_DISARMED);
  b.c.vel_limit[0] = 1;
  CHECK_EQ(b.tick(0, 5000, 0, 40), 0u);  // soft, ferr and speed all beyond, motors off
  b.s.set_state(ST_ARMED);
  b.s.kick_heartbeat(1000);
  b.c.vel_limit[0] = 4000;
  b.c.soft_max[0] = 10000;
  b.c.ferr_limit[0] = 10000;
  CHECK_EQ(b.tick(0, 5000, 5000, 0), (uint32_t)F_VELOCITY_LIMIT);
  CHECK_EQ(b.s.fault_value(), 4375);  // 5000 + floor(-5000 / 8)
}

// The stall rule's edges (T = kEncoderStallTravel counts): |duty| 400 never counts, 401
// does; the setpoint may travel just under T counts (Q8: T - 1/256) from the last count
// change, not T; only in the direction the PID pushes and with the rounded error T counts
// or more on that side; a count change restarts the travel.
void test_stall_edges() {
  const int16_t quiet[2] = {400, -400}, loud[2] = {401, -401};
  for (int16_t duty : quiet) {
    Bench b;
    b.in.duty[0] = duty;
    const int sign = duty > 0 ? 1 : -1;
    for (int k = 0; k < 20; ++k) b.tick(0, 0, sign * k);
    CHECK(b.s.faults() == 0u, "duty %d with a frozen count tripped: 0x%x", duty, (unsigned)b.s.faults());
  }
  for (int16_t duty : loud) {
    Bench b;
    b.in.duty[0] = duty;
    const int sign = duty > 0 ? 1 : -1;
    int k = 0;
    for (; k < 20 && b.s.faults() == 0u; ++k) b.tick(0, 0, sign * k);
    CHECK_EQ(b.s.faults(), (uint32_t)(F_FOLLOWING_ERROR | F_ENCODER));
    CHECK_EQ(k, kEncoderStallTravel + 1);  // the reference is the first tick (sp 0): T counts T ticks later
    CHECK_EQ(b.s.fault_joint(), 0);
    CHECK_EQ(b.s.fault_value(), sign * kEncoderStallTravel);  // the following error (the first fault) in counts
  }
  // Q8 resolution: T - 1/256 counts of travel pass, T trip (joint 1, negative).
  { Bench b; b.in.duty[1] = -900;
    b.tick(1, 10, 10.0);
    CHECK_EQ(b.tick(1, 10, 10.0 - (256.0 * kEncoderStallTravel - 1) / 256.0), 0u);
    CHECK_EQ(b.tick(1, 10, 10.0 - kEncoderStallTravel), (uint32_t)(F_FOLLOWING_ERROR | F_ENCODER));
    CHECK_EQ(b.s.fault_joint(), 1); CHECK_EQ(b.s.fault_value(), -kEncoderStallTravel); }
  // The setpoint runs away against the push (duty > 0, travel < 0): not a stall.
  { Bench b; b.in.duty[0] = 900;
    for (int k = 0; k < 50; ++k) b.tick(0, 0, -0.5 * k);
    CHECK_EQ(b.s.faults(), 0u); }
  // Pushing towards the setpoint's travel, but the error is on the other side (the joint is
  // ahead by more than the travel, waiting): not a stall.
  { Bench b; b.in.duty[0] = 900;
    for (int k = 0; k < 8; ++k) b.tick(0, 10, 0.5 * k);
    CHECK_EQ(b.s.faults(), 0u); }
  // T counts of travel but a rounded error of T - 1 (the joint was 1 count ahead when its
  // count last changed: the start of a motion from rest): not yet; at an error of T it trips.
  { Bench b; b.in.duty[0] = 900;
    b.tick(0, 1, 0.0); b.tick(0, 1, 1.0);
    CHECK_EQ(b.tick(0, 1, kEncoderStallTravel + 0.49), 0u);
    CHECK_EQ(b.tick(0, 1, kEncoderStallTravel + 0.5), (uint32_t)(F_FOLLOWING_ERROR | F_ENCODER));
    CHECK_EQ(b.s.fault_value(), kEncoderStallTravel); }
  // A count change restarts the travel: 1.5 counts, a count, 1.5 counts: no trip (3 in all
  // since the first tick, but split by the count); then T after the count.
  { Bench b; b.in.duty[0] = 900;
    b.tick(0, 0, 0.0); b.tick(0, 0, 1.5);
    b.tick(0, 1, 2.0, 1); b.tick(0, 1, 3.5);
    CHECK_EQ(b.s.faults(), 0u);
    CHECK_EQ(b.tick(0, 1, 2.0 + kEncoderStallTravel), (uint32_t)(F_FOLLOWING_ERROR | F_ENCODER)); }
  // The hold rule: 150 ticks since the last count pass, the 151st trips (|error| 9 > 8), and
  // only while the PID pushes above the duty threshold.
  { Bench b; b.in.duty[0] = 401;
    for (int k = 0; k < 150; ++k) CHECK_EQ(b.tick(0, 0, 9.0), 0u);
    CHECK_EQ(b.tick(0, 0, 9.0), (uint32_t)F_ENCODER); CHECK_EQ(b.s.fault_value(), 401); }
  { Bench b; b.in.duty[0] = 400;
    for (int k = 0; k < 400; ++k) b.tick(0, 0, 9.0);
    CHECK_EQ(b.s.faults(), 0u); }
}

// The thresholds come from Configure, per joint: a 378:1 gearmotor's encoder (50.4 counts/deg)
// gets the 34:1's angles in its counts (0.66 deg -> 33, 1.8 deg -> 91; host link/config.py).
// Without Configure they are the 34:1's 3 and 8 counts (supervisor.h, README.md).
void test_stall_thresholds_from_configure() {
  { Config d; config_defaults(d);
    CHECK(d.stall_travel[0] == 3 && d.stall_travel[1] == 3 && d.hold_error[0] == 8 && d.hold_error[1] == 8,
          "defaults: stall_travel %u %u, hold_error %u %u", d.stall_travel[0], d.stall_travel[1], d.hold_error[0],
          d.hold_error[1]); }
  const uint8_t travel[2] = {33, 20};
  for (uint8_t j = 0; j < 2; ++j) {
    for (int sign = -1; sign <= 1; sign += 2) {
      // 1 count per tick of setpoint, the count frozen: trips T ticks later (not at 3 counts).
      Bench b;
      b.c.stall_travel[0] = travel[0]; b.c.stall_travel[1] = travel[1];
      b.in.duty[j] = static_cast<int16_t>(sign * 900);
      int k = 0;
      for (; k < 200 && b.s.faults() == 0u; ++k) b.tick(j, 0, sign * k);
      CHECK(b.s.faults() == (uint32_t)(F_FOLLOWING_ERROR | F_ENCODER), "joint %u sign %d: faults 0x%x", j, sign,
            (unsigned)b.s.faults());
      CHECK(k == travel[j] + 1, "joint %u sign %d: tripped at tick %d, expected %d", j, sign, k, travel[j] + 1);
      CHECK_EQ(b.s.fault_joint(), j);
      CHECK_EQ(b.s.fault_value(), sign * travel[j]);
      // Q8: T - 1/256 counts of travel pass.
      Bench e;
      e.c.stall_travel[0] = travel[0]; e.c.stall_travel[1] = travel[1];
      e.in.duty[j] = static_cast<int16_t>(sign * 900);
      e.tick(j, 0, 0.0);
      CHECK_EQ(e.tick(j, 0, sign * (256.0 * travel[j] - 1) / 256.0), 0u);
      CHECK_EQ(e.tick(j, 0, sign * static_cast<double>(travel[j])), (uint32_t)(F_FOLLOWING_ERROR | F_ENCODER));
    }
  }
  // The hold rule at hold_error 91: 91 counts of error hold for ever, 92 trip at the 151st tick.
  { Bench b; b.c.hold_error[1] = 91; b.c.stall_travel[1] = 127; b.in.duty[1] = -700;
    for (int k = 0; k < 400; ++k) b.tick(1, 0, -91.0);
    CHECK_EQ(b.s.faults(), 0u); }
  { Bench b; b.c.hold_error[1] = 91; b.c.stall_travel[1] = 127; b.in.duty[1] = -700;
    for (int k = 0; k < 150; ++k) CHECK_EQ(b.tick(1, 0, -92.0), 0u);
    CHECK_EQ(b.tick(1, 0, -92.0), (uint32_t)F_ENCODER); CHECK_EQ(b.s.fault_value(), -700); }
  // Joint 0's thresholds do not leak into joint 1's rule (joint 1 keeps the default 8).
  { Bench b; b.c.hold_error[0] = 91; b.in.duty[1] = 700;
    for (int k = 0; k < 150; ++k) CHECK_EQ(b.tick(1, 0, 9.0), 0u);
    CHECK_EQ(b.tick(1, 0, 9.0), (uint32_t)F_ENCODER); CHECK_EQ(b.s.fault_joint(), 1); }
}

// The first tick with the motors on checks the soft limits even if the count did not change
// (a tick without a count change skips them: an unchanged count passed them last tick).
void test_first_active_tick_checks_everything() {
  Bench b;
  b.s.set_state(ST_DISARMED);
  b.tick(0, 5000, 5000, 0);
  b.s.set_state(ST_ARMED);
  b.s.kick_heartbeat(1000);
  CHECK_EQ(b.tick(0, 5000, 5000, 0), (uint32_t)F_SOFT_LIMIT);
  CHECK_EQ(b.s.fault_value(), 5000);
  // and a count change does too: pos 1000 (at the limit), then 1001 with delta 1
  Bench b2;
  CHECK_EQ(b2.tick(1, 1000, 1000, 0), 0u);
  CHECK_EQ(b2.tick(1, 1000, 1000, 0), 0u);
  CHECK_EQ(b2.tick(1, 1001, 1001, 1), (uint32_t)F_SOFT_LIMIT);
  CHECK_EQ(b2.s.fault_joint(), 1);
}

// ---- encoder noise: hal::encoder_errors (impossible transitions, mod 256) ----
// Runs the Supervisor alone for n ticks in state st; errs(k) = the HAL's count of joint j at
// tick k (the other joint stays clean).  Returns the 1-based tripping tick or 0.
int noise_run(int n, uint8_t st, uint8_t j, int (*errs)(int), uint8_t start = 0) {
  fake::reset();
  hw.enc_errors[0] = hw.enc_errors[1] = start;
  Bench b;
  if (st != ST_ARMED) b.s.set_state(st);
  for (int k = 0; k < n; ++k) {
    hw.enc_errors[j] = static_cast<uint8_t>(start + errs(k));
    b.s.kick_heartbeat(1000);
    b.s.check(b.c, b.in);
    if (b.s.faults()) {
      CHECK_EQ(b.s.faults(), (uint32_t)F_ENCODER);
      CHECK_EQ(b.s.fault_joint(), j);
      CHECK_EQ(b.s.state(), ST_FAULT);
      return k + 1;
    }
  }
  return 0;
}
int g_phase = 0;
int burst3(int k) { return k >= 10 ? 3 : 0; }                           // 3 at once: below the 4
int every10(int k) { return k >= g_phase ? (k - g_phase) / 10 + 1 : 0; }  // 100/s from tick g_phase
int every40(int k) { return k / 40; }                                    // 25/s: 4 never within 100 ms
int burst4(int k) { return k >= 7 ? 4 : 0; }

void test_encoder_noise() {
  CHECK_EQ(noise_run(500, ST_ARMED, 0, burst3), 0);
  CHECK_EQ(noise_run(1000, ST_ARMED, 1, every40), 0);
  CHECK_EQ(noise_run(50, ST_ARMED, 1, burst4), 8);         // in the tick the 4th is seen
  CHECK_EQ(noise_run(50, ST_DISARMED, 0, burst4), 8);      // in any state (the zero is lost)
  CHECK_EQ(noise_run(50, ST_HOLD, 1, burst4), 8);
  CHECK_EQ(noise_run(50, ST_ARMED, 0, burst4, 254), 8);    // the count wraps modulo 256
  // The contract: >= 100 impossible transitions/s trip within 50 ms of the first, whatever
  // the phase of the window (the 4th arrives 30 ticks after the first).
  for (g_phase = 0; g_phase < 120; ++g_phase) {
    const int t = noise_run(400, ST_RUNNING, g_phase & 1, every10);
    CHECK(t > g_phase && t - 1 - g_phase <= 50, "100/s noise from tick %d tripped at %d", g_phase, t);
    CHECK_EQ(t - 1 - g_phase, 30);
  }
}

// End to end through fw_tick with the fake HAL: noise on joint 1 while ARMED latches ENCODER,
// PWM 0 in the tripping tick, the event value the errors seen; ClearFault then needs a new
// Zero, and a clear encoder afterwards does not trip again.
void test_encoder_noise_e2e() {
  fake::bring_up(base());
  const int ticks = run_until_fault(200, [](int k) { if (k % 5 == 0) ++hw.enc_errors[1]; });
  CHECK(ticks >= 16 && ticks <= 17, "noise at 200/s tripped after %d ticks", ticks);
  expect_fault("encoder noise", proto::FaultBit::ENCODER, 1);
  CHECK_EQ(g_core.sup.fault_value(), 4);
  CHECK_EQ(cmd0(CLEAR), 0);
  fake::run(300);
  CHECK_EQ(fake::state(), DISARMED);
  CHECK_EQ(cmd0(ARM), 2);  // NOT_ZEROED
}

}  // namespace

int main() {
  test_power_on();
  test_transitions();
  test_faults();
  test_timing_reported();
  test_encoder_rule();
  test_limit_edges();
  test_large_steps();
  test_first_fault_wins();
  test_disarmed_filter();
  test_stall_edges();
  test_stall_thresholds_from_configure();
  test_first_active_tick_checks_everything();
  test_encoder_noise();
  test_encoder_noise_e2e();
  printf("%d checks, %d failures\n", g_checks, g_fail);
  return g_fail;
}
