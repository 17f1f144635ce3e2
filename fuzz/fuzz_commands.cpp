// libFuzzer target 2: the firmware core's serial input and command handler.
//
// fw_init(), then the input is read as a list of records; each record either feeds
// bytes to the core's serial input, sends one well-formed frame (any id, seq and
// payload, with a correct CRC, so the fuzzer does not have to find CRCs), sends one
// of the host's commands with valid contents (to reach deep states: identified,
// configured, zeroed, trajectory committed, armed, running), runs ticks, or changes
// the hardware (e-stop, encoder jumps, I2C failures, a full TX buffer, slow ticks,
// EEPROM corruption, power cycles).  After every tick the safety invariants of
// docs/safety.md are checked against the HAL's outputs; a violation aborts (a crash
// for libFuzzer), as do ASan and UBSan findings.
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fivebar/core.h"
#include "fivebar/firmware.h"
#include "fivebar/framing.h"
#include "fivebar/hal.h"
#include "fuzz_hal.h"

using fivebar::g_core;
using fuzzhal::hw;
using fuzzhal::violation;

namespace {

bool g_selftest = false;  // FIVEBAR_FUZZ_SELFTEST=1: the checker is told "e-stop pressed" while the core is not
bool g_trace = false;     // FIVEBAR_FUZZ_TRACE=1: print every state change (for the tests and for triage)
uint8_t g_last_state = 0xFF;

constexpr uint32_t kMaxTicks = 1500;  // per input: keeps executions fast (15 heartbeat timeouts of 100 ms)

struct Cursor {
  const uint8_t* p;
  size_t n, i;
  bool more() const { return i < n; }
  uint8_t u8() { return i < n ? p[i++] : 0; }
  uint16_t u16() { uint16_t v = u8(); return static_cast<uint16_t>(v | (u8() << 8)); }
  uint32_t u32() { uint32_t v = u16(); return v | (static_cast<uint32_t>(u16()) << 16); }
};

struct Tracker {
  uint32_t ticks;
  uint8_t seq;
  int32_t enc_prev[2];
  uint32_t last_kick_tick;  // g_core.tick when the watchdog was last fed: a Heartbeat, or Arm
  bool homed_since_boot;    // a Home was accepted since the last power cycle
  uint32_t generation;      // of the active trajectory
  uint32_t commit_oks;      // Ack(TrajCommit, OK) frames seen
};
Tracker T;

void send_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint16_t len) {
  // Manual framing so that oversized payloads (with a correct CRC) reach the decoder too.
  uint8_t raw[512];
  if (len > sizeof(raw) - 4) len = sizeof(raw) - 4;
  raw[0] = id;
  raw[1] = seq;
  memcpy(raw + 2, payload, len);
  const uint16_t crc = fivebar::crc16_ccitt(raw, static_cast<uint16_t>(len + 2));
  raw[len + 2] = static_cast<uint8_t>(crc);
  raw[len + 3] = static_cast<uint8_t>(crc >> 8);
  uint8_t wire[560];
  const uint16_t n = fivebar::cobs_encode(raw, static_cast<uint16_t>(len + 4), wire, sizeof(wire) - 1);
  if (n == 0) return;
  wire[n] = 0;
  fuzzhal::feed(wire, static_cast<uint32_t>(n + 1));
}

template <class M>
void send_msg(const M& m) {
  uint8_t payload[M::SIZE > 0 ? M::SIZE : 1];
  const uint16_t n = m.encode(payload);
  send_frame(static_cast<uint8_t>(M::ID), ++T.seq, payload, n);
}

void observe_poll() {
  if (g_core.hb_kick) T.last_kick_tick = g_core.tick;
  const uint32_t gen = g_core.traj.generation();
  if (gen != T.generation) {
    const uint32_t oks = fuzzhal::ok_commits();
    if (oks == T.commit_oks) violation("active trajectory changed without an OK TrajCommit", gen, T.generation);
    T.commit_oks = oks;
    T.generation = gen;
  }
}

