// Fake HAL for the unit tests (see fake_hal.h).
#include "fake_hal.h"

#include <string.h>

#include "fivebar/firmware.h"
#include "fivebar/framing.h"
#include "fivebar/hal.h"
#include "fivebar/core.h"


namespace fake {

Hw hw;

void reset(bool keep_eeprom) {
  static uint8_t saved[sizeof(hw.nv)];
  if (keep_eeprom) memcpy(saved, hw.nv, sizeof(saved));
  memset(&hw, 0, sizeof(hw));
  if (keep_eeprom) memcpy(hw.nv, saved, sizeof(saved));
  else memset(hw.nv, 0xFF, sizeof(hw.nv));
  hw.cycles_step = 10;
  hw.cycles_per_tick = 16000;
  hw.tx_cap = sizeof(hw.tx);
  hw.nv_size = 1024;
  hw.board = 0;
  hw.reset_cause = 1;  // POWER_ON
  // A plausible IMU sample: accel z = +1 g (16384), gyro x = 131 (1 deg/s).
  const uint8_t regs[14] = {0x00, 0x10, 0xFF, 0xF0, 0x40, 0x00, 0x00, 0x00, 0x00, 0x83, 0x00, 0x00, 0xFF, 0x7D};
  memcpy(hw.imu_regs, regs, 14);
}

void feed_rx(const uint8_t* p, uint32_t n) {
  for (uint32_t i = 0; i < n; ++i) hw.rx[(hw.rx_head++) % sizeof(hw.rx)] = p[i];
}

void send_raw(uint8_t id, uint8_t seq, const uint8_t* payload, uint16_t n) {
  uint8_t buf[proto::MAX_WIRE + 8];
  uint16_t len = fivebar::frame_encode(id, seq, payload, n, buf, sizeof(buf));
  if (len == 0) {
    printf("fake::send_raw: frame too long (id %u, %u bytes)\n", id, n);
    return;
  }
  feed_rx(buf, len);
}

int drain(Frame* out, int max, int* total) {
  fivebar::FrameDecoder dec;
  int n = 0, all = 0;
  for (uint32_t i = 0; i < hw.tx_len; ++i) {
    if (dec.feed(hw.tx[i])) {
      if (n < max && out) {
        out[n].id = dec.id();
        out[n].seq = dec.seq();
        out[n].len = dec.len();
        memcpy(out[n].payload, dec.payload(), dec.len());
        ++n;
      }
      ++all;
    }
  }
  hw.tx_len = 0;
  if (total) *total = all;
  return n;
}

void cycle() {
  fivebar::fw_poll();
  fivebar::fw_tick();
  fivebar::fw_poll();
}

void run(uint32_t n) {
  for (uint32_t i = 0; i < n; ++i) {
    fivebar::fw_tick();
    fivebar::fw_poll();
  }
}

uint8_t next_seq() {
  static uint8_t s = 0;
  return ++s;
}

proto::Ack command_raw(uint8_t id, uint8_t seq, const uint8_t* payload, uint16_t n, Frame* extra,
                       int* n_extra) {
  drain(0, 0);
  send_raw(id, seq, payload, n);
  cycle();
  static Frame frames[64];
  int total = 0;
  int got = drain(frames, 64, &total);
  proto::Ack ack;
  ack.cmd_id = 0;
  ack.cmd_seq = 0;
  ack.result = 255;
  ack.detail = 0;
  int ne = 0;
  for (int i = 0; i < got; ++i) {
    if (frames[i].id == static_cast<uint8_t>(proto::MsgId::Ack)) {
      proto::Ack::decode(frames[i].payload, frames[i].len, ack);
    } else if (frames[i].id != static_cast<uint8_t>(proto::MsgId::Telemetry) &&
               frames[i].id != static_cast<uint8_t>(proto::MsgId::TelemetryBatch) &&
               frames[i].id != static_cast<uint8_t>(proto::MsgId::Event) && extra && ne < 8) {
      extra[ne++] = frames[i];
    }
  }
  if (n_extra) *n_extra = ne;
  return ack;
}

proto::Status status() {
  Frame extra[8];
  int ne = 0;
  proto::GetStatus m;
  command(m, next_seq(), extra, &ne);
  proto::Status s;
  memset(&s, 0, sizeof(s));
  for (int i = 0; i < ne; ++i)
    if (extra[i].id == static_cast<uint8_t>(proto::MsgId::Status)) proto::Status::decode(extra[i].payload, extra[i].len, s);
  return s;
}

proto::Configure test_config() {
  proto::Configure c;
  memset(&c, 0, sizeof(c));
  for (int j = 0; j < 2; ++j) {
    c.kp[j] = 20 * 256;
    c.ki[j] = 0;
    c.kd[j] = 0;
    c.kff[j] = 0;
    c.i_limit[j] = 100 * 256;
    c.pwm_limit[j] = 800;
    c.soft_min[j] = -1000;
    c.soft_max[j] = 1000;
    c.vel_limit[j] = 5000;
    c.ferr_limit[j] = 50;
    c.enc_sign[j] = 1;
    c.motor_sign[j] = 1;
    c.zero_offset[j] = 0;
    c.stall_travel[j] = 3;  // the firmware's defaults (supervisor.h), the 34:1 gearmotor's
    c.hold_error[j] = 8;
  }
  c.counts_per_rev_milli = 1632672;
  c.heartbeat_timeout_ms = 200;
  c.start_tolerance = 10;
  c.gravity_ff = 0;
  return c;
}

uint16_t make_blob(uint8_t* blob, int32_t start0, int32_t start1, uint16_t n_ticks, int32_t v_q24, uint16_t n2) {
  proto::Segment s;
  memset(&s, 0, sizeof(s));
  s.n_ticks = n_ticks;
  s.d0[0] = static_cast<int32_t>(static_cast<uint32_t>(start0) << 16);
  s.d1[0] = static_cast<int32_t>(static_cast<uint32_t>(start1) << 16);
  uint16_t len = s.encode(blob);
  if (n2) {
    s.n_ticks = n2;
    s.d0[1] = v_q24;
    len = static_cast<uint16_t>(len + s.encode(blob + len));
  }
  return len;
}

uint8_t upload(const uint8_t* blob, uint16_t len, uint16_t crc_xor, int send_bytes) {
  proto::TrajBegin b;
  b.n_segments = static_cast<uint8_t>(len / proto::Segment::SIZE);
  b.total_bytes = len;
  b.crc16 = static_cast<uint16_t>(fivebar::crc16_ccitt(blob, len) ^ crc_xor);
  proto::Ack a = command(b, next_seq());
  if (a.result != 0) return a.result;
  const uint16_t n = send_bytes < 0 ? len : static_cast<uint16_t>(send_bytes);
  for (uint16_t off = 0; off < n; off += 48) {
    proto::TrajChunk ch;
    ch.offset = off;
    ch.data_len = static_cast<uint8_t>(n - off < 48 ? n - off : 48);
    memcpy(ch.data, blob + off, ch.data_len);
    a = command(ch, next_seq());
    if (a.result != 0) return static_cast<uint8_t>(100 + a.result);
  }
  return command(proto::TrajCommit(), next_seq()).result;
}

uint8_t state() { return fivebar::g_core.sup.state(); }
uint32_t faults() { return fivebar::g_core.sup.faults(); }

void init_calibrated() {
  fivebar::fw_init();
  run(fivebar::pw::kCalTicks + 1);
}

void bring_up(const proto::Configure& cfg, bool arm) {
  reset();
  init_calibrated();
  proto::Identify id;
  id.host_schema_hash = proto::SCHEMA_HASH;
  command(id, next_seq());
  command(cfg, next_seq());
  command(proto::Zero(), next_seq());
  uint8_t blob[2 * proto::Segment::SIZE];
  uint16_t len = make_blob(blob, 0, 0, 1000);
  upload(blob, len);
  if (arm) command(proto::Arm(), next_seq());
}

}  // namespace fake

