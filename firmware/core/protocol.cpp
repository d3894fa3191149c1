// Frame encoder and resynchronising parser of the falcon-twin serial protocol (PROTOCOL.md).
#include "protocol.h"

#include <string.h>

namespace proto {

// CRC-16/CCITT-FALSE a nibble at a time: kNibble[n] is the CRC register after shifting
// the 4 bits n through the polynomial 0x1021. 32 bytes of table, about 4x faster than the
// bitwise loop on the AVR.
static const uint16_t kNibble[16] = {
    0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50A5, 0x60C6, 0x70E7,
    0x8108, 0x9129, 0xA14A, 0xB16B, 0xC18C, 0xD1AD, 0xE1CE, 0xF1EF};

uint16_t crc16(const uint8_t* data, size_t n, uint16_t crc) {
  for (size_t i = 0; i < n; ++i) {
    uint8_t b = data[i];
    crc = (uint16_t)((crc << 4) ^ kNibble[((crc >> 12) ^ (b >> 4)) & 0x0F]);
    crc = (uint16_t)((crc << 4) ^ kNibble[((crc >> 12) ^ (b & 0x0F)) & 0x0F]);
  }
  return crc;
}

size_t encode_frame(uint8_t* out, uint8_t type, uint8_t seq, const uint8_t* payload,
                    uint8_t len) {
  if (len > PROTO_MAX_PAYLOAD) return 0;
  out[0] = PROTO_SYNC0;
  out[1] = PROTO_SYNC1;
  out[2] = len;
  out[3] = type;
  out[4] = seq;
  if (len) memcpy(out + PROTO_HEADER_SIZE, payload, len);
  uint16_t crc = crc16(out + 2, (size_t)len + 3);
  put_u16(out + PROTO_HEADER_SIZE + len, crc);
  return (size_t)PROTO_OVERHEAD + len;
}

void put_f32(uint8_t* p, float v) {
  uint32_t u;
  memcpy(&u, &v, 4);
  put_u32(p, u);
}

float get_f32(const uint8_t* p) {
  uint32_t u = get_u32(p);
  float v;
  memcpy(&v, &u, 4);
  return v;
}

Parser::Parser(FrameHandler handler, void* ctx, uint32_t timeout_us)
    : handler_(handler), ctx_(ctx), timeout_us_(timeout_us), last_us_(0) {
  memset(&counters_, 0, sizeof counters_);
  reset();
}

void Parser::reset() {
  n_ = 0;
  q_head_ = 0;
  q_len_ = 0;
}

void Parser::poll(uint32_t now_us) {
  if (n_ != 0 && (uint32_t)(now_us - last_us_) > timeout_us_) {
    // A partial frame went stale: truncated. Its bytes are old, so they are not re-scanned.
    if (n_ >= 2) {
      ++counters_.timeouts;
    } else {
      ++counters_.dropped_bytes;  // a lone SYNC0
    }
    n_ = 0;
  }
}

void Parser::feed(uint8_t byte, uint32_t now_us) {
  poll(now_us);
  last_us_ = now_us;
  q_head_ = 0;
  q_len_ = 0;
  step(byte);
  // Bytes a failed frame handed back for re-scanning (the rare path).
  while (q_len_ > 0) {
    uint8_t b = queue_[q_head_++];
    --q_len_;
    step(b);
  }
}

void Parser::fail() {
  // Drop buf_[0] (a SYNC0 that did not start a good frame); re-scan buf_[1..n_) before the
  // queued bytes. Each failure shortens the input by at least one byte, so this terminates.
  // Bytes are only moved between buf_ and queue_, never added: n_ + q_len_ <= BUF + 1.
  uint8_t rest = (uint8_t)(n_ - 1);
  memmove(queue_ + rest, queue_ + q_head_, q_len_);
  memcpy(queue_, buf_ + 1, rest);
  q_len_ = (uint8_t)(q_len_ + rest);
  q_head_ = 0;
  n_ = 0;
}

void Parser::step(uint8_t b) {
  if (n_ == 0) {
    if (b == PROTO_SYNC0) {
      buf_[n_++] = b;
    } else {
      ++counters_.dropped_bytes;
    }
    return;
  }
  if (n_ == 1) {
    if (b == PROTO_SYNC1) {
      buf_[n_++] = b;
    } else if (b == PROTO_SYNC0) {
      ++counters_.dropped_bytes;  // the earlier SYNC0 was noise; this one may start a frame
    } else {
      counters_.dropped_bytes += 2;
      n_ = 0;
    }
    return;
  }
  buf_[n_++] = b;
  if (n_ == 3 && b > PROTO_MAX_PAYLOAD) {
    ++counters_.length_errors;
    fail();
    return;
  }
  if (n_ < PROTO_OVERHEAD) return;
  uint8_t len = buf_[2];
  if (n_ < (uint8_t)(PROTO_OVERHEAD + len)) return;
  uint16_t want = get_u16(buf_ + PROTO_HEADER_SIZE + len);
  if (crc16(buf_ + 2, (size_t)len + 3) != want) {
    ++counters_.crc_errors;
    fail();
    return;
  }
  ++counters_.frames_ok;
  frame_.type = buf_[3];
  frame_.seq = buf_[4];
  frame_.len = len;
  if (len) memcpy(frame_.payload, buf_ + PROTO_HEADER_SIZE, len);
  n_ = 0;
  if (handler_) handler_(frame_, ctx_);
}

}  // namespace proto
