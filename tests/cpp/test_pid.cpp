// PID unit tests.  Expected duties are worked out by hand from the gain units
// (kp duty/count, ki duty/(count*tick), kd and kff duty/(count/tick), all Q8; kd and kff
// unsigned).  The measured velocity is v += (step - v)/8 per tick (kPidVelShift = 3).
#include <string.h>

#include "fake_hal.h"
#include "fivebar/pid.h"
#include "pid_model.h"

using namespace fivebar;

namespace {

// A configuration whose joint 0 has the given gains (in natural units).
Config gains(double kp, double ki, double kd, double kff, int16_t pwm_limit = 800, int32_t i_limit_duty = 300) {
  Config c;
  config_defaults(c);
  c.kp[0] = static_cast<int16_t>(kp * 256);
  c.ki[0] = static_cast<int16_t>(ki * 256);
  c.kd[0] = static_cast<uint16_t>(kd * 256);    // unsigned Q8: up to 256
  c.kff[0] = static_cast<uint16_t>(kff * 256);
  c.pwm_limit[0] = pwm_limit;
  c.i_limit[0] = i_limit_duty * 256;
  return c;
}

PidInput input(double sp_counts, int32_t pos, double vsp_counts_per_tick = 0, int32_t vmeas = 0) {
  PidInput in;
  in.sp_q16 = static_cast<int32_t>(sp_counts * 65536.0);
  in.vel_q48 = static_cast<int64_t>(vsp_counts_per_tick * 281474976710656.0);
  in.g_q20 = 0;
  in.pos = pos;
  in.vel = vmeas;
  in.gravity = false;
  return in;
}

void test_proportional_sign() {
  Pid p;
  p.reset();
  bool sat;
  Config c = gains(20, 0, 0, 0);
  CHECK_EQ(p.update(c, 0, input(10, 0), sat), 200);  // 20 duty/count * 10 counts
  CHECK(!sat, "not saturated");
  CHECK_EQ(p.update(c, 0, input(-10, 0), sat), -200);
  CHECK_EQ(p.update(c, 0, input(100, 103), sat), -60);
  CHECK_EQ(p.update(c, 0, input(0.5, 0), sat), 10);  // sub-count setpoints count (Q16 setpoint)
}

void test_output_limit() {
  Pid p;
  p.reset();
  bool sat = false;
  Config c = gains(20, 0, 0, 0, 500);
  CHECK_EQ(p.update(c, 0, input(100, 0), sat), 500);
  CHECK(sat, "saturated at +limit");
  CHECK_EQ(p.update(c, 0, input(-100, 0), sat), -500);
  CHECK(sat, "saturated at -limit");
  // A huge error (beyond the int16 error range) still gives the limit, not a wrap.
  CHECK_EQ(p.update(c, 0, input(0, 1000000), sat), -500);
  CHECK_EQ(p.update(c, 0, input(0, -1000000), sat), 500);
}

void test_integral_and_antiwindup() {
  Pid p;
  p.reset();
  bool sat;
  Config c = gains(1, 1, 0, 0, 800, 300);  // ki: 1 duty per count per tick
  int16_t d = 0;
  for (int k = 0; k < 10; ++k) d = p.update(c, 0, input(2, 0), sat);
  // kp*e + ki*sum(e) = 1*2 + 1*(2*10) = 22
  CHECK_EQ(d, 22);
  // Clamp of the integral at i_limit = 300 duty: after many ticks, P + 300.
  for (int k = 0; k < 1000; ++k) d = p.update(c, 0, input(2, 0), sat);
  CHECK_EQ(d, 302);
  CHECK_EQ(p.integral_q16() >> 16, 300);
  // Saturated output: the integrator stops growing (conditional integration).
  p.reset();
  Config s = gains(10, 1, 0, 0, 100, 1000);
  for (int k = 0; k < 5; ++k) d = p.update(s, 0, input(5, 0), sat);  // P = 50, I = 25 after 5 ticks -> 75
  CHECK_EQ(d, 75);
  int32_t before = 0;
  for (int k = 0; k < 200; ++k) {
    d = p.update(s, 0, input(20, 0), sat);  // P = 200 > limit 100
    if (k == 0) before = p.integral_q16();
  }
  CHECK(sat && d == 100, "saturated at the limit, duty %d", d);
  CHECK(p.integral_q16() == before, "integral grew in saturation: %d -> %d (Q16)", before, p.integral_q16());
  // It still integrates in the direction that leaves saturation.
  d = p.update(s, 0, input(-1, 0), sat);
  CHECK(p.integral_q16() < before, "integral did not unwind");
}

void test_feedforward() {
  Pid p;
  p.reset();
  bool sat;
  // kff 100 duty/(count/tick) at 0.5 count/tick, no error -> 50.
  CHECK_EQ(p.update(gains(20, 0, 0, 100), 0, input(0, 0, 0.5), sat), 50);
  CHECK_EQ(p.update(gains(20, 0, 0, 100), 0, input(0, 0, -0.25), sat), -25);
  // kff beyond the old int16 Q8 field: 200 duty/(count/tick) at 0.5 count/tick -> 100.
  CHECK_EQ(p.update(gains(20, 0, 0, 200), 0, input(0, 0, 0.5), sat), 100);
  // kd on the velocity error with the filtered measured velocity.  From rest, one step of 2
  // counts: v = 2/8 = 0.25 count/tick -> kd*(0.5 - 0.25) = 10*0.25 = 2.5 -> 2 (floor).
  p.reset();
  CHECK_EQ(p.update(gains(0, 0, 10, 0), 0, input(0, 0, 0.5, 2), sat), 2);
  // Steps of 2 for long: v -> 2 (to within the filter's Q12 truncation) -> 10*(0.5 - 2) = -15.
  int16_t d = 0;
  for (int k = 0; k < 200; ++k) d = p.update(gains(0, 0, 10, 0), 0, input(0, 0, 0.5, 2), sat);
  CHECK_EQ(d, -15);
  // kd above the old int16 field (200 duty/(count/tick)): at 0.5 count/tick measured as
  // 0,1,0,1 counts, a one-tick difference would swing the D term by kd*1 = 200 duty every tick
  // (the buzz).  Filtered, v alternates between v1 = (7/8) v0 + 1/8 and v0 = (7/8) v1, i.e.
  // v1 = 8/15 and v0 = 7/15 count/tick: a swing of kd/15 = 13.3 duty about zero error.
  p.reset();
  int16_t lo = 32767, hi = -32768;
  for (int k = 0; k < 400; ++k) {
    d = p.update(gains(0, 0, 200, 0), 0, input(0, 0, 0.5, k & 1), sat);
    if (k >= 200) { lo = d < lo ? d : lo; hi = d > hi ? d : hi; }
  }
  CHECK(hi - lo <= 15 && hi - lo >= 12, "D term swing %d duty (expected 13.3)", hi - lo);
  CHECK(lo >= -8 && hi <= 7, "D term not centred on zero velocity error: %d..%d", lo, hi);
  // Gravity feed-forward: added only when enabled.
  PidInput in = input(0, 0);
  in.g_q20 = 37 << 20;
  CHECK_EQ(p.update(gains(20, 0, 0, 0), 0, in, sat), 0);
  in.gravity = true;
  CHECK_EQ(p.update(gains(20, 0, 0, 0), 0, in, sat), 37);
  in.g_q20 = -(12 << 20);
  CHECK_EQ(p.update(gains(20, 0, 0, 0), 0, in, sat), -12);
}


// ---- The README's formula in plain 64-bit arithmetic, as a model (pid_model.h) ----
using pid_model::Model;
using pid_model::clamp64;
using pid_model::floor_div;

uint32_t rng_state = 12345;
uint32_t rnd() {  // LCG (Numerical Recipes constants), high bits
  rng_state = rng_state * 1664525u + 1013904223u;
  return rng_state;
}
int32_t rnd_range(int32_t lo, int32_t hi) { return lo + static_cast<int32_t>(rnd() % static_cast<uint32_t>(hi - lo + 1)); }

// 400 random configurations x 100 ticks: inputs spread around every saturation edge (error
// +-128 counts, setpoint velocity +-8 counts/tick, measured step +-3, output and integral
// limits).  Gains kd, kff <= 32767 so that the model's sum needs no 32-bit wrap.
void test_matches_model() {
  int mismatches = 0;
  for (int cfg = 0; cfg < 400; ++cfg) {
    Config c;
    config_defaults(c);
    const uint8_t j = static_cast<uint8_t>(cfg & 1);
    c.kp[j] = static_cast<int16_t>(rnd_range(0, 32767));
    c.ki[j] = static_cast<int16_t>(rnd_range(0, cfg % 3 ? 2000 : 32767));
    c.kd[j] = static_cast<uint16_t>(rnd_range(0, 32767));
    c.kff[j] = static_cast<uint16_t>(rnd_range(0, 32767));
    c.pwm_limit[j] = static_cast<int16_t>(rnd_range(1, 1024));
    c.i_limit[j] = rnd_range(0, 1024 * 256);
    Pid p;
    p.reset();
    Model m;
    const int32_t base = rnd_range(-100000, 100000);
    for (int k = 0; k < 100; ++k) {
      PidInput in;
      in.pos = base + rnd_range(-3, 3);
      in.sp_q16 = static_cast<int32_t>(static_cast<uint32_t>(in.pos + rnd_range(-140, 140)) << 16) + rnd_range(0, 65535);
      if (k % 7 == 0) in.sp_q16 = static_cast<int32_t>(rnd());  // anything, incl. wrap-around
      const int32_t vhi = rnd_range(-(10 << 16), 10 << 16);  // Q16 counts/tick, +-10
      in.vel_q48 = static_cast<int64_t>(static_cast<uint64_t>(static_cast<int64_t>(vhi)) << 32) + rnd();
      in.g_q20 = static_cast<int32_t>(rnd()) >> rnd_range(1, 8);
      in.vel = rnd_range(-6, 6);
      in.gravity = (rnd() & 1) != 0;
      bool sat = false, msat = true;
      const int16_t d = p.update(c, j, in, sat);
      const int16_t md = m.update(c, j, in, msat);
      if (d != md || sat != msat || p.integral_q16() != m.i_q16) {
        if (++mismatches <= 5)
          CHECK(false, "cfg %d tick %d: duty %d sat %d I %d, model %d %d %lld", cfg, k, d, sat, p.integral_q16(), md,
                msat, (long long)m.i_q16);
      }
    }
  }
  CHECK_EQ(mismatches, 0);
}

// The error's saturation edge: +-128 counts of error in Q8 (e = 32767 / -32768).
void test_error_edges() {
  bool sat;
  Config c = gains(1.0 / 256, 0, 0, 0, 1024);  // kp = 1 (Q8): u_q16 = e_q8, below one duty
  Pid p;
  p.reset();
  CHECK_EQ(p.update(c, 0, input(0, -127), sat), 0);   // e = 127*256 = 32512 -> 0 duty
  c = gains(1, 0, 0, 0, 1024);
  CHECK_EQ(p.update(c, 0, input(0, -127), sat), 127);  // 1 duty/count * 127 counts
  CHECK_EQ(p.update(c, 0, input(0, -128), sat), 127);  // saturated: 32767 Q8 = 127.996 counts
  CHECK_EQ(p.update(c, 0, input(0, 128), sat), -128);
  CHECK_EQ(p.update(c, 0, input(0, 129), sat), -128);
  CHECK_EQ(p.update(c, 0, input(-0.5, 0), sat), -1);   // floor of -0.5 duty
}

// The setpoint velocity saturates at +-8 counts/tick (Q12 int16) before kff.
void test_velocity_edges() {
  bool sat;
  Pid p;
  p.reset();
  Config c = gains(0, 0, 0, 100, 1024);
  CHECK_EQ(p.update(c, 0, input(0, 0, 7.0), sat), 700);
  CHECK_EQ(p.update(c, 0, input(0, 0, 9.0), sat), 799);   // 32767/4096 = 7.9998 -> 799.98
  CHECK_EQ(p.update(c, 0, input(0, 0, -9.0), sat), -800);
  // A measured step beyond +-3 counts/tick counts as 3: from rest v = 3/8, kd 8 -> -3 duty.
  p.reset();
  CHECK_EQ(p.update(gains(0, 0, 8, 0, 1024), 0, input(0, 0, 0, 50), sat), -3);
}

}  // namespace

int main() {
  test_proportional_sign();
  test_output_limit();
  test_integral_and_antiwindup();
  test_feedforward();
  test_matches_model();
  test_error_edges();
  test_velocity_edges();
  printf("%d checks, %d failures\n", g_checks, g_fail);
  return g_fail;
}