void poll() {
  fivebar::fw_poll();
  observe_poll();
}

bool drive_state(uint8_t st) {
  return st == fivebar::ST_ARMED || st == fivebar::ST_RUNNING || st == fivebar::ST_HOLD || st == fivebar::ST_HOMING;
}

void check_after_tick() {
  const uint8_t st = g_core.sup.state();
  if (g_trace && st != g_last_state) {
    fprintf(stderr, "trace tick=%u state=%u faults=0x%x enabled=%d\n", static_cast<unsigned>(g_core.tick), st,
            static_cast<unsigned>(g_core.sup.faults()), hw.enabled ? 1 : 0);
    g_last_state = st;
  }
  // Self-test: the checker believes the e-stop is pressed (the core does not), so the first
  // driven tick must abort: proof that a violation is caught and reported.
  if (hw.estop_checker || g_selftest) {
    if (hw.enabled || hw.duty[0] || hw.duty[1]) violation("e-stop input active but the motors are driven", hw.duty[0], hw.duty[1]);
  }
  if (hw.estop_checker) {
    if (st != fivebar::ST_FAULT || !(g_core.sup.faults() & fivebar::F_ESTOP))
      violation("e-stop input active but no latched ESTOP fault", st, static_cast<long>(g_core.sup.faults()));
  }
  if (st == fivebar::ST_FAULT || st == fivebar::ST_DISARMED) {
    if (hw.enabled || hw.duty[0] || hw.duty[1]) violation("motors driven in DISARMED/FAULT", st, hw.duty[0]);
  }
  const uint32_t now = g_core.tick;
  if (hw.enabled) {
    if (!drive_state(st)) violation("motors enabled outside ARMED/RUNNING/HOLD/HOMING", st);
    // Homing is what sets the zero, and it needs no trajectory (it ends in HOLD, zeroed or not):
    // both hold unless a Home was accepted since the power cycle.
    const bool homing = st == fivebar::ST_HOMING;
    if (!T.homed_since_boot && !g_core.zeroed) violation("motors enabled without a zero reference");
    if (!T.homed_since_boot && !g_core.traj.valid()) violation("motors enabled without a trajectory");
    const uint32_t timeout = g_core.cfg.heartbeat_timeout_ms;
    if (now - T.last_kick_tick > timeout + 1) violation("heartbeat watchdog late: motors on", static_cast<long>(now - T.last_kick_tick), timeout);
    for (uint8_t j = 0; j < 2; ++j) {
      const int32_t soft_min = g_core.cfg.soft_min[j], soft_max = g_core.cfg.soft_max[j];
      const int64_t ferr_limit = g_core.cfg.ferr_limit[j];
      const int32_t pos = g_core.pos[j];
      // the homed joint's count is not referenced yet: its soft limits do not apply
      if (!(homing && j == g_core.homing.joint) && (pos < soft_min || pos > soft_max))
        violation("motors on outside the soft limits", j, pos);
      const int64_t sp = (static_cast<int64_t>(g_core.sp_q16[j]) + 0x8000) >> 16;
      const int64_t ferr = sp - pos;
      if (ferr > ferr_limit || -ferr > ferr_limit) violation("motors on beyond the following-error limit", j, static_cast<long>(ferr));
      const int64_t step = static_cast<int64_t>(static_cast<int32_t>(static_cast<uint32_t>(hw.enc[j]) - static_cast<uint32_t>(T.enc_prev[j])));
      if (step > fivebar::kEncoderMaxStep || -step > fivebar::kEncoderMaxStep) violation("motors on after an implausible encoder step", j, static_cast<long>(step));
    }
    if (8u * hw.cycles_step > 16000u) violation("motors on after a tick overran its budget", hw.cycles_step);
  }
}

// The counter wraps modulo 2^32 (hal.h), so it moves with unsigned arithmetic.
void enc_add(uint8_t j, int32_t d) {
  hw.enc[j] = static_cast<int32_t>(static_cast<uint32_t>(hw.enc[j]) + static_cast<uint32_t>(d));
}

