// Binary serial protocol of the falcon-twin firmware: constants, CRC, frame encoder, parser.
//
// The single source of truth for every number of the wire format; falcon_twin/protocol.py
// mirrors the PROTO_* macros below and tests/test_protocol.py checks that both agree by
// parsing this file. Spec: firmware/PROTOCOL.md. Portable C++11: no Arduino header.
#pragma once

#include <stddef.h>
#include <stdint.h>

// ---- versions ---------------------------------------------------------------------------
#define PROTO_VERSION 2  // PROTOCOL.md, "Changes in version 2"
#define PROTO_FW_MAJOR 0
#define PROTO_FW_MINOR 1
#define PROTO_FW_PATCH 0

// ---- framing: SYNC0 SYNC1 LEN TYPE SEQ PAYLOAD[LEN] CRC_LO CRC_HI --------------------------
#define PROTO_SYNC0 0xA5
#define PROTO_SYNC1 0x5A
#define PROTO_HEADER_SIZE 5   // SYNC0 SYNC1 LEN TYPE SEQ
#define PROTO_OVERHEAD 7      // header + 2 CRC bytes
#define PROTO_MAX_PAYLOAD 48
#define PROTO_CRC_INIT 0xFFFF  // CRC-16/CCITT-FALSE over LEN TYPE SEQ PAYLOAD
#define PROTO_CRC_POLY 0x1021
#define PROTO_INTERBYTE_TIMEOUT_US 20000  // a frame idle this long mid-way is dropped
#define PROTO_PARSE_BUDGET 32  // parser work units per bounded call (a step 1, a CRC byte 1/4)
#define PROTO_N_MOTORS 3

// ---- messages, PC -> board (0x01..0x7F) ---------------------------------------------------
#define PROTO_MSG_HELLO_REQ 0x01     // empty; board answers HELLO
#define PROTO_MSG_SET_MODE 0x02      // u8 mode
#define PROTO_MSG_SET_VELOCITY 0x03  // f32 x3, counts/s
#define PROTO_MSG_SET_PWM 0x04       // i16 x3, -255..255 (sign = direction)
#define PROTO_MSG_SET_GAINS 0x05     // u8 motor mask, f32 kp ki kd kff
#define PROTO_MSG_HOME 0x06          // u8 motor mask, f32 speed (counts/s, signed), u16 timeout ms
#define PROTO_MSG_SET_CONFIG 0x07    // u16 watchdog ms, u16 telemetry 0.1 ms, u16 rest ms
#define PROTO_MSG_CLEAR_FAULTS 0x08  // empty
#define PROTO_MSG_PING 0x09          // u32 token; board answers PONG
#define PROTO_MSG_GET_COUNTERS 0x0A  // empty; board answers COUNTERS
#define PROTO_MSG_HANG_FOR_TEST 0x7E  // test builds only (FALCON_TEST_HOOKS): hang the loop

// ---- messages, board -> PC (0x81..0xFF) ---------------------------------------------------
#define PROTO_MSG_HELLO 0x81
#define PROTO_MSG_TELEMETRY 0x82
#define PROTO_MSG_ACK 0x83       // u8 acked seq, u8 acked type, u8 result
#define PROTO_MSG_PONG 0x84      // u32 token, u32 board time us
#define PROTO_MSG_COUNTERS 0x85

// ---- payload sizes (a frame whose LEN differs for its TYPE is rejected) --------------------
#define PROTO_LEN_HELLO_REQ 0
#define PROTO_LEN_SET_MODE 1
#define PROTO_LEN_SET_VELOCITY 12
#define PROTO_LEN_SET_PWM 6
#define PROTO_LEN_SET_GAINS 17
#define PROTO_LEN_HOME 7
#define PROTO_LEN_SET_CONFIG 6
#define PROTO_LEN_CLEAR_FAULTS 0
#define PROTO_LEN_PING 4
#define PROTO_LEN_GET_COUNTERS 0
#define PROTO_LEN_HANG_FOR_TEST 0
#define PROTO_LEN_HELLO 17
#define PROTO_LEN_TELEMETRY 28
#define PROTO_LEN_ACK 3
#define PROTO_LEN_PONG 8
#define PROTO_LEN_COUNTERS 48

