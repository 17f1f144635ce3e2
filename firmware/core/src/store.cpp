// Background EEPROM writer and boot-time loader.
// Record: magic 0xFB | kind | version | len u16 | payload | crc16 u16 (CCITT-FALSE over
// kind..payload).  Config payload = the Configure payload; trajectory payload =
// n_segments u8 + the blob.
#include "fivebar/store.h"

#include "fivebar/fixed.h"
#include "fivebar/framing.h"
#include "fivebar/hal.h"

namespace fivebar {

void Store::reset() {
  bytes_written = 0;
  records_written = 0;
  skipped = 0;
  addr_ = 0;
  len_ = 0;
  step_ = 0;
  crc_ = 0xFFFF;
  gen_ = 0;
  kind_ = 0;
  want_config_ = false;
  want_traj_ = false;
  want_link_ = false;
  link_baud_ = 0;
}

namespace {
uint16_t link_addr() { return static_cast<uint16_t>(hal::nv_size() - kLinkRecBytes); }

// The end of the largest record either kind can have: every address sum below fits in
// 16 bits, so none needs 32-bit arithmetic.
constexpr uint32_t kMaxRecordEnd = static_cast<uint32_t>(kTrajAddr) + kRecHeader + 1 + kBlobCapacity + 2;
static_assert(kMaxRecordEnd <= 0xFFFFu && kConfigAddr + kRecHeader + kConfigBytes + 2 <= 0xFFFFu,
              "record addresses need 16 bits only");

// Reads and checks a record header; returns the payload length or -1.
int32_t check_header(uint16_t addr, uint8_t kind, uint16_t max_len, uint16_t* crc) {
  uint8_t h[kRecHeader];
  if (static_cast<uint16_t>(addr + kRecHeader) > hal::nv_size()) return -1;
  hal::nv_read(addr, h, kRecHeader);
  if (h[0] != kStoreMagic || h[1] != kind || h[2] != kStoreVersion) return -1;
  const uint16_t len = ld_u16(h + 3);
  // (16-bit sums: len <= max_len is checked first, and kMaxRecordEnd fits in 16 bits)
  const uint16_t room = kind == kRecLink ? hal::nv_size() : link_addr();
  if (len > max_len || static_cast<uint16_t>(addr + kRecHeader + len + 2) > room) return -1;
  *crc = crc16_ccitt(h + 1, kRecHeader - 1);
  return len;
}
bool check_crc(uint16_t addr, uint16_t crc) {
  uint8_t c[2];
  hal::nv_read(addr, c, 2);
  return ld_u16(c) == crc;
}
}  // namespace

uint8_t Store::load(Config& c, TrajStore& t) {
  uint8_t restored = 0;
  uint16_t crc;
  int32_t len = check_header(kConfigAddr, kRecConfig, kConfigBytes, &crc);
  if (len == kConfigBytes) {
    uint8_t p[kConfigBytes];
    hal::nv_read(kConfigAddr + kRecHeader, p, kConfigBytes);
    crc = crc16_ccitt(p, kConfigBytes, crc);
    uint8_t bad;
    if (check_crc(kConfigAddr + kRecHeader + kConfigBytes, crc) && config_parse(p, kConfigBytes, c, bad))
      restored |= 1;
  }
  if (load_traj(t)) restored |= 2;
  return restored;
}

bool Store::load_traj(TrajStore& t) {
  uint16_t crc;
  const int32_t len = check_header(kTrajAddr, kRecTraj, 1 + kBlobCapacity, &crc);
  if (len <= 1) return false;
  uint8_t n_seg;
  hal::nv_read(kTrajAddr + kRecHeader, &n_seg, 1);
  const uint16_t blob_len = static_cast<uint16_t>(len - 1);
  if (n_seg < 1 || n_seg > kMaxSegments || blob_len != static_cast<uint16_t>(n_seg) * kSegmentBytes) return false;
  uint8_t* dst = t.staging_buffer();  // (double buffer) the active trajectory is untouched until install()
  hal::nv_read(kTrajAddr + kRecHeader + 1, dst, blob_len);
  crc = crc16_ccitt(&n_seg, 1, crc);
  crc = crc16_ccitt(dst, blob_len, crc);
  return check_crc(static_cast<uint16_t>(kTrajAddr + kRecHeader + len), crc) && t.install(dst, n_seg);
}

uint32_t Store::load_baud() {
  uint16_t crc;
  const uint16_t a = link_addr();
  if (check_header(a, kRecLink, kLinkBytes, &crc) != kLinkBytes) return 0;
  uint8_t p[kLinkBytes];
  hal::nv_read(a + kRecHeader, p, kLinkBytes);
  crc = crc16_ccitt(p, kLinkBytes, crc);
  if (!check_crc(a + kRecHeader + kLinkBytes, crc)) return 0;
  return static_cast<uint32_t>(p[0]) | static_cast<uint32_t>(p[1]) << 8 | static_cast<uint32_t>(p[2]) << 16 |
         static_cast<uint32_t>(p[3]) << 24;
}

uint8_t Store::byte_at(uint16_t i, const Config& c, const TrajStore& t) {
  // i >= 1: header bytes 1..4, payload, then the CRC (lo, hi).
  if (i == 1) return kind_;
  if (i == 2) return kStoreVersion;
  if (i == 3) return static_cast<uint8_t>(len_);
  if (i == 4) return static_cast<uint8_t>(len_ >> 8);
  const uint16_t k = static_cast<uint16_t>(i - kRecHeader);
  if (k < len_) {
    if (kind_ == kRecLink) return static_cast<uint8_t>(link_baud_ >> (8 * k));
    if (kind_ == kRecConfig) {
      // config_serialize() is a copy of the packed, little-endian Config (config.h
      // static_asserts the layout): byte k of the payload is byte k of the struct, so
      // no kConfigBytes copy on the stack (it pushed main's frame past 63 bytes on the AVR).
      return reinterpret_cast<const uint8_t*>(&c)[k];
    }
    return k == 0 ? t.n_segments() : t.active()[k - 1];
  }
  return k == len_ ? static_cast<uint8_t>(crc_) : static_cast<uint8_t>(crc_ >> 8);
}

void Store::poll(const Config& c, const TrajStore& t) {
  if (kind_ == kRecTraj && t.generation() != gen_) want_traj_ = true;  // changed mid-write
  if (kind_ == 0 || (kind_ == kRecConfig && want_config_) || (kind_ == kRecTraj && want_traj_) ||
      (kind_ == kRecLink && want_link_)) {
    // (Re)start a record.
    if (want_config_) {
      want_config_ = false;
      kind_ = kRecConfig;
      addr_ = kConfigAddr;
      len_ = kConfigBytes;
    } else if (want_traj_) {
      want_traj_ = false;
      if (!t.valid()) { kind_ = 0; return; }
      kind_ = kRecTraj;
      addr_ = kTrajAddr;
      len_ = static_cast<uint16_t>(1 + static_cast<uint16_t>(t.n_segments()) * kSegmentBytes);
      gen_ = t.generation();
    } else if (want_link_) {
      want_link_ = false;
      kind_ = kRecLink;
      addr_ = link_addr();
      len_ = kLinkBytes;
    } else {
      return;
    }
    const uint16_t room = kind_ == kRecLink ? hal::nv_size() : link_addr();
    if (static_cast<uint16_t>(addr_ + kRecHeader + len_ + 2) > room) {  // (16 bits: kMaxRecordEnd)
      ++skipped;
      kind_ = 0;
      return;
    }
    step_ = 0;
    crc_ = 0xFFFF;
  }
  const uint16_t total = static_cast<uint16_t>(kRecHeader + len_ + 2);
  // step 0: invalidate the magic; steps 1..total-1: the bytes; step total: the magic.
  uint8_t value;
  uint16_t offset;
  if (step_ == 0) {
    offset = 0;
    value = 0x00;
  } else if (step_ < total) {
    offset = step_;
    value = byte_at(step_, c, t);
  } else {
    offset = 0;
    value = kStoreMagic;
  }
  if (!hal::nv_ready()) return;  // the last byte is still being written: try again next poll
  uint8_t old;
  hal::nv_read(static_cast<uint16_t>(addr_ + offset), &old, 1);
  if (old != value) {
    if (!hal::nv_write_byte(static_cast<uint16_t>(addr_ + offset), value)) return;  // busy: retry
    ++bytes_written;
  }
  if (step_ >= 1 && step_ < total - 2) crc_ = crc16_ccitt(&value, 1, crc_);
  if (step_ == total) {
    ++records_written;
    kind_ = 0;
  } else {
    ++step_;
  }
}

}  // namespace fivebar
