// Frame layer of the fivebar link: COBS( id u8 | seq u8 | payload | crc16 u16 LE ) 0x00.
//
// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0, check value
// 0x29B1 on "123456789") over id, seq and payload.  See protocol/README.md.
// Portable C++14, no STL, no heap, no CRC table; on the AVR, frame_encode and the CRC step
// are hand-written (framing.cpp; tests/test_avr_framing.py checks them byte for byte).
#ifndef FIVEBAR_FRAMING_H
#define FIVEBAR_FRAMING_H

#include <stdint.h>

#include "fivebar/protocol_gen.h"

namespace fivebar {

// CRC-16/CCITT-FALSE of n bytes, continuing from crc (0xFFFF to start).
uint16_t crc16_ccitt(const uint8_t* p, uint16_t n, uint16_t crc = 0xFFFFu);

// COBS-encodes n bytes into out (no delimiter).  Returns the bytes written, or 0 if
// they do not fit in cap (out is then garbage).  n == 0 gives the single byte 0x01.
uint16_t cobs_encode(const uint8_t* in, uint16_t n, uint8_t* out, uint16_t cap);

// COBS-decodes n bytes (no delimiter, no 0x00 inside) into out.  Returns false if the
// input is not valid COBS (a 0x00 byte, a block running past the end) or the result
// does not fit in cap; otherwise *out_len = decoded bytes.
bool cobs_decode(const uint8_t* in, uint16_t n, uint8_t* out, uint16_t cap, uint16_t* out_len);

// Encodes a whole frame into out: returns the bytes written including the trailing
// 0x00, or 0 if len > MAX_PAYLOAD or the frame does not fit in cap (nothing useful written).
// cap >= proto::MAX_WIRE always suffices.
uint16_t frame_encode(uint8_t id, uint8_t seq, const uint8_t* payload, uint16_t len,
                      uint8_t* out, uint16_t cap);

// Frames a generated message (T::ID, T::encode).  Returns bytes written or 0.
template <class T>
uint16_t frame_encode_msg(const T& msg, uint8_t seq, uint8_t* out, uint16_t cap) {
  uint8_t payload[T::SIZE > 0 ? T::SIZE : 1];
  uint16_t n = msg.encode(payload);
  if (n == 0 && T::SIZE != 0) return 0;  // variable field too long
  return frame_encode(static_cast<uint8_t>(T::ID), seq, payload, n, out, cap);
}

// Byte-at-a-time stream decoder.  COBS is undone on the fly into one MAX_FRAME buffer
// (no second copy of the encoded frame), so it costs MAX_FRAME + 10 bytes of RAM.
// Checks at each 0x00, in this order (the host decoder counts the same way):
//   oversize (more than MAX_ENCODED bytes before the delimiter; dropped, never truncated),
//   COBS error, runt (< 4 decoded bytes), CRC error; else a good frame.
// An empty frame (0x00 0x00) is idle fill and is not counted.  After any error the
// decoder resynchronizes on the next 0x00.
class FrameDecoder {
 public:
#if defined(__AVR__)
  // On the AVR the only decoder is the one in g_core, which lives in .bss (zero, the reset
  // state) and which fw_init() zeroes again: no constructor, so no static-init code (74 B).
  FrameDecoder() = default;
#else
  FrameDecoder() : frames(0), crc_errors(0), cobs_errors(0), overflows(0), runts(0) { reset(); }
#endif

  // Consumes one received byte; true when it completed a good frame, which stays
  // readable through id()/seq()/payload()/len() until the next feed().
  bool feed(uint8_t b);

  // Drops a partial frame (counters are kept).
  void reset();

  uint8_t id() const { return buf_[0]; }
  uint8_t seq() const { return buf_[1]; }
  const uint8_t* payload() const { return buf_ + 2; }
  uint16_t len() const { return static_cast<uint16_t>(n_ - 4); }  // payload bytes

  // Frames dropped for any reason (wraps).
  uint16_t bad_frames() const {
    return static_cast<uint16_t>(crc_errors + cobs_errors + overflows + runts);
  }

  // Counters (wrap at 2^16).
  uint16_t frames;
  uint16_t crc_errors;
  uint16_t cobs_errors;
  uint16_t overflows;  // "oversize" on the host side
  uint16_t runts;

 private:
  uint8_t buf_[proto::MAX_FRAME];
  uint16_t n_;         // decoded bytes in buf_
  uint16_t in_;        // encoded bytes since the last delimiter
  uint8_t remaining_;  // data bytes left in the current COBS block (0: next is a code byte)
  bool zero_pending_;  // the current block ends with an implicit 0x00 (code < 0xFF)
  bool skipping_;      // oversize: drop until the next delimiter
  bool ready_;         // a good frame is in buf_
};

}  // namespace fivebar

#endif  // FIVEBAR_FRAMING_H