void tick() {
  for (uint8_t j = 0; j < 2; ++j) enc_add(j, (hw.enabled ? hw.duty[j] : 0) * hw.plant_gain / 1024);
  const uint8_t before = g_core.sup.state();
  fivebar::fw_tick();
  ++T.ticks;
  // Only Heartbeat frames (hb_kick, observe_poll) and Arm (which starts the countdown in the
  // tick that executes it) feed the watchdog; no other frame does.
  if (before == fivebar::ST_DISARMED &&
      (g_core.sup.state() == fivebar::ST_ARMED || g_core.sup.state() == fivebar::ST_HOMING))
    T.last_kick_tick = g_core.tick;  // Home starts the countdown as Arm does
  if (g_core.sup.state() == fivebar::ST_HOMING) T.homed_since_boot = true;
  check_after_tick();
  T.enc_prev[0] = hw.enc[0];
  T.enc_prev[1] = hw.enc[1];
  poll();
}

void power_cycle(uint8_t cause) {
  hw.enc[0] = hw.enc[1] = 0;  // the counters restart at 0; RAM is lost, the EEPROM is kept
  hw.rx_head = hw.rx_tail = 0;
  hw.reset_cause = cause;
  hw.i2c_busy = false;
  fivebar::fw_init();
  T.enc_prev[0] = T.enc_prev[1] = 0;
  T.generation = g_core.traj.generation();
  T.last_kick_tick = 0;
  T.homed_since_boot = false;
  const uint8_t st = g_core.sup.state();
  if (hw.enabled || hw.duty[0] || hw.duty[1]) violation("motors on after a power cycle");
  if (g_core.zeroed) violation("zero reference survived a power cycle");
  if (st != fivebar::ST_DISARMED && st != fivebar::ST_FAULT) violation("power-on state not DISARMED/FAULT", st);
  if ((cause == fivebar::RC_WATCHDOG || cause == fivebar::RC_BROWN_OUT) && !(g_core.sup.faults() & fivebar::F_POWER_ON))
    violation("watchdog/brown-out reset without a POWER_ON fault", cause);
}