// ---- modes ------------------------------------------------------------------------------
#define PROTO_MODE_IDLE 0      // motors off
#define PROTO_MODE_PWM 1       // raw duty from SET_PWM (identification runs)
#define PROTO_MODE_VELOCITY 2  // on-board velocity PID tracks SET_VELOCITY
#define PROTO_MODE_HOMING 3    // entered by HOME only, back to IDLE when done

// ---- ACK result codes -------------------------------------------------------------------
#define PROTO_ACK_OK 0
#define PROTO_ACK_BAD_MODE 1     // setpoint for another mode, or unknown mode
#define PROTO_ACK_BAD_VALUE 2    // out of range or not finite; nothing applied
#define PROTO_ACK_FAULTED 3      // a fault is latched: CLEAR_FAULTS first
#define PROTO_ACK_BAD_LENGTH 4   // valid CRC but wrong payload length for the type
#define PROTO_ACK_UNKNOWN 5      // valid CRC but unknown type

// ---- status bits (u16) ------------------------------------------------------------------
#define PROTO_STATUS_HOMED0 0x0001
#define PROTO_STATUS_HOMED1 0x0002
#define PROTO_STATUS_HOMED2 0x0004
#define PROTO_STATUS_HOMING 0x0008
#define PROTO_STATUS_SENSOR0 0x0010
#define PROTO_STATUS_SENSOR1 0x0020
#define PROTO_STATUS_SENSOR2 0x0040
#define PROTO_STATUS_HOLD0 0x0100  // a direction change waits for the motor to rest
#define PROTO_STATUS_HOLD1 0x0200
#define PROTO_STATUS_HOLD2 0x0400

// ---- fault bits (u8, latched until CLEAR_FAULTS) ------------------------------------------
#define PROTO_FAULT_WATCHDOG 0x01      // no valid frame for watchdog ms while driving
#define PROTO_FAULT_HOME_TIMEOUT 0x02  // a homing sensor was not reached in time
#define PROTO_FAULT_WDT_RESET 0x04     // the last reset was the AVR hardware watchdog

// ---- encoder modes (HELLO offset 14; offset 15 carries the counts per motor turn) ----------
#define PROTO_ENCODER_SINGLE 0      // one channel, rising edges, direction latched (320/turn)
#define PROTO_ENCODER_QUADRATURE 1  // channels A and B, x2 decoding (640/turn)

// ---- defaults ---------------------------------------------------------------------------
#define PROTO_DEFAULT_WATCHDOG_MS 100
#define PROTO_MIN_WATCHDOG_MS 10
#define PROTO_MAX_WATCHDOG_MS 500  // SET_CONFIG refuses a longer link watchdog (BAD_VALUE)
#define PROTO_DEFAULT_TELEMETRY_MS 10
#define PROTO_TELEMETRY_UNIT_US 100  // SET_CONFIG's telemetry period unit (0.1 ms)
#define PROTO_MAX_TELEMETRY_UNITS 60000  // 6 s; the shortest is 2 (0.2 ms), 0 is off
#define PROTO_DEFAULT_REST_MS 30
#define PROTO_CONTROL_PERIOD_US 2000
#define PROTO_PWM_MAX 255
#define PROTO_MAX_VELOCITY 100000.0f  // counts/s accepted by SET_VELOCITY and HOME

