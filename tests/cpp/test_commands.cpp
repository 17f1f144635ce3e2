// Commands over the framed link: Ack/nak codes, duplicate suppression, the atomic
// trajectory upload, the schema-hash check, bad frames counted, telemetry that never
// blocks, the IMU failing without stalling the tick, and the EEPROM records surviving
// a simulated reset (fw_init again) while the zero reference is lost.
#include <string.h>

#include "fake_hal.h"
#include "fivebar/core.h"
#include "fivebar/firmware.h"

using namespace fivebar;
using fake::hw;

namespace {

const uint8_t ARM = 0x07, ZERO = 0x03, COMMIT = 0x06, DISARM = 0x08;
uint8_t cmd0(uint8_t id) { return fake::command_raw(id, fake::next_seq(), 0, 0).result; }

void identify_ok() {
  proto::Identify id;
  id.host_schema_hash = proto::SCHEMA_HASH;
  fake::command(id, fake::next_seq());
}

void test_identify() {
  fake::reset();
  fw_init();
  fake::Frame extra[8];
  int ne = 0;
  proto::Identify id;
  id.host_schema_hash = proto::SCHEMA_HASH ^ 1u;  // another schema
  proto::Ack a = fake::command(id, 7, extra, &ne);
  CHECK(ne == 1 && extra[0].id == 0x81, "IdentifyReply not sent on a mismatch (%d frames)", ne);
  CHECK_EQ(a.result, 11);  // SCHEMA_MISMATCH
  CHECK_EQ(a.cmd_id, 0x01);
  CHECK_EQ(a.cmd_seq, 7);
  CHECK_EQ(cmd0(ZERO), 13);  // NOT_IDENTIFIED: a mismatched host is refused
  id.host_schema_hash = proto::SCHEMA_HASH;
  a = fake::command(id, 8, extra, &ne);
  CHECK_EQ(a.result, 0);
  proto::IdentifyReply r = proto::IdentifyReply();
  CHECK(ne == 1 && proto::IdentifyReply::decode(extra[0].payload, extra[0].len, r), "IdentifyReply");
  CHECK(r.schema_hash == proto::SCHEMA_HASH, "schema hash 0x%08x", r.schema_hash);
  CHECK_EQ(r.tick_hz, 1000);
  CHECK_EQ(r.max_segments, kMaxSegments);
  CHECK_EQ(r.max_payload, proto::MAX_PAYLOAD);
  CHECK_EQ(r.reset_cause, 1);
  CHECK_EQ(cmd0(ZERO), 0);
}

void test_naks() {
  fake::reset();
  fw_init();
  identify_ok();
  proto::Ack a = fake::command_raw(0x55, fake::next_seq(), 0, 0);
  CHECK(a.result == 10 && a.detail == 0x55, "unknown id: result %u detail %u", a.result, a.detail);
  a = fake::command_raw(0x84, fake::next_seq(), 0, 0);  // a device->host id
  CHECK_EQ(a.result, 10);
  const uint8_t three[3] = {1, 0, 0};
  a = fake::command_raw(0x09, fake::next_seq(), three, 3);  // Start takes 2 bytes
  CHECK(a.result == 5 && a.detail == 2, "bad length: result %u detail %u", a.result, a.detail);
  a = fake::command_raw(0x03, fake::next_seq(), three, 1);  // Zero takes none
  CHECK_EQ(a.result, 5);
  // Configure with a bad field: detail = its schema index (pwm_limit = 5).
  proto::Configure c = fake::test_config();
  c.pwm_limit[1] = 2000;
  a = fake::command(c, fake::next_seq());
  CHECK(a.result == 4 && a.detail == 5, "bad pwm_limit: result %u detail %u", a.result, a.detail);
  c = fake::test_config();
  c.enc_sign[0] = 0;
  a = fake::command(c, fake::next_seq());
  CHECK(a.result == 4 && a.detail == 10, "bad enc_sign: result %u detail %u", a.result, a.detail);
  // The stall thresholds (schema fields 17, 18): stall_travel 1..127, hold_error 1..255.
  const uint8_t bad_travel[3] = {0, 128, 255};
  for (uint8_t v : bad_travel) {
    c = fake::test_config();
    c.stall_travel[1] = v;
    a = fake::command(c, fake::next_seq());
    CHECK(a.result == 4 && a.detail == 17, "stall_travel %u: result %u detail %u", v, a.result, a.detail);
  }
  c = fake::test_config();
  c.hold_error[0] = 0;
  a = fake::command(c, fake::next_seq());
  CHECK(a.result == 4 && a.detail == 18, "hold_error 0: result %u detail %u", a.result, a.detail);
  c = fake::test_config();
  c.stall_travel[0] = 127; c.stall_travel[1] = 1; c.hold_error[0] = 255; c.hold_error[1] = 1;
  a = fake::command(c, fake::next_seq());
  CHECK(a.result == 0, "stall_travel 127/1, hold_error 255/1 refused: result %u detail %u", a.result, a.detail);
  CHECK(g_core.cfg.stall_travel[0] == 127 && g_core.cfg.hold_error[0] == 255 && g_core.cfg.hold_error[1] == 1,
        "Configure's thresholds not taken: %u %u", g_core.cfg.stall_travel[0], g_core.cfg.hold_error[0]);
  // GetStatus: the Status frame comes before the Ack.
  fake::drain(0, 0);
  fake::send_raw(0x0E, 42, 0, 0);
  fake::cycle();
  fake::Frame f[16];
  int n = fake::drain(f, 16);
  int i_status = -1, i_ack = -1;
  for (int i = 0; i < n; ++i) {
    if (f[i].id == 0x83 && i_status < 0) i_status = i;
    if (f[i].id == 0x82 && i_ack < 0) i_ack = i;
  }
  CHECK(i_status >= 0 && i_ack > i_status, "Status (%d) must precede the Ack (%d)", i_status, i_ack);
  CHECK(f[i_status].seq == 42, "Status seq %u", f[i_status].seq);
}

void test_bad_frames() {
  fake::reset();
  fw_init();
  identify_ok();
  const uint16_t bad0 = fake::status().rx_bad_frames;
  // A frame with a corrupted CRC, garbage, a runt and an oversize frame: dropped and counted.
  uint8_t buf[200];
  const uint8_t hb[4] = {1, 2, 3, 4};
  uint16_t n = frame_encode(0x0D, 99, hb, 4, buf, sizeof(buf));
  buf[3] ^= 0x40;
  fake::feed_rx(buf, n);
  const uint8_t garbage[] = {0x13, 0x37, 0xAA, 0x00};
  fake::feed_rx(garbage, sizeof(garbage));
  const uint8_t runt[] = {0x02, 0x05, 0x00};
  fake::feed_rx(runt, sizeof(runt));
  uint8_t big[150];
  memset(big, 0x11, sizeof(big));
  big[149] = 0;
  fake::feed_rx(big, sizeof(big));
  fake::cycle();
  int total = 0;
  fake::Frame f[16];
  int got = fake::drain(f, 16, &total);
  bool acked = false;
  for (int i = 0; i < got; ++i) acked |= (f[i].id == 0x82);
  CHECK(!acked, "a bad frame was acknowledged");
  const uint16_t bad1 = fake::status().rx_bad_frames;
  CHECK(bad1 - bad0 == 4, "rx_bad_frames grew by %u, expected 4", bad1 - bad0);
  // ... and the link carries on.
  CHECK_EQ(cmd0(ZERO), 0);
}

void test_duplicates() {
  fake::reset();
  fw_init();
  identify_ok();
  fake::command(fake::test_config(), fake::next_seq());
  hw.enc[0] = 5;
  fake::run(1);
  proto::Ack a = fake::command_raw(ZERO, 200, 0, 0);
  CHECK_EQ(a.result, 0);
  CHECK_EQ(g_core.pos[0], 0);
  hw.enc[0] = 9;  // the joint moves; a retransmitted Zero must not re-zero
  fake::run(1);
  a = fake::command_raw(ZERO, 200, 0, 0);
  CHECK(a.result == 0 && a.cmd_seq == 200, "duplicate: cached Ack expected");
  fake::run(1);
  CHECK(g_core.pos[0] == 4, "the duplicate Zero was executed again (pos %d)", g_core.pos[0]);
  // A new seq executes.
  a = fake::command_raw(ZERO, 201, 0, 0);
  fake::run(1);
  CHECK_EQ(g_core.pos[0], 0);
  // A cached nak is repeated too.
  const uint8_t bad[1] = {0};
  a = fake::command_raw(0x09, 202, bad, 1);
  CHECK_EQ(a.result, 5);
  a = fake::command_raw(0x09, 202, bad, 1);
  CHECK_EQ(a.result, 5);
}

// The watchdog is fed by Heartbeat alone.  An armed device that is only polled with
// GetStatus (a status poller outliving the host's control loop), sent an unknown id or
// Heartbeats with a broken CRC, trips HEARTBEAT at heartbeat_timeout_ms after Arm; one fed a
// Heartbeat every 50 ms stays ARMED.  kind: 0 GetStatus, 1 unknown id, 2 bad-CRC Heartbeat,
// 3 Heartbeat.  Returns the ticks from Arm to FAULT (or max_ticks).
int ticks_to_fault(int kind, int max_ticks) {
  proto::Configure cfg = fake::test_config();  // heartbeat_timeout_ms = 200
  fake::bring_up(cfg);
  CHECK_EQ(fake::state(), ST_ARMED);
  int t = 0;
  for (; t < max_ticks && fake::state() == ST_ARMED; ++t) {
    if (t % 50 != 0) {
      fake::run(1);
      continue;
    }
    if (kind == 0) {
      fake::status();  // one tick
    } else if (kind == 1) {
      proto::Ack a = fake::command_raw(0x55, fake::next_seq(), 0, 0);
      CHECK_EQ(a.result, E_UNKNOWN_MESSAGE);
    } else if (kind == 2) {
      uint8_t buf[32];
      const uint8_t hb[4] = {1, 2, 3, 4};
      const uint16_t n = frame_encode(0x0D, fake::next_seq(), hb, 4, buf, sizeof(buf));
      buf[3] ^= 0x40;  // a payload byte: the CRC no longer matches
      fake::feed_rx(buf, n);
      fake::cycle();
    } else {
      proto::Heartbeat h;
      h.host_time_ms = static_cast<uint32_t>(t);
      proto::Ack a = fake::command(h, fake::next_seq());
      CHECK_EQ(a.result, E_OK);
    }
  }
  return t;
}

void test_heartbeat_only_feeds_the_watchdog() {
  const char* what[3] = {"GetStatus every 50 ms", "an unknown id every 50 ms", "a bad-CRC Heartbeat every 50 ms"};
  for (int kind = 0; kind < 3; ++kind) {
    const int t = ticks_to_fault(kind, 2000);
    // Arm's tick starts the 200-tick countdown; the trip lands in the tick it reaches 0
    // (the same 195..205 window as test_supervisor's silent host).
    CHECK(t >= 195 && t <= 205, "%s: HEARTBEAT after %d ticks (timeout 200)", what[kind], t);
    CHECK(fake::state() == ST_FAULT && fake::faults() == F_HEARTBEAT, "%s: state %u faults 0x%x",
          what[kind], fake::state(), fake::faults());
    CHECK(hw.pwm[0] == 0 && hw.pwm[1] == 0 && !hw.enabled, "%s: motors on after HEARTBEAT", what[kind]);
  }
  const int t = ticks_to_fault(3, 2000);
  CHECK(t == 2000 && fake::state() == ST_ARMED, "Heartbeat every 50 ms: state %u after %d ticks",
        fake::state(), t);
  CHECK(hw.enabled, "Heartbeat every 50 ms: motors off");
}

// A Heartbeat between a command and its retransmission: the retransmission is still a
// duplicate (the Heartbeat's Ack is not cached), so it is not executed twice.
void test_heartbeat_between_retransmissions() {
  fake::reset();
  fw_init();
  identify_ok();
  fake::command(fake::test_config(), fake::next_seq());
  hw.enc[0] = 5;
  fake::run(1);
  proto::Ack a = fake::command_raw(ZERO, 150, 0, 0);
  CHECK_EQ(a.result, 0);
  CHECK_EQ(g_core.pos[0], 0);
  proto::Heartbeat h;
  h.host_time_ms = 7;
  a = fake::command(h, 151);
  CHECK(a.result == 0 && a.cmd_id == 0x0D && a.cmd_seq == 151, "Heartbeat Ack %u/%u/%u", a.cmd_id, a.cmd_seq, a.result);
  a = fake::command(h, 151);  // a repeated Heartbeat is answered afresh (idempotent)
  CHECK(a.result == 0 && a.cmd_seq == 151, "repeated Heartbeat Ack %u/%u", a.cmd_seq, a.result);
  hw.enc[0] = 9;  // the joint moves; the retransmitted Zero must not re-zero
  fake::run(1);
  a = fake::command_raw(ZERO, 150, 0, 0);
  CHECK(a.result == 0 && a.cmd_id == ZERO && a.cmd_seq == 150, "duplicate Zero: Ack %u/%u", a.cmd_id, a.cmd_seq);
  fake::run(1);
  CHECK(g_core.pos[0] == 4, "the Zero retransmitted after a Heartbeat was executed again (pos %d)", g_core.pos[0]);
}

void drain_store() {
  for (int k = 0; k < 5000 && g_core.store.busy(); ++k) fw_poll();
  CHECK(!g_core.store.busy(), "EEPROM writer never finished");
}

void test_atomic_upload() {
  fake::reset();
  fw_init();
  identify_ok();
  fake::command(fake::test_config(), fake::next_seq());
  uint8_t a_blob[2 * 74], b_blob[2 * 74];
  const uint16_t la = fake::make_blob(a_blob, 0, 0, 500);
  const uint16_t lb = fake::make_blob(b_blob, 300, -300, 400, 1 << 20, 400);
  CHECK_EQ(cmd0(COMMIT), 1);  // BAD_STATE: no upload begun
  CHECK_EQ(fake::upload(a_blob, la), 0);
  CHECK(g_core.traj.valid() && memcmp(g_core.traj.active(), a_blob, la) == 0, "A not active");
#if defined(FIVEBAR_SINGLE_TRAJ_BUFFER)
  // One buffer: no new upload until the EEPROM holds A (its only other copy).
  proto::TrajBegin busy;
  busy.n_segments = 1;
  busy.total_bytes = 74;
  busy.crc16 = 0;
  CHECK_EQ(fake::command(busy, fake::next_seq()).result, 12);  // BUSY
#endif
  drain_store();
  // Bad CRC: refused, A stays active.
  CHECK_EQ(fake::upload(b_blob, lb, 0x1234), 6);
  CHECK(memcmp(g_core.traj.active(), a_blob, la) == 0 && g_core.traj.n_segments() == 1, "A lost after a bad CRC");
  // Short upload: refused, A stays active.
  CHECK_EQ(fake::upload(b_blob, lb, 0, 48), 5);
  CHECK(memcmp(g_core.traj.active(), a_blob, la) == 0, "A lost after a short upload");
  // A's start is still the one checked by Arm: at 0, zeroed at 0 -> OK.
  CHECK_EQ(cmd0(ZERO), 0);
  CHECK_EQ(cmd0(ARM), 0);
#if defined(FIVEBAR_SINGLE_TRAJ_BUFFER)
  CHECK_EQ(fake::command(busy, fake::next_seq()).result, 1);  // BAD_STATE: motors on
#endif
  CHECK_EQ(fake::command_raw(0x08, fake::next_seq(), 0, 0).result, 0);  // Disarm
  // An abandoned upload (no commit): Arm still finds A.
  proto::TrajBegin half;
  half.n_segments = 2;
  half.total_bytes = lb;
  half.crc16 = crc16_ccitt(b_blob, lb);
  CHECK_EQ(fake::command(half, fake::next_seq()).result, 0);
  CHECK_EQ(cmd0(ARM), 0);
  CHECK(memcmp(g_core.traj.active(), a_blob, la) == 0, "A lost after an abandoned upload");
  CHECK_EQ(fake::command_raw(0x08, fake::next_seq(), 0, 0).result, 0);  // Disarm
  // Capacity and ordering errors.
  proto::TrajBegin b;
  b.n_segments = kMaxSegments + 1;
  b.total_bytes = static_cast<uint16_t>(b.n_segments * 74);
  b.crc16 = 0;
  proto::Ack k = fake::command(b, fake::next_seq());
  CHECK(k.result == 7 && k.detail == kMaxSegments, "TOO_LARGE: result %u detail %u", k.result, k.detail);
  b.n_segments = 2;
  b.total_bytes = 100;  // not 2 * 74
  CHECK_EQ(fake::command(b, fake::next_seq()).result, 4);
  b.total_bytes = lb;
  b.crc16 = crc16_ccitt(b_blob, lb);
  CHECK_EQ(fake::command(b, fake::next_seq()).result, 0);
  proto::TrajChunk ch;
  ch.offset = 48;  // out of order
  ch.data_len = 10;
  memcpy(ch.data, b_blob + 48, 10);
  CHECK_EQ(fake::command(ch, fake::next_seq()).result, 4);
  ch.offset = 140;  // past the end
  ch.data_len = 20;
  CHECK_EQ(fake::command(ch, fake::next_seq()).result, 7);
  // A complete good upload replaces A.
  CHECK_EQ(fake::upload(b_blob, lb), 0);
  CHECK(memcmp(g_core.traj.active(), b_blob, lb) == 0 && g_core.traj.n_segments() == 2, "B not active");
  CHECK_EQ(cmd0(ARM), 8);  // NOT_AT_START: B starts at (300, -300)
}

// The records of the TelemetryBatch frames in f[0..n): each tick's position rebuilt from the
// header and the deltas, in order.  Returns the number of records; ticks[k] / pos0[k] get them.
int batch_ticks(const fake::Frame* f, int n, uint32_t* ticks, int32_t* pos0, int max) {
  int k = 0;
  for (int i = 0; i < n; ++i) {
    if (f[i].id != static_cast<uint8_t>(proto::MsgId::TelemetryBatch)) continue;
    proto::TelemetryBatch b = proto::TelemetryBatch();
    if (!proto::TelemetryBatch::decode(f[i].payload, f[i].len, b)) return -1;
    if (b.records_len % 8) return -1;
    int32_t p = b.pos[0];
    for (uint8_t r = 0; r < b.records_len / 8 && k < max; ++r, ++k) {
      p += static_cast<int8_t>(b.records[8 * r]);
      ticks[k] = b.tick + r;
      pos0[k] = p;
    }
  }
  return k;
}

// 12-bit two's complement field i (0..3) of a batch record (pwm0, pwm1, current0, current1).
int16_t field12(const uint8_t* rec, int i) {
  const uint8_t* q = rec + 2 + 3 * (i / 2);
  uint32_t w = static_cast<uint32_t>(q[0]) | static_cast<uint32_t>(q[1]) << 8 | static_cast<uint32_t>(q[2]) << 16;
  uint32_t v = (i % 2 ? w >> 12 : w) & 0xFFF;
  return static_cast<int16_t>(v >= 0x800 ? static_cast<int32_t>(v) - 0x1000 : static_cast<int32_t>(v));
}

void test_telemetry() {
  fake::bring_up(fake::test_config());
  fake::drain(0, 0);
  fake::run(40);
  fake::Frame f[64];
  int n = fake::drain(f, 64);
  uint32_t ticks[256];
  int32_t pos0[256];
  int k = batch_ticks(f, n, ticks, pos0, 256);
  bool consecutive = k > 0;
  for (int i = 1; i < k; ++i)
    if (ticks[i] != ticks[i - 1] + 1) consecutive = false;
  int per_tick = 0;
  for (int i = 0; i < n; ++i)
    if (f[i].id == 0x84) ++per_tick;
  // 40 ticks in batches of 8 (the one being filled is not sent yet), no per-tick frames
  CHECK(k >= 32 && k <= 40 && consecutive && per_tick == 0, "%d batch records (consecutive %d), %d Telemetry frames",
        k, consecutive, per_tick);
  // A full TX buffer: the batches wait in their ring (kBatchRing of them), later records are
  // dropped and counted; the tick goes on.  Every tick of the stretch is delivered or
  // counted, none is lost silently.
  const uint16_t dropped0 = fake::status().tx_dropped;
  fake::drain(0, 0);
  hw.tx_cap = 20;  // less than one frame
  hw.tx_len = 0;
  const uint32_t t0 = g_core.tick;
  fake::run(100);
  CHECK_EQ(g_core.tick - t0, 100u);
  hw.tx_cap = sizeof(hw.tx);
  fw_poll();  // the main loop finds room again
  n = fake::drain(f, 64);
  k = batch_ticks(f, n, ticks, pos0, 256);
  consecutive = true;
  for (int i = 1; i < k; ++i)
    if (ticks[i] != ticks[i - 1] + 1) consecutive = false;
  const uint16_t dropped1 = fake::status().tx_dropped;
  const uint32_t open = g_core.batch_open ? g_core.batches.head().n : 0;  // records not framed yet
  CHECK(k == kBatchRing * proto::BATCH_TICKS && consecutive && ticks[0] <= t0 + 1,
        "after the stall: %d records, from tick %u, consecutive %d", k, k ? ticks[0] : 0, consecutive);
  CHECK(g_core.tick - ticks[0] + 1 == static_cast<uint32_t>(k) + (dropped1 - dropped0) + open,
        "ticks %u..%u: %d delivered + %u counted + %u open", ticks[0], g_core.tick, k, dropped1 - dropped0, open);
}

// The records carry what the tick computed: positions by delta, the duty and the current.
void test_batch_records() {
  fake::bring_up(fake::test_config(), false);  // DISARMED: the motion is no fault
  fake::drain(0, 0);
  // Joint 0 turns by 5 counts a tick: each record's delta is 5, and pos rebuilds the count.
  for (int t = 0; t < 24; ++t) {
    hw.enc[0] += 5;
    fake::run(1);
  }
  fake::Frame f[16];
  const int n = fake::drain(f, 16);
  uint32_t ticks[64];
  int32_t pos0[64];
  const int k = batch_ticks(f, n, ticks, pos0, 64);
  CHECK(k >= 16, "%d records", k);
  bool steps = true;
  for (int i = 1; i < k; ++i)
    if (pos0[i] - pos0[i - 1] != 5) steps = false;
  CHECK(steps, "positions do not step by 5 counts");
  CHECK(pos0[k - 1] == g_core.pos[0] - 5 * static_cast<int32_t>(g_core.tick - ticks[k - 1]),
        "last record's position %d, core %d", pos0[k - 1], g_core.pos[0]);
  // ARMED, 3 counts off the setpoint: the duty of the last record is what the tick wrote.
  CHECK_EQ(cmd0(ZERO), 0);
  CHECK_EQ(cmd0(ARM), 0);
  hw.enc[0] += 3;
  fake::drain(0, 0);
  for (int t = 0; t < 20; ++t) fake::run(1);
  const fake::Frame* last = 0;
  const int m = fake::drain(f, 16);
  for (int i = 0; i < m; ++i)
    if (f[i].id == static_cast<uint8_t>(proto::MsgId::TelemetryBatch)) last = &f[i];
  CHECK(last != 0, "no batch");
  if (!last) return;
  const uint8_t nrec = static_cast<uint8_t>((last->len - 30) / 8);
  const uint8_t* rec = last->payload + 30 + 8 * (nrec - 1);
  CHECK(field12(rec, 0) == g_core.duty[0] && g_core.duty[0] != 0, "duty0 %d, core %d", field12(rec, 0),
        g_core.duty[0]);
  CHECK(field12(rec, 2) == (g_core.power.current_ma(0) >> 2), "current0 %d (x4 mA), core %d mA", field12(rec, 2),
        g_core.power.current_ma(0));
  CHECK_EQ(last->payload[4], 1);  // ARMED in every record
}

// A state change mid-batch closes it early; the tick's record is carried into the next batch
// (with one buffer, as on the Uno, through the spare slot): every tick arrives, none is lost.
void test_batch_state_change() {
  fake::bring_up(fake::test_config());  // ARMED
  fake::run(3);
  fake::drain(0, 0);
  const uint16_t dropped0 = fake::status().tx_dropped;
  fake::drain(0, 0);
  fake::run(3);  // mid-batch
  const uint32_t before = g_core.tick;
  CHECK_EQ(fake::command(proto::EStop(), fake::next_seq()).result, 0);  // -> FAULT in the next tick
  fake::run(30);
  fake::Frame f[32];
  const int n = fake::drain(f, 32);
  uint32_t ticks[256];
  int32_t pos0[256];
  const int k = batch_ticks(f, n, ticks, pos0, 256);
  bool consecutive = k > 10;
  for (int i = 1; i < k; ++i)
    if (ticks[i] != ticks[i - 1] + 1) consecutive = false;
  // the states per record: ARMED up to the EStop's tick, FAULT from it on
  uint32_t first_fault = 0;
  for (int i = 0; i < n; ++i) {
    proto::TelemetryBatch b = proto::TelemetryBatch();
    if (f[i].id != static_cast<uint8_t>(proto::MsgId::TelemetryBatch) ||
        !proto::TelemetryBatch::decode(f[i].payload, f[i].len, b))
      continue;
    if (b.state == static_cast<uint8_t>(proto::State::FAULT) && !first_fault) first_fault = b.tick;
  }
  CHECK(consecutive, "%d records, not consecutive across the state change", k);
  CHECK(first_fault > before && first_fault <= before + 2, "first FAULT batch at tick %u, EStop after %u", first_fault,
        before);
  CHECK_EQ(fake::status().tx_dropped, dropped0);
}

// The debug stream: the full Telemetry every tick, next to the batches, only at 1 Mbaud.
void test_debug_telemetry() {
  fake::bring_up(fake::test_config());
  proto::LinkConfigure lc;
  lc.baud = 1000000;
  lc.debug = 1;
  CHECK_EQ(fake::command(lc, fake::next_seq()).result, 1);  // BAD_STATE: the motors are on (ARMED)
  CHECK_EQ(cmd0(DISARM), 0);
  lc.baud = 0;
  CHECK_EQ(fake::command(lc, fake::next_seq()).result, 4);  // BAD_ARGUMENT: 250 kbaud is too slow
  lc.baud = 1000000;
  CHECK_EQ(fake::command(lc, fake::next_seq()).result, 0);
  fw_poll();
  CHECK(hw.baud == 1000000 && g_core.baud_code == 2, "baud %u", hw.baud);
  fake::drain(0, 0);
  fake::run(10);
  fake::Frame f[64];
  int n = fake::drain(f, 64);
  int tele = 0;
  uint32_t last = 0;
  bool consecutive = true;
  for (int i = 0; i < n; ++i) {
    if (f[i].id != 0x84) continue;
    proto::Telemetry t = proto::Telemetry();
    proto::Telemetry::decode(f[i].payload, f[i].len, t);
    if (tele && t.tick != last + 1) consecutive = false;
    last = t.tick;
    ++tele;
  }
  CHECK(tele == 10 && consecutive, "%d telemetry frames for 10 ticks", tele);
  lc.baud = 250000;
  CHECK_EQ(fake::command(lc, fake::next_seq()).result, 4);  // debug needs 1 Mbaud
  lc.debug = 0;
  lc.baud = 115200;
  CHECK_EQ(fake::command(lc, fake::next_seq()).result, 4);  // not a supported rate
  lc.baud = 250000;
  CHECK_EQ(fake::command(lc, fake::next_seq()).result, 0);
  fw_poll();
  CHECK_EQ(hw.baud, 250000u);
}

// The baud is stored: a reset comes back at the rate last set, and Identify reports it.
void test_baud_eeprom() {
  fake::reset();
  fw_init();
  CHECK_EQ(hw.baud, 250000u);  // the protocol default
  identify_ok();
  proto::LinkConfigure lc;
  lc.baud = 500000;
  lc.debug = 0;
  CHECK_EQ(fake::command(lc, fake::next_seq()).result, 0);
  for (int k = 0; k < 200; ++k) fw_poll();
  CHECK_EQ(hw.baud, 500000u);
  fake::reset(true);
  hw.baud = 0;
  fw_init();
  CHECK_EQ(hw.baud, 500000u);
  fake::Frame extra[4];
  int ne = 0;
  proto::Identify id;
  id.host_schema_hash = proto::SCHEMA_HASH;
  fake::command(id, fake::next_seq(), extra, &ne);
  proto::IdentifyReply r = proto::IdentifyReply();
  CHECK(ne == 1 && proto::IdentifyReply::decode(extra[0].payload, extra[0].len, r) && r.baud == 500000,
        "IdentifyReply.baud %u", r.baud);
  // A corrupted link record: the default again.
  fake::reset(true);
  hw.nv[hw.nv_size - 3] ^= 0x10;
  fw_init();
  CHECK_EQ(hw.baud, 250000u);
}

// TrajRead returns the active blob, its identity and the run's first tick.
void test_traj_read() {
  fake::reset();
  fake::init_calibrated();
  identify_ok();
  proto::TrajRead rd;
  rd.offset = 0;
  CHECK_EQ(fake::command(rd, fake::next_seq()).result, 3);  // NO_TRAJECTORY
  proto::Configure cfg = fake::test_config();
  cfg.heartbeat_timeout_ms = 60000;  // no Heartbeat in this test
  fake::command(cfg, fake::next_seq());
  CHECK_EQ(cmd0(ZERO), 0);
  uint8_t blob[2 * 74];
  const uint16_t len = fake::make_blob(blob, 0, 0, 100, 0, 100);
  CHECK_EQ(fake::upload(blob, len), 0);
  CHECK_EQ(cmd0(ARM), 0);
  proto::Start st;
  st.cycles = 3;
  CHECK_EQ(fake::command(st, fake::next_seq()).result, 0);
  const uint32_t started = g_core.tick;  // the Start ran in the last tick: its first
  fake::run(230);  // into the second cycle (two segments of 100 ticks), past a segment boundary
  CHECK(g_core.player.cycle() == 1 && g_core.player.segment() == 0, "cycle %u segment %u", g_core.player.cycle(),
        g_core.player.segment());
  uint8_t back[2 * 74];
  uint16_t got = 0;
  bool ok = true;
  while (got < len && ok) {
    rd.offset = got;
    fake::Frame extra[4];
    int ne = 0;
    const proto::Ack a = fake::command(rd, fake::next_seq(), extra, &ne);
    proto::TrajData d = proto::TrajData();
    ok = a.result == 0 && ne == 1 && proto::TrajData::decode(extra[0].payload, extra[0].len, d) &&
         d.offset == got && d.total_bytes == len && d.n_segments == 2 && d.crc16 == crc16_ccitt(blob, len) &&
         d.run_tick == started && d.run_cycles == 3 && d.data_len > 0;
    if (ok) {
      memcpy(back + got, d.data, d.data_len);
      got = static_cast<uint16_t>(got + d.data_len);
    }
  }
  CHECK(ok && got == len && memcmp(back, blob, len) == 0, "read back %u of %u bytes", got, len);
  CHECK(started != 0, "run_tick not set");
  rd.offset = static_cast<uint16_t>(len + 1);
  CHECK_EQ(fake::command(rd, fake::next_seq()).result, 4);  // BAD_ARGUMENT
}

void test_imu() {
  fake::reset();
  fw_init();
  fake::run(10);
  CHECK(hw.n_imu_writes >= 5 && hw.imu_writes[0][0] == 0x6B && hw.imu_writes[0][1] == 0x00,
        "wake-up write PWR_MGMT_1 = 0 missing");
  CHECK(g_core.imu.ok(), "IMU not up");
  CHECK_EQ(g_core.imu.accel[2], 16384);   // 0x40 0x00: +1 g
  CHECK_EQ(g_core.imu.gyro[0], 131);      // 0x00 0x83
  CHECK_EQ(g_core.imu.gyro[2], -131);     // 0xFF 0x7D
  // once up, one burst every BATCH_TICKS ticks: the sample is at most that old
  CHECK(static_cast<uint16_t>(static_cast<uint16_t>(g_core.tick) - g_core.imu.sample_tick) < proto::BATCH_TICKS,
        "sample of tick %u at tick %u", g_core.imu.sample_tick, g_core.tick);
  const uint32_t bursts0 = hw.i2c_starts;
  fake::run(8 * 10);
  CHECK(hw.i2c_starts - bursts0 == 10, "%u bursts in 80 ticks", hw.i2c_starts - bursts0);
  CHECK(fake::status().flags & proto::FlagsBit::IMU_OK, "IMU_OK flag");
  // NACK: flagged and counted (at the next burst), the tick keeps its pace.
  hw.i2c_mode = fake::I2C_NACK;
  const uint32_t t0 = g_core.tick;
  fake::run(proto::BATCH_TICKS + 2);
  CHECK_EQ(g_core.tick - t0, proto::BATCH_TICKS + 2u);
  CHECK(!g_core.imu.ok() && g_core.imu.errors >= 1, "IMU failure not flagged");
  CHECK(!(fake::status().flags & proto::FlagsBit::IMU_OK), "IMU_OK still set");
  const uint32_t recovers0 = hw.i2c_recovers;
  fake::run(300);  // the retry period: recover + re-init at a slow rate
  CHECK(hw.i2c_recovers > recovers0, "no bus recovery attempted");
  CHECK(hw.i2c_recovers - recovers0 <= 2, "recovery retried too fast (%u in 300 ticks)", hw.i2c_recovers - recovers0);
  hw.i2c_mode = fake::I2C_OK;
  fake::run(300);
  CHECK(g_core.imu.ok(), "IMU did not come back");
  // A stuck bus (transfer never finishes): a timeout, not a stall.
  hw.i2c_mode = fake::I2C_STUCK;
  const uint16_t e0 = g_core.imu.errors;
  const uint32_t t1 = g_core.tick;
  fake::run(10);
  CHECK_EQ(g_core.tick - t1, 10u);
  CHECK(g_core.imu.errors > e0 && !g_core.imu.ok(), "stuck bus not detected");
  hw.i2c_mode = fake::I2C_OK;
  fake::run(300);
  CHECK(g_core.imu.ok(), "IMU did not recover from a stuck bus");
  // The IMU never trips a motor fault.
  CHECK_EQ(fake::faults(), 0u);
}

void test_eeprom() {
  proto::Configure cfg = fake::test_config();
  cfg.kp[0] = 1234;
  cfg.ferr_limit[1] = 77;
  fake::reset();
  hw.nv_busy_alternate = true;  // every other write reports "busy": the writer retries
  fw_init();
  CHECK(!g_core.traj.valid() && g_core.restored == 0, "records in an erased EEPROM");
  identify_ok();
  proto::Status s0 = fake::status();
  CHECK(s0.traj_valid == 0 && s0.traj_crc16 == 0 && s0.traj_segments == 0,
        "no trajectory: traj_crc16 0x%04x segments %u", s0.traj_crc16, s0.traj_segments);
  fake::command(cfg, fake::next_seq());
  uint8_t blob[2 * 74];
  const uint16_t len = fake::make_blob(blob, 3, 4, 700, 1 << 21, 300);
  CHECK_EQ(fake::upload(blob, len), 0);
  // Status names the active trajectory: the CRC-16 the upload's TrajBegin carried.
  const uint16_t blob_crc = crc16_ccitt(blob, len);
  s0 = fake::status();
  CHECK(s0.traj_crc16 == blob_crc && s0.traj_segments == 2, "after upload: traj_crc16 0x%04x (blob 0x%04x) segments %u",
        s0.traj_crc16, blob_crc, s0.traj_segments);
  // A failed upload (bad CRC) leaves the previous trajectory, and its identity, in place
  // (single buffer: restored from the EEPROM record, so that is written first).
  drain_store();
  uint8_t other[74];
  const uint16_t len_o = fake::make_blob(other, 1, 1, 50);
  CHECK_EQ(fake::upload(other, len_o, 0x0101), 6);  // BAD_CRC
  s0 = fake::status();
  CHECK(s0.traj_crc16 == blob_crc && s0.traj_segments == 2, "after a failed upload: 0x%04x, %u", s0.traj_crc16,
        s0.traj_segments);
  CHECK_EQ(cmd0(ZERO), 0);
  drain_store();
  const uint32_t writes = hw.nv_writes;
  // Reset: configuration and trajectory restored, the zero reference lost.
  fake::reset(true);
  fw_init();
  CHECK(g_core.restored == 3, "restored mask %u", g_core.restored);
  CHECK(g_core.traj.valid() && g_core.traj.n_segments() == 2 && memcmp(g_core.traj.active(), blob, len) == 0,
        "trajectory not restored");
  CHECK(g_core.cfg.kp[0] == 1234 && g_core.cfg.ferr_limit[1] == 77, "config not restored");
  identify_ok();
  proto::Status s = fake::status();
  CHECK(s.traj_valid == 1 && s.zeroed == 0, "status after reset: traj_valid %u zeroed %u", s.traj_valid, s.zeroed);
  CHECK(s.traj_crc16 == blob_crc && s.traj_segments == 2, "restored from EEPROM: traj_crc16 0x%04x (blob 0x%04x) segments %u",
        s.traj_crc16, blob_crc, s.traj_segments);
  CHECK(s.flags & proto::FlagsBit::CONFIGURED, "CONFIGURED flag after restore");
  CHECK_EQ(cmd0(ARM), 2);  // NOT_ZEROED
  // Writing the same record again changes only the magic byte (invalidated, then
  // validated again): unchanged bytes are not rewritten (EEPROM wear).
  CHECK(writes > 80 + 150, "only %u EEPROM writes for both records", writes);
  fake::command(cfg, fake::next_seq());
  drain_store();
  CHECK(hw.nv_writes == 2, "%u bytes rewritten for an unchanged record", hw.nv_writes);
  // A corrupted byte: bad CRC = no record.
  fake::reset(true);
  hw.nv[kTrajAddr + 20] ^= 0x01;
  fw_init();
  CHECK(!g_core.traj.valid() && (g_core.restored & 2) == 0, "corrupted trajectory record accepted");
  CHECK(g_core.restored & 1, "the config record should survive");
  // A reset in the middle of writing a record: no record, never a wrong one.
  fake::reset(true);
  fw_init();
  identify_ok();
  uint8_t blob2[2 * 74];
  const uint16_t len2 = fake::make_blob(blob2, 8, 9, 100, -(1 << 21), 200);
  CHECK_EQ(fake::upload(blob2, len2), 0);
  for (int k = 0; k < 40; ++k) fw_poll();  // part of the record only
  fake::reset(true);
  fw_init();
  CHECK(!g_core.traj.valid(), "a half-written record was accepted");
}

}  // namespace

int main() {
  test_identify();
  test_batch_records();
  test_batch_state_change();
  test_debug_telemetry();
  test_baud_eeprom();
  test_traj_read();
  test_naks();
  test_bad_frames();
  test_duplicates();
  test_heartbeat_only_feeds_the_watchdog();
  test_heartbeat_between_retransmissions();
  test_atomic_upload();
  test_telemetry();
  test_imu();
  test_eeprom();
  printf("%d checks, %d failures\n", g_checks, g_fail);
  return g_fail;
}
