// Frame encoder and resynchronising parser of the falcon-twin serial protocol (PROTOCOL.md).
#include "protocol.h"

#include <string.h>

#ifdef __AVR__
#include <avr/pgmspace.h>
#define PROTO_PROGMEM PROGMEM
#define proto_read_u16(p) pgm_read_word(p)
#else
#define PROTO_PROGMEM
#define proto_read_u16(p) (*(p))
#endif

namespace proto {

// CRC-16/CCITT-FALSE a byte at a time: kCrcTable[x] is the register after shifting the byte
// x through the polynomial 0x1021 (MSB first). 512 bytes, in flash on the AVR (LPM reads
// it): about 12 cycles a byte there, against about 40 for the nibble table and 120 for the
// bit loop. tests/test_core.cpp checks it against the bitwise definition.
static const uint16_t kCrcTable[256] PROTO_PROGMEM = {
    0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50A5, 0x60C6, 0x70E7,
    0x8108, 0x9129, 0xA14A, 0xB16B, 0xC18C, 0xD1AD, 0xE1CE, 0xF1EF,
    0x1231, 0x0210, 0x3273, 0x2252, 0x52B5, 0x4294, 0x72F7, 0x62D6,
    0x9339, 0x8318, 0xB37B, 0xA35A, 0xD3BD, 0xC39C, 0xF3FF, 0xE3DE,
    0x2462, 0x3443, 0x0420, 0x1401, 0x64E6, 0x74C7, 0x44A4, 0x5485,
    0xA56A, 0xB54B, 0x8528, 0x9509, 0xE5EE, 0xF5CF, 0xC5AC, 0xD58D,
    0x3653, 0x2672, 0x1611, 0x0630, 0x76D7, 0x66F6, 0x5695, 0x46B4,
    0xB75B, 0xA77A, 0x9719, 0x8738, 0xF7DF, 0xE7FE, 0xD79D, 0xC7BC,
    0x48C4, 0x58E5, 0x6886, 0x78A7, 0x0840, 0x1861, 0x2802, 0x3823,
    0xC9CC, 0xD9ED, 0xE98E, 0xF9AF, 0x8948, 0x9969, 0xA90A, 0xB92B,
    0x5AF5, 0x4AD4, 0x7AB7, 0x6A96, 0x1A71, 0x0A50, 0x3A33, 0x2A12,
    0xDBFD, 0xCBDC, 0xFBBF, 0xEB9E, 0x9B79, 0x8B58, 0xBB3B, 0xAB1A,
    0x6CA6, 0x7C87, 0x4CE4, 0x5CC5, 0x2C22, 0x3C03, 0x0C60, 0x1C41,
    0xEDAE, 0xFD8F, 0xCDEC, 0xDDCD, 0xAD2A, 0xBD0B, 0x8D68, 0x9D49,
    0x7E97, 0x6EB6, 0x5ED5, 0x4EF4, 0x3E13, 0x2E32, 0x1E51, 0x0E70,
    0xFF9F, 0xEFBE, 0xDFDD, 0xCFFC, 0xBF1B, 0xAF3A, 0x9F59, 0x8F78,
    0x9188, 0x81A9, 0xB1CA, 0xA1EB, 0xD10C, 0xC12D, 0xF14E, 0xE16F,
    0x1080, 0x00A1, 0x30C2, 0x20E3, 0x5004, 0x4025, 0x7046, 0x6067,
    0x83B9, 0x9398, 0xA3FB, 0xB3DA, 0xC33D, 0xD31C, 0xE37F, 0xF35E,
    0x02B1, 0x1290, 0x22F3, 0x32D2, 0x4235, 0x5214, 0x6277, 0x7256,
    0xB5EA, 0xA5CB, 0x95A8, 0x8589, 0xF56E, 0xE54F, 0xD52C, 0xC50D,
    0x34E2, 0x24C3, 0x14A0, 0x0481, 0x7466, 0x6447, 0x5424, 0x4405,
    0xA7DB, 0xB7FA, 0x8799, 0x97B8, 0xE75F, 0xF77E, 0xC71D, 0xD73C,
    0x26D3, 0x36F2, 0x0691, 0x16B0, 0x6657, 0x7676, 0x4615, 0x5634,
    0xD94C, 0xC96D, 0xF90E, 0xE92F, 0x99C8, 0x89E9, 0xB98A, 0xA9AB,
    0x5844, 0x4865, 0x7806, 0x6827, 0x18C0, 0x08E1, 0x3882, 0x28A3,
    0xCB7D, 0xDB5C, 0xEB3F, 0xFB1E, 0x8BF9, 0x9BD8, 0xABBB, 0xBB9A,
    0x4A75, 0x5A54, 0x6A37, 0x7A16, 0x0AF1, 0x1AD0, 0x2AB3, 0x3A92,
    0xFD2E, 0xED0F, 0xDD6C, 0xCD4D, 0xBDAA, 0xAD8B, 0x9DE8, 0x8DC9,
    0x7C26, 0x6C07, 0x5C64, 0x4C45, 0x3CA2, 0x2C83, 0x1CE0, 0x0CC1,
    0xEF1F, 0xFF3E, 0xCF5D, 0xDF7C, 0xAF9B, 0xBFBA, 0x8FD9, 0x9FF8,
    0x6E17, 0x7E36, 0x4E55, 0x5E74, 0x2E93, 0x3EB2, 0x0ED1, 0x1EF0,
};

uint16_t crc16(const uint8_t* data, size_t n, uint16_t crc) {
  for (size_t i = 0; i < n; ++i)
    crc = (uint16_t)((crc << 8) ^ proto_read_u16(&kCrcTable[((crc >> 8) ^ data[i]) & 0xFF]));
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
    : handler_(handler), ctx_(ctx), timeout_us_(timeout_us), last_us_(0), last_units_(0) {
  memset(&counters_, 0, sizeof counters_);
  reset();
}

void Parser::reset() {
  n_ = 0;
  q_head_ = 0;
  q_len_ = 0;
}

void Parser::poll(uint32_t now_us) {
  if (n_ != 0 && q_len_ == 0 && (uint32_t)(now_us - last_us_) > timeout_us_) {
    // A partial frame went stale: truncated. Its bytes are old, so they are not re-scanned.
    if (n_ >= 2) {
      ++counters_.timeouts;
    } else {
      ++counters_.dropped_bytes;  // a lone SYNC0
    }
    n_ = 0;
  }
}

void Parser::push(uint8_t byte, uint32_t now_us) {
  poll(now_us);
  last_us_ = now_us;
  // Callers push only when !pending(): the queue is empty, the byte is its only entry.
  q_head_ = 0;
  queue_[0] = byte;
  q_len_ = 1;
}

bool Parser::run(uint16_t budget) {
  uint16_t units = 0;
  while (q_len_ > 0 && units < budget) {
    uint8_t b = queue_[q_head_++];
    --q_len_;
    units = (uint16_t)(units + step(b));
  }
  last_units_ = units;
  return q_len_ == 0;
}

void Parser::feed(uint8_t byte, uint32_t now_us) {
  push(byte, now_us);
  while (!run(0xFFFF)) {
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

uint8_t Parser::step(uint8_t b) {
  if (n_ == 0) {
    if (b == PROTO_SYNC0) {
      buf_[n_++] = b;
    } else {
      ++counters_.dropped_bytes;
    }
    return 1;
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
    return 1;
  }
  buf_[n_++] = b;
  if (n_ == 3 && b > PROTO_MAX_PAYLOAD) {
    ++counters_.length_errors;
    fail();
    return 5;
  }
  if (n_ < PROTO_OVERHEAD) return 1;
  if (n_ < (uint8_t)(PROTO_OVERHEAD + buf_[2])) return 1;
  return finish();
}

uint8_t Parser::bulk_done(uint8_t n, uint32_t now_us) {
  // As n pushes: bulk_need() checked the partial frame is not stale at now_us, and no byte
  // before the last is checked (n == the bytes missing completes the frame).
  last_us_ = now_us;
  n_ = (uint8_t)(n_ + n);
  if (n_ < (uint8_t)(PROTO_OVERHEAD + buf_[2])) return 1;
  return finish();
}

uint8_t Parser::finish() {
  uint8_t len = buf_[2];
  uint16_t want = get_u16(buf_ + PROTO_HEADER_SIZE + len);
  uint8_t units = (uint8_t)(1 + ((len + 3) >> 2));
  if (crc16(buf_ + 2, (size_t)len + 3) != want) {
    ++counters_.crc_errors;
    fail();
    return (uint8_t)(units + 4);
  }
  ++counters_.frames_ok;
  frame_.type = buf_[3];
  frame_.seq = buf_[4];
  frame_.len = len;
  if (len) memcpy(frame_.payload, buf_ + PROTO_HEADER_SIZE, len);
  n_ = 0;
  if (handler_) handler_(frame_, ctx_);
  return units;
}

}  // namespace proto