namespace proto {

uint16_t crc16(const uint8_t* data, size_t n, uint16_t crc = PROTO_CRC_INIT);

// Writes one frame into out (room for PROTO_OVERHEAD + len bytes); returns its size, or 0
// when len > PROTO_MAX_PAYLOAD.
size_t encode_frame(uint8_t* out, uint8_t type, uint8_t seq, const uint8_t* payload,
                    uint8_t len);

struct Frame {
  uint8_t type;
  uint8_t seq;
  uint8_t len;
  uint8_t payload[PROTO_MAX_PAYLOAD];
};

struct ParserCounters {
  uint32_t frames_ok;
  uint32_t dropped_bytes;  // bytes skipped while hunting for SYNC0 SYNC1
  uint16_t crc_errors;
  uint16_t length_errors;  // LEN > PROTO_MAX_PAYLOAD
  uint16_t timeouts;       // truncated frames, dropped after PROTO_INTERBYTE_TIMEOUT_US
};

typedef void (*FrameHandler)(const Frame& frame, void* ctx);

// Byte-wise frame parser. Never acts on a corrupt frame: a CRC or length error drops the
// frame's first byte and re-scans the rest, so a valid frame hidden behind garbage or a
// truncated frame is still found. Times are microseconds from any wrapping u32 clock.
//
// Bounded work: one byte can trigger a cascade of re-scans (SYNC-dense garbage: a failed
// 48-byte candidate hands back 54 bytes, candidates nested in them fail in turn; a few
// hundred steps and CRC bytes). `push` + `run(budget)` do that work in slices of at most
// `budget` units (a step is 1 unit, a checked CRC byte 1/4, a re-scan hand-back 4) plus one
// step, so the firmware's loop can stop between slices when its control tick is due; the
// frames and counters are the same as with `feed` (the order of the bytes is kept).
class Parser {
 public:
  Parser(FrameHandler handler, void* ctx, uint32_t timeout_us = PROTO_INTERBYTE_TIMEOUT_US);
  void feed(uint8_t byte, uint32_t now_us);  // push + run until done
  // Takes one new byte without working on it; only when !pending().
  void push(uint8_t byte, uint32_t now_us);
  // Works through pushed and re-scanned bytes, at most `budget` units (plus one step);
  // returns true when nothing is left (!pending()).
  bool run(uint16_t budget);
  bool pending() const { return q_len_ != 0; }
  // Fast path for the rest of a frame whose LEN is in: the number of bytes still missing
  // (0 when no frame is partly in, a re-scan is pending, or the partial frame is stale at
  // now_us). The caller copies up to that many received bytes to bulk_dst() and calls
  // bulk_done(n, now_us): the same frames and counters as pushing them one by one (bytes
  // after LEN are only stored until the last one, whose CRC check is the same `finish`).
  // Returns its work units, as run() counts them.
  uint8_t bulk_need(uint32_t now_us) const {
    if (q_len_ != 0 || n_ < 3 || (uint32_t)(now_us - last_us_) > timeout_us_) return 0;
    return (uint8_t)(PROTO_OVERHEAD + buf_[2] - n_);
  }
  uint8_t* bulk_dst() { return buf_ + n_; }
  uint8_t bulk_done(uint8_t n, uint32_t now_us);
  void poll(uint32_t now_us);  // drops a stale partial frame (counted as a timeout)
  void reset();
  const ParserCounters& counters() const { return counters_; }
  bool idle() const { return n_ == 0 && q_len_ == 0; }
  uint16_t last_run_units() const { return last_units_; }  // work of the latest run()

 private:
  enum { BUF = PROTO_OVERHEAD + PROTO_MAX_PAYLOAD };
  uint8_t step(uint8_t byte);  // returns its work units
  void fail();  // drop buf_[0], re-scan the rest
  uint8_t finish();  // the frame's last byte is in: check the CRC, deliver or fail
  FrameHandler handler_;
  void* ctx_;
  uint32_t timeout_us_;
  uint32_t last_us_;
  uint8_t buf_[BUF];
  uint8_t n_;  // bytes in buf_
  uint8_t queue_[2 * BUF];
  uint8_t q_head_, q_len_;
  uint16_t last_units_;
  ParserCounters counters_;
  Frame frame_;
};

// Little-endian field access.
inline void put_u16(uint8_t* p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
inline void put_u32(uint8_t* p, uint32_t v) {
  p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
inline uint16_t get_u16(const uint8_t* p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
inline uint32_t get_u32(const uint8_t* p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
void put_f32(uint8_t* p, float v);
float get_f32(const uint8_t* p);

}  // namespace proto
