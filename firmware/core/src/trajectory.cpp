// Trajectory buffers and the forward-difference player.
#include "fivebar/trajectory.h"

#include <stddef.h>
#include <string.h>

#include "fivebar/fixed.h"
#include "fivebar/framing.h"  // crc16_ccitt

namespace fivebar {

// ---------------------------------------------------------------- TrajStore --

void TrajStore::reset() {
  active_ = 0;
  n_active_ = 0;
  crc_active_ = 0xFFFF;
  generation_ = 0;
  st_open_ = false;
  st_segments_ = 0;
  st_total_ = 0;
  st_crc_ = 0;
  st_received_ = 0;
}

uint8_t TrajStore::begin(uint8_t n_segments, uint16_t total_bytes, uint16_t crc) {
  st_open_ = false;
  if (n_segments == 0 || n_segments > kMaxSegments) return E_TOO_LARGE;
  if (total_bytes != static_cast<uint16_t>(n_segments) * kSegmentBytes) return E_BAD_ARGUMENT;
#if defined(FIVEBAR_SINGLE_TRAJ_BUFFER)
  n_active_ = 0;  // the one buffer is overwritten: the previous trajectory lives in EEPROM
#endif
  st_segments_ = n_segments;
  st_total_ = total_bytes;
  st_crc_ = crc;
  st_received_ = 0;
  st_open_ = true;
  return E_OK;
}

uint8_t TrajStore::chunk(uint16_t offset, const uint8_t* data, uint8_t n) {
  if (!st_open_) return E_BAD_STATE;
  if (static_cast<uint32_t>(offset) + n > st_total_) return E_TOO_LARGE;
  if (offset + n <= st_received_) return E_OK;  // already have these bytes (a late retransmission)
  if (offset != st_received_) return E_BAD_ARGUMENT;  // chunks must come in order
  memcpy(staging_buffer() + offset, data, n);
  st_received_ = static_cast<uint16_t>(st_received_ + n);
  return E_OK;
}

uint8_t TrajStore::commit() {
  if (!st_open_) return E_BAD_STATE;
  if (st_received_ != st_total_) return E_BAD_LENGTH;
  const uint8_t* blob = staging_buffer();
  if (crc16_ccitt(blob, st_total_) != st_crc_) {
    st_open_ = false;
    return E_BAD_CRC;
  }
  for (uint8_t s = 0; s < st_segments_; ++s) {
    if (segment_ticks(blob + static_cast<uint16_t>(s) * kSegmentBytes) == 0) {
      st_open_ = false;
      return E_BAD_ARGUMENT;  // a zero-length segment cannot be played
    }
  }
  st_open_ = false;
  swap_in_staging(st_segments_);
  crc_active_ = st_crc_;
  return E_OK;
}

void TrajStore::swap_in_staging(uint8_t n_segments) {
  // n_active_ first to 0 so a reader never pairs the new buffer with an old count.
  n_active_ = 0;
  active_ = static_cast<uint8_t>((active_ + 1) % kTrajBuffers);
  n_active_ = n_segments;
  ++generation_;
}

bool TrajStore::install(const uint8_t* blob, uint8_t n_segments) {
  if (n_segments == 0 || n_segments > kMaxSegments) return false;
  const uint16_t n = static_cast<uint16_t>(n_segments) * kSegmentBytes;
  for (uint8_t s = 0; s < n_segments; ++s)
    if (segment_ticks(blob + static_cast<uint16_t>(s) * kSegmentBytes) == 0) return false;
  if (blob != staging_buffer()) memcpy(staging_buffer(), blob, n);
  st_open_ = false;
  swap_in_staging(n_segments);
  crc_active_ = crc16_ccitt(active(), n);
  return true;
}

// ------------------------------------------------------------------- Player --

void Player::reset() {
  memset(j_, 0, sizeof(j_));
  k_ = 0;
  n_ticks_ = 0;
  cycle_ = 0;
  cycles_ = 0;
  seg_ = 0;
  mode_ = IDLE;
}

void Player::load(const TrajStore& t, uint8_t s) {
  const uint8_t* p = t.segment(s);
  n_ticks_ = segment_ticks(p);
  p += 2;
  static_assert(kDShift[0] == 32 && kDShift[1] == 24 && kDShift[2] == 16 && kDShift[3] == 8 &&
                kDShift[4] == 0 && kDShift[5] == 0, "the byte layout below");
  for (uint8_t j = 0; j < kJoints; ++j, p += 36) {
    // d[i] = (int64)D_i << (48 - F_i): the storage scales are whole bytes (4, 3, 2, 1, 0, 0),
    // so each value is zeros below, the four bytes, then the sign above.
#if defined(__AVR__)
    // Straight-line stores (no memset first, no 64-bit shift): ~400 cycles for both joints
    // against ~1,200 for memset + memcpy + sign fills (a segment change is in the tick).
    uint8_t* d = reinterpret_cast<uint8_t*>(j_[j].d);
    const uint8_t* q = p;
    asm volatile(
        ".macro fb_val zeros, signs\n\t"
        ".rept \\zeros\n\t" "st X+, __zero_reg__\n\t" ".endr\n\t"
        ".rept 4\n\t" "ld r24, Z+\n\t" "st X+, r24\n\t" ".endr\n\t"
        ".if \\signs\n\t" "lsl r24\n\t" "sbc r24, r24\n\t"
        ".rept \\signs\n\t" "st X+, r24\n\t" ".endr\n\t" ".endif\n\t"
        ".endm\n\t"
        "fb_val 4, 0\n\t" "fb_val 3, 1\n\t" "fb_val 2, 2\n\t"
        "fb_val 1, 3\n\t" "fb_val 0, 4\n\t" "fb_val 0, 4\n\t"
        ".rept 12\n\t" "ld r24, Z+\n\t" "st X+, r24\n\t" ".endr\n\t"  // g[0..2]
        ".purgem fb_val\n\t"
        : "+x"(d), "+z"(q)
        :
        : "r24", "memory");
#else
    for (uint8_t i = 0; i < 6; ++i) {
      j_[j].d[i] = static_cast<int64_t>(static_cast<uint64_t>(static_cast<int64_t>(ld_i32(p + 4 * i))) << kDShift[i]);
    }
    for (uint8_t i = 0; i < 3; ++i) j_[j].g[i] = ld_i32(p + 24 + 4 * i);
#endif
  }
  k_ = 0;
  seg_ = s;
}

void Player::prime(const TrajStore& t) {
  load(t, 0);
  cycle_ = 0;
  cycles_ = 0;
  mode_ = PRIMED;
}

void Player::start(const TrajStore& t, uint16_t cycles) {
  load(t, 0);
  cycle_ = 0;
  cycles_ = cycles;
  mode_ = PLAYING;
}

void Player::hold_counts(const int32_t pos[kJoints]) {
  for (uint8_t j = 0; j < kJoints; ++j) {
    memset(&j_[j], 0, sizeof(j_[j]));
    j_[j].d[0] = static_cast<int64_t>(static_cast<uint64_t>(static_cast<int64_t>(pos[j])) << 48);
  }
  mode_ = HOLDING;
}

void Player::stop() {
  if (mode_ != PLAYING) return;
  for (uint8_t j = 0; j < kJoints; ++j) {
    for (uint8_t i = 2; i < 6; ++i) j_[j].d[i] = 0;
    j_[j].g[1] = 0;
    j_[j].g[2] = 0;
  }
  mode_ = STOPPING;
}

#if defined(__AVR__)
static_assert(offsetof(JointPlayback, g) == 6 * sizeof(int64_t) && sizeof(JointPlayback) == 60,
              "advance_out() walks d[] then g[] of both joints");
#endif

#if !defined(__AVR__)
// (The AVR plays through advance_out() below, which also writes the setpoint.)
void Player::advance() {
  // Per joint, ascending order: d0 += d1; d1 += d2; ... d4 += d5 (each with the old
  // next value), then g0 += g1; g1 += g2 (all wrap-around).
  for (uint8_t j = 0; j < kJoints; ++j) {
    JointPlayback& s = j_[j];
    for (uint8_t i = 0; i < 5; ++i) add64_to(&s.d[i], &s.d[i + 1]);
    s.g[0] = wrap_add32(s.g[0], s.g[1]);
    s.g[1] = wrap_add32(s.g[1], s.g[2]);
  }
}
#endif

#if defined(__AVR__)
static_assert(offsetof(PidInput, sp_q16) == 0 && offsetof(PidInput, vel_q48) == 4 &&
              offsetof(PidInput, g_q20) == 12 && sizeof(PidInput) == 25, "advance_out's displacements");

void Player::advance_out(PidInput out[kJoints]) {
  // advance() as one add/adc chain straight through memory: X walks d0..d4 while Z walks
  // d1..d5, so the pointers of one addition are already those of the next (7 cycles a byte;
  // avr-gcc 5.4 calls __adddi3 and shuffles 16 registers for each int64 add); after joint
  // 0's g adds, Z points at joint 1's d[0].  With Y on out[j], the old bytes that d0 += d1
  // and g0 += g1 read anyway are stored on the way (sp_q16 = bytes 4..7 of d0, vel_q48 =
  // d1, g_q20 = g0), so the setpoint costs 2 cycles a byte instead of step()'s separate
  // copy (~110 a joint).  (std leaves the carry alone.)
  static_assert(kJoints == 2, "the asm runs two joints");
  int64_t* x = &j_[0].d[0];
  const int64_t* z = &j_[0].d[1];
  uint8_t joints = kJoints, adds;
  asm volatile(
      "push r28\n\t"
      "push r29\n\t"
      "movw r28, %[out]\n"
      "1:\n\t"
      // d0 += d1: old d1 -> vel (Y+4..11), old d0 bytes 4..7 -> sp (Y+0..3)
      "ld __tmp_reg__, Z+\n\t" "std Y+4, __tmp_reg__\n\t" "ld r25, X\n\t" "add r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "std Y+5, __tmp_reg__\n\t" "ld r25, X\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "std Y+6, __tmp_reg__\n\t" "ld r25, X\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "std Y+7, __tmp_reg__\n\t" "ld r25, X\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "std Y+8, __tmp_reg__\n\t" "ld r25, X\n\t" "std Y+0, r25\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "std Y+9, __tmp_reg__\n\t" "ld r25, X\n\t" "std Y+1, r25\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "std Y+10, __tmp_reg__\n\t" "ld r25, X\n\t" "std Y+2, r25\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "std Y+11, __tmp_reg__\n\t" "ld r25, X\n\t" "std Y+3, r25\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      // d1 += d2 ... d4 += d5
      "ldi %[adds], 4\n"
      "2:\n\t"
      "ld __tmp_reg__, Z+\n\t" "ld r25, X\n\t" "add r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      ".rept 7\n\t"
      "ld __tmp_reg__, Z+\n\t" "ld r25, X\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      ".endr\n\t"
      "dec %[adds]\n\t"
      "brne 2b\n\t"
      // X = &d[5], Z = &g[0]: X = &g[0], Z = &g[1]; g0 += g1 with old g0 -> Y+12..15
      "movw r26, r30\n\t"
      "adiw r30, 4\n\t"
      "ld __tmp_reg__, Z+\n\t" "ld r25, X\n\t" "std Y+12, r25\n\t" "add r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "ld r25, X\n\t" "std Y+13, r25\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "ld r25, X\n\t" "std Y+14, r25\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      "ld __tmp_reg__, Z+\n\t" "ld r25, X\n\t" "std Y+15, r25\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      // g1 += g2
      "ld __tmp_reg__, Z+\n\t" "ld r25, X\n\t" "add r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      ".rept 3\n\t"
      "ld __tmp_reg__, Z+\n\t" "ld r25, X\n\t" "adc r25, __tmp_reg__\n\t" "st X+, r25\n\t"
      ".endr\n\t"
      // Z = next joint's d[0]: X = d[0], Z = d[1]; Y = out[j + 1]
      "movw r26, r30\n\t"
      "adiw r30, 8\n\t"
      "adiw r28, 25\n\t"
      "dec %[joints]\n\t"
      "breq 3f\n\t"
      "rjmp 1b\n"
      "3:\n\t"
      "pop r29\n\t"
      "pop r28\n\t"
      : "+x"(x), "+z"(z), [joints] "+r"(joints), [adds] "=&d"(adds)
      : [out] "r"(out)
      : "r25", "memory");
}
#endif

uint8_t Player::next_segment(const TrajStore& t) {
  // The previous tick was the last of its segment.
  uint8_t event = 0;
  uint8_t next = static_cast<uint8_t>(seg_ + 1);
  if (next >= t.n_segments()) {
    next = 0;
    ++cycle_;
    if (cycle_ >= cycles_) {
      // Hold d[0] as advanced by the last tick (the end position), zero velocity.
      for (uint8_t j = 0; j < kJoints; ++j) {
        memset(&j_[j].d[1], 0, 5 * sizeof(int64_t));
        j_[j].g[1] = 0;
        j_[j].g[2] = 0;
      }
      mode_ = HOLDING;
      return 2;
    }
    event = 1;
  }
  load(t, next);
  return event;
}

void Player::stop_step() {
  for (uint8_t j = 0; j < kJoints; ++j) {
    JointPlayback& s = j_[j];
    add64_to(&s.d[0], &s.d[1]);
    // Exponential deceleration: d1 -= d1 >> kStopShift (arithmetic shift, wrap-around).
#if defined(__AVR__)
    // In registers: avr-gcc calls __ashrdi3 and __subdi3 here and moves the 8-byte values
    // through sixteen registers around each call (flash).
    int64_t* x = &s.d[1];
    uint8_t n;
    asm volatile(
        "ld r18, X+\n\t" "ld r19, X+\n\t" "ld r20, X+\n\t" "ld r21, X+\n\t"
        "ld r22, X+\n\t" "ld r23, X+\n\t" "ld r24, X+\n\t" "ld r25, X\n\t"
        "sbiw r26, 7\n\t"
        "ldi %[n], %[shift]\n"
        "1:\n\t"
        "asr r25\n\t" "ror r24\n\t" "ror r23\n\t" "ror r22\n\t"
        "ror r21\n\t" "ror r20\n\t" "ror r19\n\t" "ror r18\n\t"
        "dec %[n]\n\t"
        "brne 1b\n\t"
        "ld __tmp_reg__, X\n\t" "sub __tmp_reg__, r18\n\t" "st X+, __tmp_reg__\n\t"
        ".irp r,19,20,21,22,23,24,25\n\t"
        "ld __tmp_reg__, X\n\t" "sbc __tmp_reg__, r\\r\n\t" "st X+, __tmp_reg__\n\t"
        ".endr\n\t"
        : "+x"(x), [n] "=&d"(n)
        : [shift] "M"(kStopShift)
        : "r18", "r19", "r20", "r21", "r22", "r23", "r24", "r25", "memory");
#else
    s.d[1] = wrap_add64(s.d[1], -(s.d[1] >> kStopShift));
#endif
  }
  bool still = true;
  for (uint8_t j = 0; j < kJoints; ++j) {
    const int32_t h = hi32(j_[j].d[1]);
    if (h != 0 && h != -1) still = false;  // |v| >= 2^-16 counts/tick
  }
  if (still) {
    for (uint8_t j = 0; j < kJoints; ++j) j_[j].d[1] = 0;
    mode_ = HOLDING;
  }
}

uint8_t Player::step(const TrajStore& t, PidInput out[kJoints]) {
  uint8_t event = 0;
  if (mode_ == PLAYING && k_ == n_ticks_) event = next_segment(t);
  const uint8_t m = mode_;
#if defined(__AVR__)
  if (m == PLAYING) {  // the common tick: output and advance in one pass
    advance_out(out);
    ++k_;
    return event;
  }
#endif
  const bool moving = m == PLAYING || m == STOPPING;
  for (uint8_t j = 0; j < kJoints; ++j) {
    const JointPlayback& s = j_[j];
    PidInput& o = out[j];
#ifdef FIVEBAR_LE
    // sp_q16 = (int32)(d0 >> 32): the high four bytes (hi32() goes through a stack copy)
    memcpy(&o.sp_q16, reinterpret_cast<const uint8_t*>(&s.d[0]) + 4, 4);
#else
    o.sp_q16 = hi32(s.d[0]);
#endif
    o.g_q20 = s.g[0];
    if (moving) memcpy(&o.vel_q48, &s.d[1], 8);
    else memset(&o.vel_q48, 0, 8);
  }
#if !defined(__AVR__)
  if (m == PLAYING) {
    advance();
    ++k_;
    return event;
  }
#endif
  if (m == STOPPING) stop_step();
  return event;
}

}  // namespace fivebar