void macro(Cursor& c) {
  const uint8_t which = c.u8() % 14;
  switch (which) {
    case 0: { proto::Identify m; m.host_schema_hash = (c.u8() & 0x80) ? c.u32() : proto::SCHEMA_HASH; send_msg(m); break; }
    case 1: {
      proto::Configure m;
      memset(&m, 0, sizeof(m));
      const uint8_t v = c.u8();
      for (int j = 0; j < 2; ++j) {
        m.kp[j] = static_cast<int16_t>(20 * 256 + (v & 1 ? c.u16() % 4096 : 0));
        m.ki[j] = static_cast<int16_t>(v & 2 ? c.u8() : 0);
        m.kd[j] = static_cast<int16_t>(v & 4 ? c.u8() * 16 : 0);
        m.kff[j] = 0;
        m.i_limit[j] = 100 * 256;
        m.pwm_limit[j] = static_cast<int16_t>(v & 8 ? 1 + c.u16() % 1024 : 800);
        m.soft_min[j] = v & 16 ? -static_cast<int32_t>(c.u16()) : -2000;
        m.soft_max[j] = v & 16 ? static_cast<int32_t>(c.u16()) + 1 : 2000;
        m.vel_limit[j] = static_cast<uint16_t>(v & 32 ? 1 + c.u16() % 65535 : 6000);
        m.ferr_limit[j] = static_cast<uint16_t>(v & 32 ? 1 + c.u8() : 100);
        m.enc_sign[j] = (v & 64) && (c.u8() & 1) ? -1 : 1;
        m.motor_sign[j] = 1;
        m.zero_offset[j] = v & 128 ? static_cast<int16_t>(c.u16()) : 0;
        m.stall_travel[j] = v & 128 ? c.u8() : 3;  // 0 and 128..255 are refused
        m.hold_error[j] = v & 128 ? c.u8() : 8;
      }
      m.counts_per_rev_milli = 1632672;
      m.heartbeat_timeout_ms = static_cast<uint16_t>(c.u8() & 1 ? 1 + c.u16() % 2000 : 100);
      m.start_tolerance = 20;
      m.gravity_ff = c.u8() & 1;
      send_msg(m);
      break;
    }
    case 2: { proto::Zero m; send_msg(m); break; }
    case 3: {  // a whole upload: TrajBegin, chunks, TrajCommit (optionally cut short or corrupted)
      const uint8_t nseg = static_cast<uint8_t>(1 + c.u8() % 3);
      const uint8_t mode = c.u8();
      uint8_t blob[3 * proto::Segment::SIZE];
      for (uint8_t s = 0; s < nseg; ++s) {
        proto::Segment seg;
        memset(&seg, 0, sizeof(seg));
        seg.n_ticks = static_cast<uint16_t>(1 + c.u8() * 4);
        int32_t* d[2] = {seg.d0, seg.d1};
        for (int j = 0; j < 2; ++j) {
          if (mode & 1) {
            for (int i = 0; i < 6; ++i) d[j][i] = static_cast<int32_t>(c.u32());  // anything
          } else {
            d[j][0] = 0;  // starts at the zero pose
            d[j][1] = static_cast<int8_t>(c.u8()) * (1 << 16);  // up to 0.5 counts/tick
            d[j][2] = static_cast<int8_t>(c.u8()) * (1 << 8);
          }
        }
        if (mode & 2) { seg.g0[0] = static_cast<int32_t>(c.u32()); seg.g1[1] = static_cast<int32_t>(c.u32()); }
        seg.encode(blob + s * proto::Segment::SIZE);
      }
      const uint16_t total = static_cast<uint16_t>(nseg * proto::Segment::SIZE);
      proto::TrajBegin b;
      b.n_segments = nseg;
      b.total_bytes = total;
      b.crc16 = fivebar::crc16_ccitt(blob, total);
      if (mode & 4) b.crc16 ^= 1;
      send_msg(b);
      const uint16_t stop_at = (mode & 8) ? static_cast<uint16_t>(c.u8() % (total + 1)) : total;  // cut short
      for (uint16_t off = 0; off < stop_at; off = static_cast<uint16_t>(off + proto::CHUNK_BYTES)) {
        proto::TrajChunk ch;
        ch.offset = off;
        ch.data_len = static_cast<uint8_t>(total - off < proto::CHUNK_BYTES ? total - off : proto::CHUNK_BYTES);
        memcpy(ch.data, blob + off, ch.data_len);
        send_msg(ch);
        for (int k = 0; k < 4; ++k) poll();  // the host waits for each Ack
      }
      if (!(mode & 16)) { proto::TrajCommit m; send_msg(m); }
      break;
    }
    case 4: { proto::Arm m; send_msg(m); break; }
    case 5: { proto::Start m; m.cycles = static_cast<uint16_t>(c.u8() % 4); send_msg(m); break; }
    case 6: { proto::Stop m; send_msg(m); break; }
    case 7: { proto::EStop m; send_msg(m); break; }
    case 8: { proto::ClearFault m; send_msg(m); break; }
    case 9: { proto::Heartbeat m; m.host_time_ms = c.u32(); send_msg(m); break; }
    case 10: { proto::GetStatus m; send_msg(m); break; }
    case 11: { proto::Disarm m; send_msg(m); break; }
    case 12: {
      proto::Home m;
      m.first_joint = c.u8() & 1;
      for (int j = 0; j < 2; ++j) {
        m.step_q16[j] = static_cast<int32_t>(c.u8() & 1 ? c.u32() : 1486u * (c.u8() & 1 ? 1u : 0xFFFFFFFFu));
        m.stop_count[j] = static_cast<int32_t>(static_cast<int16_t>(c.u16()));
        m.backoff_count[j] = static_cast<int32_t>(static_cast<int16_t>(c.u16()));
      }
      m.duty_limit = static_cast<uint16_t>(c.u16() % 500);
      m.detect_ma = static_cast<uint16_t>(c.u16() % 3000);
      m.still_ticks = static_cast<uint16_t>(c.u8());
      m.max_ticks = static_cast<uint16_t>(c.u16());
      m.min_travel = static_cast<uint16_t>(c.u8() & 1 ? c.u16() : 4);
      send_msg(m);
      break;
    }
    default: --T.seq; break;  // the next frame repeats the last seq: a retransmission / replay
  }
}