// ---------------------------------------------------------------- the HAL ----
namespace fivebar {
namespace hal {
using fake::hw;

uint16_t cycles() {
  hw.cycles = static_cast<uint16_t>(hw.cycles + hw.cycles_step);
  return hw.cycles;
}
uint32_t cycles_per_tick() { return hw.cycles_per_tick; }
int32_t encoder_count(uint8_t joint) { return hw.enc[joint & 1]; }
uint8_t encoder_errors(uint8_t joint) { return hw.enc_errors[joint & 1]; }
void motor_pwm(uint8_t joint, int16_t duty) {
  hw.pwm[joint & 1] = duty;
  ++hw.pwm_writes;
}
void motors_enable(bool on) { hw.enabled = on; }
bool estop_active() { return hw.estop; }
bool motor_supply_present() { return !hw.supply_absent && (!hw.estop || hw.supply_stuck_on); }
uint8_t driver_fault() { return hw.enabled ? hw.driver_fault : 0; }
uint16_t current_adc(uint8_t joint) {
  if (joint >= 2) return 0;
  if (hw.adc_manual) return hw.adc[joint];
  // counts = zero + I * |duty| / (mA * duty per count), rounded, for the duty that was on
  // the bridge when the conversion being read was sampled (written the tick before last)
  const int32_t w = fivebar::g_core.applied[joint][1];
  const int32_t d = w < 0 ? -w : w;
  return static_cast<uint16_t>(fake::kFakeSenseZero + (d * fake::kFakeSenseMa + fivebar::pw::kSenseMaDuty / 2) /
                                                          fivebar::pw::kSenseMaDuty);
}
void current_adc_start() { ++hw.adc_starts; }

bool i2c_start(uint8_t addr7, const uint8_t* tx, uint8_t ntx, uint8_t* rx, uint8_t nrx) {
  if (hw.i2c_status == I2C_BUSY) return false;
  ++hw.i2c_starts;
  if (hw.i2c_mode == fake::I2C_STUCK) { hw.i2c_status = I2C_BUSY; return true; }
  if (hw.i2c_mode != fake::I2C_OK || addr7 != 0x68) {
    hw.i2c_status = hw.i2c_mode == fake::I2C_OK ? static_cast<uint8_t>(I2C_NACK) : hw.i2c_mode;
    return true;
  }
  if (ntx == 2 && nrx == 0 && hw.n_imu_writes < 8) {
    hw.imu_writes[hw.n_imu_writes][0] = tx[0];
    hw.imu_writes[hw.n_imu_writes][1] = tx[1];
    ++hw.n_imu_writes;
  }
  if (ntx == 1 && tx[0] == 0x3B && rx) {
    for (uint8_t i = 0; i < nrx && i < 14; ++i) rx[i] = hw.imu_regs[i];
  }
  hw.i2c_status = I2C_IDLE;  // completes "in the background" before the next tick
  return true;
}
uint8_t i2c_status() { return hw.i2c_status; }
void i2c_recover() {
  ++hw.i2c_recovers;
  hw.i2c_status = I2C_IDLE;
}

int16_t serial_read() {
  if (hw.rx_tail == hw.rx_head) return -1;
  return hw.rx[(hw.rx_tail++) % sizeof(hw.rx)];
}
uint16_t serial_write(const uint8_t* p, uint16_t n) {
  uint32_t room = hw.tx_cap > hw.tx_len ? hw.tx_cap - hw.tx_len : 0;
  if (n > room) n = static_cast<uint16_t>(room);
  memcpy(hw.tx + hw.tx_len, p, n);
  hw.tx_len += n;
  return n;
}
// The fake's TX is linear: the zero-copy path (the simulator's HAL tests the other one).
uint8_t* serial_reserve(uint16_t n) {
  const uint32_t room = hw.tx_cap > hw.tx_len ? hw.tx_cap - hw.tx_len : 0;
  return n <= room ? hw.tx + hw.tx_len : nullptr;
}
void serial_commit(uint16_t k) { hw.tx_len += k; }
uint16_t serial_tx_free() {
  uint32_t room = hw.tx_cap > hw.tx_len ? hw.tx_cap - hw.tx_len : 0;
  return room > 0xFFFF ? 0xFFFF : static_cast<uint16_t>(room);
}

// The fake's TX is a byte log that the test reads: always drained.
bool serial_tx_idle() { return true; }
void serial_set_baud(uint32_t baud) {
  if (baud != hw.baud) ++hw.baud_changes;
  hw.baud = baud;
}

uint16_t nv_size() { return hw.nv_size; }
void nv_read(uint16_t addr, uint8_t* p, uint16_t n) {
  for (uint16_t i = 0; i < n; ++i) p[i] = (addr + i < hw.nv_size) ? hw.nv[addr + i] : 0xFF;
}
bool nv_write_byte(uint16_t addr, uint8_t value) {
  if (hw.nv_busy_alternate) {
    hw.nv_toggle = !hw.nv_toggle;
    if (hw.nv_toggle) return false;
  }
  if (addr < hw.nv_size) hw.nv[addr] = value;
  ++hw.nv_writes;
  return true;
}

bool nv_ready() { return true; }  // the fake's writes finish at once (busy: nv_write_byte)

void watchdog_kick() { ++hw.watchdog_kicks; }
uint8_t board_id() { return hw.board; }
uint8_t reset_cause() { return hw.reset_cause; }

}  // namespace hal
}  // namespace fivebar
