// The link side of fw_poll(): decode command frames, dispatch them, answer every
// command with an Ack (after any data reply), suppress duplicates, then send the
// events and the telemetry snapshots.  Nothing here ever blocks: a reply waits
// for room in the TX buffer (telemetry is dropped meanwhile, and counted).
#include <string.h>

#include "fivebar/core.h"
#include "fivebar/fixed.h"
#include "fivebar/hal.h"

#if defined(__AVR__)
#include <avr/pgmspace.h>
#endif

namespace fivebar {

// codes.h and protocol_gen.h are both generated from the schema; these checks catch a
// generator that maps a name to the wrong value (and the hand-written sizes below).
static_assert(ST_FAULT == static_cast<uint8_t>(proto::State::FAULT), "State drifted from the schema");
static_assert(E_NOT_IDENTIFIED == static_cast<uint8_t>(proto::ErrorCode::NOT_IDENTIFIED), "ErrorCode drifted");
static_assert(E_NOT_AT_START == static_cast<uint8_t>(proto::ErrorCode::NOT_AT_START), "ErrorCode drifted");
static_assert(E_BUSY == static_cast<uint8_t>(proto::ErrorCode::BUSY), "ErrorCode drifted");
static_assert(F_ESTOP == proto::FaultBit::ESTOP && F_POWER_ON == proto::FaultBit::POWER_ON &&
              F_ENCODER == proto::FaultBit::ENCODER && F_TICK_OVERRUN == proto::FaultBit::TICK_OVERRUN,
              "Fault bits drifted from the schema");
static_assert(FL_CONFIGURED == proto::FlagsBit::CONFIGURED && FL_HOST_ALIVE == proto::FlagsBit::HOST_ALIVE &&
              FL_PWM_SAT1 == proto::FlagsBit::PWM_SAT1, "Flags drifted from the schema");
static_assert(EV_CONFIGURED == static_cast<uint8_t>(proto::EventKind::CONFIGURED), "EventKind drifted");
static_assert(RC_WATCHDOG == static_cast<uint8_t>(proto::ResetCause::WATCHDOG), "ResetCause drifted");
static_assert(kSegmentBytes == proto::Segment::SIZE, "Segment size drifted from the schema");
static_assert(kConfigBytes == proto::Configure::SIZE, "Configure size drifted from the schema");

namespace {

// Wire bytes of a frame with an n-byte payload: COBS adds 1 (n + 4 < 254), plus 0x00.
constexpr uint16_t wire_len(uint16_t payload) { return static_cast<uint16_t>(payload + 4 + 2); }

// Frames one payload and queues it whole, or not at all.  One copy of the code for
// every message type (flash is tight on the Uno).
// Straight into the TX buffer when the HAL has a contiguous stretch for it (no copy).
FIVEBAR_NOINLINE bool send_payload(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len) {
  const uint16_t most = wire_len(len);
  uint8_t* const direct = hal::serial_reserve(most);
  if (direct) {
    const uint16_t n = frame_encode(id, seq, payload, len, direct, most);
    if (n != 0) {
      hal::serial_commit(n);
      return true;
    }
  }
  uint8_t buf[proto::MAX_WIRE];
  const uint16_t n = frame_encode(id, seq, payload, len, buf, sizeof(buf));
  if (n == 0 || hal::serial_tx_free() < n) return false;
  return hal::serial_write(buf, n) == n;
}

template <class T>
bool send(const T& msg, uint8_t seq) {
  static_assert(!T::VARIABLE, "fixed-size messages only");
#if FIVEBAR_PROTO_RAW_LAYOUT
  // The struct is the payload (static_asserted in protocol_gen.h): no encode copy.
  return send_payload(static_cast<uint8_t>(T::ID), seq, reinterpret_cast<const uint8_t*>(&msg), T::SIZE);
#else
  uint8_t payload[T::SIZE];
  msg.encode(payload);
  return send_payload(static_cast<uint8_t>(T::ID), seq, payload, T::SIZE);
#endif
}

bool send_ack(uint8_t id, uint8_t seq, uint8_t result, uint16_t detail) {
  proto::Ack a;
  a.cmd_id = id;
  a.cmd_seq = seq;
  a.result = result;
  a.detail = detail;
  return send(a, seq);
}

// Sends the Ack of a finished command and caches it for duplicate suppression.
bool finish(Core& c, uint8_t id, uint8_t seq, uint8_t result, uint16_t detail) {
  c.have_cache = true;
  c.cache_id = id;
  c.cache_seq = seq;
  c.cache_result = result;
  c.cache_detail = detail;
  return send_ack(id, seq, result, detail);
}

// Payload length range of each command, indexed by id - 1 (one small table instead of two
// switches; its max is also the BAD_LENGTH detail).
struct LenRange { uint8_t min, max; };
template <class T> constexpr LenRange len_of() { return LenRange{static_cast<uint8_t>(T::MIN_SIZE), static_cast<uint8_t>(T::SIZE)}; }
#define FIVEBAR_CMD(T, n) static_assert(static_cast<uint8_t>(proto::T::ID) == (n), #T " id")
FIVEBAR_CMD(Identify, 1); FIVEBAR_CMD(Configure, 2); FIVEBAR_CMD(Zero, 3); FIVEBAR_CMD(TrajBegin, 4);
FIVEBAR_CMD(TrajChunk, 5); FIVEBAR_CMD(TrajCommit, 6); FIVEBAR_CMD(Arm, 7); FIVEBAR_CMD(Disarm, 8);
FIVEBAR_CMD(Start, 9); FIVEBAR_CMD(Stop, 10); FIVEBAR_CMD(EStop, 11); FIVEBAR_CMD(ClearFault, 12);
FIVEBAR_CMD(Heartbeat, 13); FIVEBAR_CMD(GetStatus, 14); FIVEBAR_CMD(Home, 15);
#undef FIVEBAR_CMD
#if defined(__AVR__)
#define FIVEBAR_LEN_TABLE PROGMEM
#else
#define FIVEBAR_LEN_TABLE
#endif
// The link's commands (LinkConfigure, TrajRead) have ids of their own (0x20, 0x21): the table
// holds them after the 0x01..0x0F block.
constexpr uint8_t kLinkConfigureId = static_cast<uint8_t>(proto::MsgId::LinkConfigure);
constexpr uint8_t kTrajReadId = static_cast<uint8_t>(proto::MsgId::TrajRead);
static_assert(kTrajReadId == kLinkConfigureId + 1, "LinkConfigure and TrajRead are consecutive");
constexpr uint8_t kLastCoreCmd = 0x0F;
constexpr LenRange kCmdLen[kLastCoreCmd + 2] FIVEBAR_LEN_TABLE = {
    len_of<proto::Identify>(), len_of<proto::Configure>(), len_of<proto::Zero>(), len_of<proto::TrajBegin>(),
    len_of<proto::TrajChunk>(), len_of<proto::TrajCommit>(), len_of<proto::Arm>(), len_of<proto::Disarm>(),
    len_of<proto::Start>(), len_of<proto::Stop>(), len_of<proto::EStop>(), len_of<proto::ClearFault>(),
    len_of<proto::Heartbeat>(), len_of<proto::GetStatus>(), len_of<proto::Home>(),
    len_of<proto::LinkConfigure>(), len_of<proto::TrajRead>()};
bool is_command(uint8_t id) { return (id >= 0x01 && id <= kLastCoreCmd) || id == kLinkConfigureId || id == kTrajReadId; }
// Index into kCmdLen of a command id (is_command(id) holds).
uint8_t cmd_index(uint8_t id) { return id <= kLastCoreCmd ? id - 1 : id - kLinkConfigureId + kLastCoreCmd; }

// Wire bytes of a full TelemetryBatch frame.
constexpr uint16_t kBatchWire = wire_len(proto::TelemetryBatch::SIZE);

// Whether a reply (or a debug frame) of `need` wire bytes may go into the TX ring now: a
// finished batch that waits for room goes first; with one batch buffer (the Uno), so does one
// at most three ticks from closing, so a reply queued earlier has drained by then.
bool room_for(const Core& c, uint16_t need) {
  uint16_t reserve = 0;
  if (!c.batches.empty()) reserve = kBatchWire;
  else if (kBatchRing == 1 && c.batch_open && c.batches.head().n + 3 >= proto::BATCH_TICKS) reserve = kBatchWire;
  return hal::serial_tx_free() >= need + reserve;
}

// The latest IMU sample into a batch's imu_tick, accel, gyro (wire order), copied again if
// a tick ran meanwhile (the tick writes the sample).
void fill_imu(const Core& c, uint8_t* p) {
  uint32_t t0;
  do {
    t0 = read_stable(c.tick);
    st_u16(p, c.imu.sample_tick);
    for (uint8_t i = 0; i < 3; ++i) {
      st_u16(p + 2 + 2 * i, static_cast<uint16_t>(c.imu.accel[i]));
      st_u16(p + 8 + 2 * i, static_cast<uint16_t>(c.imu.gyro[i]));
    }
  } while (t0 != read_stable(c.tick));
}

// Frames every finished batch the TX ring has room for; batches never yield to replies
// (room_for keeps their room), so telemetry stays gap-free while commands flow.
void send_batches(Core& c) {
  while (!c.batches.empty()) {
    BatchBuf& b = c.batches.front();
    const uint8_t len = static_cast<uint8_t>(kBatchHeader + b.n * kBatchRecord);
    if (hal::serial_tx_free() < wire_len(len)) break;
    fill_imu(c, b.p + 16);
    if (send_payload(static_cast<uint8_t>(proto::MsgId::TelemetryBatch), c.dev_seq, b.p, len)) ++c.dev_seq;
    else ++c.tx_dropped;  // (cannot happen after the room check: counted, never silent)
    c.batches.pop();
  }
}

// The first tick of the run being played (0 unless RUNNING): the tick counter minus the
// ticks played (whole cycles, the segments before the current one, the current one's),
// read again if a tick ran meanwhile.
uint32_t run_start_tick(const Core& c) {
  uint32_t t0, start;
  do {
    t0 = read_stable(c.tick);
    if (c.player.mode() != Player::PLAYING) return 0;
    uint32_t cycle_ticks = 0, played = 0;
    for (uint8_t s = 0; s < c.traj.n_segments(); ++s) {
      const uint16_t n = segment_ticks(c.traj.segment(s));
      cycle_ticks += n;
      if (s < c.player.segment()) played += n;
    }
    played += static_cast<uint32_t>(c.player.cycle()) * cycle_ticks;
    played += c.player.tick_in_segment();
    start = t0 - played + 1;
  } while (t0 != read_stable(c.tick));
  return start;
}

void fill_status(const Core& c, proto::Status& s) {
  s.tick = read_stable(c.tick);
  s.state = c.sup.state();
  s.fault = c.sup.faults();
  s.fault_joint = c.sup.fault_joint();
  s.flags = current_flags();
  s.zeroed = c.zeroed ? 1 : 0;
  s.traj_valid = c.traj.valid() ? 1 : 0;
  const bool homing = c.sup.state() == ST_HOMING;  // the Player's bytes are homing's then
  s.cycle = homing ? 0 : c.player.cycle();
  s.segment = homing ? 0 : c.player.segment();
  s.overruns = read_stable(c.overruns);
  s.tick_cycles_max = read_stable(c.tick_cycles_max);
  s.tick_cycles_mean = read_stable(c.tick_cycles_mean);
  s.rx_bad_frames = c.rx.bad_frames();
  s.tx_dropped = static_cast<uint16_t>(c.tx_dropped + c.tele_overflow);
  s.imu_errors = c.imu.errors;
  for (uint8_t j = 0; j < kJoints; ++j) s.pos[j] = c.pos[j];
  // The active trajectory's identity, so a host can find what it uploaded without being told.
  const bool valid = c.traj.valid();
  s.traj_crc16 = valid ? c.traj.active_crc() : 0;
  s.traj_segments = valid ? c.traj.n_segments() : 0;
  for (uint8_t j = 0; j < kJoints; ++j) {
    s.current_mA[j] = c.power.current_ma(j);
    s.sense_offset[j] = c.power.offset(j);
    s.thermal_pct[j] = c.power.thermal_pct(j);
  }
}

// Single buffer: a failed or abandoned upload brings the previous trajectory back
// from the EEPROM (a no-op with two buffers: the active one was never touched).
void restore_previous(Core& c) {
#if defined(FIVEBAR_SINGLE_TRAJ_BUFFER)
  if (!c.traj.valid()) {
    c.traj.reset_upload();
    c.store.load_traj(c.traj);
  }
#else
  (void)c;
#endif
}

// Out of line: it was inlined at each of its seven call sites.
FIVEBAR_NOINLINE void post_request(Core& c, uint8_t id, uint8_t seq, uint8_t req, uint16_t arg) {
  c.req_arg = arg;
  c.pending_id = id;
  c.pending_seq = seq;
  c.pending = true;
  c.req = req;  // last: the tick acts once this is set
}

// Handles the decoded frame; false when the TX buffer lacks room for its replies
// (the frame is kept and handled again on the next call).
bool handle_frame(Core& c) {
  const uint8_t id = c.rx.id();
  const uint8_t seq = c.rx.seq();
  const uint8_t* p = c.rx.payload();
  const uint16_t n = c.rx.len();
  uint16_t need = wire_len(proto::Ack::SIZE);
  if (id == static_cast<uint8_t>(proto::MsgId::Identify)) need += wire_len(proto::IdentifyReply::SIZE);
  if (id == static_cast<uint8_t>(proto::MsgId::GetStatus)) need += wire_len(proto::Status::SIZE);
  if (id == kTrajReadId) need += wire_len(proto::TrajData::SIZE);
  if (!room_for(c, need)) return false;
  // Only a Heartbeat feeds the watchdog (below), not any good frame: a status poller (or
  // a stray frame) must not keep the motors on after the host's control loop has died.

  // Answered afresh, never as a duplicate: Identify and GetStatus only read; a Heartbeat is
  // idempotent and is not cached either, so the host may send one between a command and
  // its retransmission without defeating the duplicate check.
  const bool read_only = id == static_cast<uint8_t>(proto::MsgId::Identify) || id == kTrajReadId ||
                         id == static_cast<uint8_t>(proto::MsgId::GetStatus) ||
                         id == static_cast<uint8_t>(proto::MsgId::Heartbeat);
  if (c.have_cache && !read_only && id == c.cache_id && seq == c.cache_seq) {
    // A retransmission: the command was executed already; repeat its Ack only.
    send_ack(id, seq, c.cache_result, c.cache_detail);
    return true;
  }
  if (!is_command(id)) {
    finish(c, id, seq, E_UNKNOWN_MESSAGE, id);
    return true;
  }
  const uint8_t k = cmd_index(id);
#if defined(__AVR__)
  const uint8_t lmin = pgm_read_byte(&kCmdLen[k].min);
  const uint8_t lmax = pgm_read_byte(&kCmdLen[k].max);
#else
  const uint8_t lmin = kCmdLen[k].min;
  const uint8_t lmax = kCmdLen[k].max;
#endif
  if (n < lmin || n > lmax) {
    finish(c, id, seq, E_BAD_LENGTH, lmax);
    return true;
  }
  const proto::MsgId mid = static_cast<proto::MsgId>(id);
  if (!c.identified && mid != proto::MsgId::Identify && mid != proto::MsgId::EStop &&
      mid != proto::MsgId::GetStatus && mid != proto::MsgId::Heartbeat) {
    finish(c, id, seq, E_NOT_IDENTIFIED, 0);
    return true;
  }
  const uint8_t st = c.sup.state();
  if (id == kLinkConfigureId) {
    const uint32_t baud = static_cast<uint32_t>(ld_i32(p));
    const uint8_t debug = p[4];
    if (st != ST_DISARMED && st != ST_FAULT) { finish(c, id, seq, E_BAD_STATE, 0); return true; }
    if (baud != 0 && !link_baud_ok(baud)) { finish(c, id, seq, E_BAD_ARGUMENT, 0); return true; }
    const uint32_t next = baud != 0 ? baud : baud_of(c.baud_code);
    // The per-tick debug stream (52 B a tick) and the batches fit only at 1 Mbaud.
    if (debug > 1 || (debug && next != 1000000ul)) { finish(c, id, seq, E_BAD_ARGUMENT, 1); return true; }
    c.link_debug = debug;
    if (next != baud_of(c.baud_code)) {
      c.store.request_link(next);
      c.baud_switch = true;  // poll_link switches once this Ack has left
    }
    finish(c, id, seq, E_OK, 0);
    return true;
  }
  if (id == kTrajReadId) {
    const uint16_t offset = ld_u16(p);
    if (!c.traj.valid()) { finish(c, id, seq, E_NO_TRAJECTORY, 0); return true; }
    const uint16_t total = static_cast<uint16_t>(static_cast<uint16_t>(c.traj.n_segments()) * kSegmentBytes);
    if (offset > total) { finish(c, id, seq, E_BAD_ARGUMENT, 0); return true; }
    uint8_t out[proto::TrajData::SIZE];
    uint8_t n = static_cast<uint8_t>(total - offset < proto::CHUNK_BYTES ? total - offset : proto::CHUNK_BYTES);
    st_u16(out, offset);
    st_u16(out + 2, total);
    out[4] = c.traj.n_segments();
    st_u16(out + 5, c.traj.active_crc());
    st_u32(out + 7, run_start_tick(c));
    st_u16(out + 11, c.player.cycles());
    memcpy(out + proto::TrajData::MIN_SIZE, c.traj.active() + offset, n);
    send_payload(static_cast<uint8_t>(proto::MsgId::TrajData), seq, out,
                 static_cast<uint8_t>(proto::TrajData::MIN_SIZE + n));
    finish(c, id, seq, E_OK, 0);
    return true;
  }
  switch (mid) {
    case proto::MsgId::Identify: {
      proto::Identify m = proto::Identify();
      proto::Identify::decode(p, n, m);
      proto::IdentifyReply r;
      r.fw_version = kFirmwareVersion;
      r.schema_hash = proto::SCHEMA_HASH;
      r.board = hal::board_id();
      r.tick_hz = kTickHz;
      r.max_segments = kMaxSegments;
      r.max_payload = proto::MAX_PAYLOAD;
      r.baud = baud_of(c.baud_code);
      r.reset_cause = hal::reset_cause();
      send(r, seq);
      c.have_cache = false;  // a new host session: forget the last seq
      const bool match = m.host_schema_hash == proto::SCHEMA_HASH;
      c.identified = match;
      finish(c, id, seq, match ? E_OK : E_SCHEMA_MISMATCH, 0);
      return true;
    }
    case proto::MsgId::Configure: {
      if (st != ST_DISARMED && st != ST_FAULT) { finish(c, id, seq, E_BAD_STATE, 0); return true; }
      Config cfg;
      uint8_t bad = 0;
      if (!config_parse(p, static_cast<uint8_t>(n), cfg, bad)) { finish(c, id, seq, E_BAD_ARGUMENT, bad); return true; }
      bool sign_changed = false;
      for (uint8_t j = 0; j < kJoints; ++j)
        if (cfg.enc_sign[j] != c.cfg.enc_sign[j]) sign_changed = true;
      c.cfg = cfg;  // the motors are off: the tick does not use the gains now
      if (sign_changed) c.zeroed = false;  // the reference no longer holds
      c.configured = true;
      c.store.request_config();
      post_main_event(EV_CONFIGURED, kNoJoint, 0);
      finish(c, id, seq, E_OK, 0);
      return true;
    }
    case proto::MsgId::TrajBegin: {
      proto::TrajBegin m = proto::TrajBegin();
      proto::TrajBegin::decode(p, n, m);
#if defined(FIVEBAR_SINGLE_TRAJ_BUFFER)
      // One RAM buffer: only with the motors off, and once the EEPROM holds the
      // current trajectory (its only other copy).
      if (st != ST_DISARMED && st != ST_FAULT) { finish(c, id, seq, E_BAD_STATE, 0); return true; }
      if (c.store.traj_pending()) { finish(c, id, seq, E_BUSY, 0); return true; }
#endif
      const uint8_t r = c.traj.begin(m.n_segments, m.total_bytes, m.crc16);
      finish(c, id, seq, r, r == E_TOO_LARGE ? kMaxSegments : (r == E_BAD_ARGUMENT ? 1 : 0));
      return true;
    }
    case proto::MsgId::TrajChunk: {
      const uint16_t offset = ld_u16(p);
      const uint8_t r = c.traj.chunk(offset, p + 2, static_cast<uint8_t>(n - 2));
      finish(c, id, seq, r, 0);
      return true;
    }
    case proto::MsgId::TrajCommit: {
      if (st == ST_RUNNING) { finish(c, id, seq, E_BAD_STATE, 0); return true; }
      const uint8_t r = c.traj.commit();
      if (r == E_OK) {
        c.store.request_traj();
        post_main_event(EV_TRAJ_COMMITTED, kNoJoint, c.traj.n_segments());
      } else {
        restore_previous(c);
      }
      finish(c, id, seq, r, 0);
      return true;
    }
    case proto::MsgId::Zero: post_request(c, id, seq, REQ_ZERO, 0); return true;
    case proto::MsgId::Arm: restore_previous(c); post_request(c, id, seq, REQ_ARM, 0); return true;
    case proto::MsgId::Disarm: post_request(c, id, seq, REQ_DISARM, 0); return true;
    case proto::MsgId::Start: restore_previous(c); post_request(c, id, seq, REQ_START, ld_u16(p)); return true;
    case proto::MsgId::Stop: post_request(c, id, seq, REQ_STOP, 0); return true;
    case proto::MsgId::ClearFault: post_request(c, id, seq, REQ_CLEAR_FAULT, 0); return true;
    case proto::MsgId::Home: {
      // Only in DISARMED: the arguments go straight into the homing state, which shares its
      // bytes with the Player (idle there; homing.h).
      if (st != ST_DISARMED) { finish(c, id, seq, st == ST_FAULT ? E_FAULT_ACTIVE : E_BAD_STATE, 0); return true; }
      proto::Home m = proto::Home();
      proto::Home::decode(p, n, m);
      HomeArgs& a = c.homing.a;
      a.first_joint = m.first_joint;
      for (uint8_t j = 0; j < kJoints; ++j) {
        a.step_q16[j] = m.step_q16[j];
        a.stop_count[j] = m.stop_count[j];
        a.backoff_count[j] = m.backoff_count[j];
      }
      a.duty_limit = m.duty_limit;
      a.detect_ma = m.detect_ma;
      a.still_ticks = m.still_ticks;
      a.max_ticks = m.max_ticks;
      a.min_travel = m.min_travel;
      const uint8_t bad = home_check(a);
      if (bad) { finish(c, id, seq, E_BAD_ARGUMENT, bad); return true; }
      post_request(c, id, seq, REQ_HOME, 0);
      return true;
    }
    case proto::MsgId::EStop:
      // Motors off right here, before the tick even sees the request.
      motors_off();
      post_request(c, id, seq, REQ_ESTOP, 0);
      return true;
    case proto::MsgId::Heartbeat:
      c.hb_kick = 1;  // the tick restarts the countdown (heartbeat_timeout_ms)
      send_ack(id, seq, E_OK, 0);  // not cached: the last command's Ack stays the duplicate reference
      return true;
    case proto::MsgId::GetStatus: {
      proto::Status s;
      fill_status(c, s);
      send(s, seq);
      finish(c, id, seq, E_OK, 0);
      return true;
    }
    default:
      finish(c, id, seq, E_UNKNOWN_MESSAGE, id);
      return true;
  }
}

// Sends the Ack of a request the tick has executed (one copy for both places in
// poll_link); false when it is due but there was no room for it.
FIVEBAR_NOINLINE bool ack_request(Core& c) {
  if (!c.pending || c.req != REQ_NONE) return true;
  if (!finish(c, c.pending_id, c.pending_seq, c.req_result, c.req_detail)) return false;
  c.pending = false;
  return true;
}

}  // namespace

void poll_link() {
  Core& c = g_core;
  if (c.baud_switch) {
    // LinkConfigure's Ack is on its way at the old rate: switch once it has left.  Until then
    // nothing else is sent or read (the host switches too); the batches meanwhile are lost
    // (counted by the tick, and a gap for the host).
    if (!hal::serial_tx_idle()) return;
    c.baud_code = baud_code(c.store.link_baud());
    hal::serial_set_baud(baud_of(c.baud_code));
    c.baud_switch = false;
  }
  c.reply_waiting = false;
  // 1. Commands first, one at a time (none while a request is still in the mailbox): an
  // EStop cuts the motors as soon as its bytes are in, not after a batch's framing.  A
  // reply leaves a waiting batch its room (room_for).
  if (!c.pending) {
    if (c.rx_held) {
      if (handle_frame(c)) c.rx_held = false;
      else c.reply_waiting = true;
    }
    // Bounded per call (the watchdog is kicked once per fw_poll): a MAX_WIRE frame at most.
    for (uint8_t budget = proto::MAX_WIRE; budget != 0 && !c.pending && !c.rx_held; --budget) {
      const int16_t b = hal::serial_read();
      if (b < 0) break;
      if (c.rx.feed(static_cast<uint8_t>(b)) && !handle_frame(c)) {
        c.rx_held = true;
        c.reply_waiting = true;
      }
    }
  }
  // 2. Finished batches, then the Ack of a request the tick has executed.
  send_batches(c);
  if (!ack_request(c)) c.reply_waiting = true;
  // 3. Events: kept until there is room (faults must reach the host).
  while (!c.reply_waiting && (!c.tick_events.empty() || !c.main_events.empty()) &&
         room_for(c, wire_len(proto::Event::SIZE))) {
    Ring<proto::Event, kEventRing>* r = &c.tick_events;
    const proto::Event& e = !c.tick_events.empty() ? c.tick_events.front() : c.main_events.front();
    if (!send(e, c.dev_seq)) break;
    ++c.dev_seq;
    if (!c.tick_events.empty()) r->pop(); else c.main_events.pop();
  }
  // 4. Batches finished meanwhile, then the debug stream: one Telemetry frame per tick.  A snapshot that finds the link full (a reply took
  // the room) waits in the ring for the next call; only a full ring drops one, and the tick
  // counts that (tele_overflow).  Bounded: at most the snapshots present on entry (the tick
  // keeps refilling the ring, and an unbounded loop here starved the watchdog).
  send_batches(c);
  for (uint8_t k = c.tele.count(); k != 0; --k) {
    if (c.reply_waiting || !room_for(c, wire_len(proto::Telemetry::SIZE))) break;
    if (!send(c.tele.front(), c.dev_seq)) {
      ++c.tx_dropped;  // (cannot happen after the room check: counted, never silent)
    } else {
      ++c.dev_seq;
    }
    c.tele.pop();
  }
}

}  // namespace fivebar