void hal_op(Cursor& c) {
  const uint8_t what = c.u8() % 10;
  switch (what) {
    case 0: hw.estop = hw.estop_checker = !hw.estop; break;
    case 1: { const uint8_t j = c.u8() & 1; enc_add(j, static_cast<int8_t>(c.u8())); break; }          // small motion / noise
    case 2: { const uint8_t j = c.u8() & 1; enc_add(j, static_cast<int32_t>(c.u32())); break; }        // glitch, wire fault
    case 3: hw.i2c_mode = c.u8() % fuzzhal::I2C_MODES; break;
    case 4: hw.tx_free = c.u8(); break;                                                                 // a slow host
    case 5: hw.cycles_step = static_cast<uint16_t>(c.u8() * 16); break;                                 // slow ticks
    case 6: { const uint16_t a = c.u16() % fuzzhal::kNvSize; hw.nv[a] = c.u8(); break; }               // EEPROM corruption
    case 7: hw.nv_busy_every = c.u8() & 7; break;
    case 8: { for (int k = 0; k < 14; ++k) hw.imu_regs[k] = c.u8(); break; }
    default: hw.plant_gain = c.u8() & 31; break;
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const char* s = getenv("FIVEBAR_FUZZ_SELFTEST");
  g_selftest = s && *s == '1';
  const char* t = getenv("FIVEBAR_FUZZ_TRACE");
  g_trace = t && *t == '1';
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > 16384) return 0;
  fuzzhal::reset();
  memset(&T, 0, sizeof(T));
  g_last_state = 0xFF;
  fivebar::fw_init();
  T.generation = g_core.traj.generation();
  if (hw.enabled) violation("motors enabled at power-on");
  // the current-sense zero is calibrated in the first ticks (Arm answers BUSY until then):
  // let it finish, so that the seeds' sessions reach RUNNING as before
  for (int k = 0; k <= fivebar::pw::kCalTicks; ++k) tick();
  Cursor c = {data, size, 0};
  while (c.more() && T.ticks < kMaxTicks) {
    const uint8_t op = c.u8();
    switch (op & 7) {
      case 0: {  // raw bytes
        const uint8_t n = c.u8();
        const size_t k = n < c.n - c.i ? n : c.n - c.i;
        fuzzhal::feed(c.p + c.i, static_cast<uint32_t>(k));
        c.i += k;
        break;
      }
      case 1: {  // one frame with a correct CRC: id, seq, length (may exceed MAX_PAYLOAD), payload
        const uint8_t id = c.u8(), seq = c.u8();
        uint16_t n = c.u8();
        if (op & 0x80) n = static_cast<uint16_t>(n + 90);  // around and beyond MAX_PAYLOAD
        uint8_t payload[400];
        for (uint16_t k = 0; k < n && k < sizeof(payload); ++k) payload[k] = c.u8();
        send_frame(id, seq, payload, n < sizeof(payload) ? n : sizeof(payload));
        break;
      }
      case 2: {  // ticks
        uint32_t n = 1u + c.u8();
        if (op & 0x80) n *= 8;
        for (uint32_t k = 0; k < n && T.ticks < kMaxTicks; ++k) tick();
        break;
      }
      case 3: hal_op(c); break;
      case 4: power_cycle(c.u8() % 5); break;
      case 5: { const uint8_t n = static_cast<uint8_t>(1 + (c.u8() & 15)); for (uint8_t k = 0; k < n; ++k) poll(); break; }
      default: macro(c); break;  // 6, 7
    }
  }
  for (int k = 0; k < 4; ++k) tick();  // let the last commands take effect under the checker
  return 0;
}
