// Native unit tests of the portable core (doctest), built with ASan + UBSan by `make test`.
#define DOCTEST_CONFIG_IMPLEMENT_WITH_MAIN
#include <doctest/doctest.h>

#include <string.h>

#include <cmath>
#include <string>
#include <vector>

#include "core/controller.h"
#include "core/encoder.h"
#include "core/pid.h"
#include "core/protocol.h"
#include "core/reset_cause.h"
#include "avr/pins.h"
#include "fake_hal.h"

namespace {

std::vector<uint8_t> frame(uint8_t type, uint8_t seq, const std::vector<uint8_t>& payload) {
  std::vector<uint8_t> out(PROTO_OVERHEAD + payload.size());
  size_t n = proto::encode_frame(out.data(), type, seq, payload.data(), (uint8_t)payload.size());
  REQUIRE(n == out.size());
  return out;
}

struct Collect {
  std::vector<proto::Frame> frames;
  static void cb(const proto::Frame& f, void* ctx) { static_cast<Collect*>(ctx)->frames.push_back(f); }
};

void feed(proto::Parser& p, const std::vector<uint8_t>& bytes, uint32_t t = 0) {
  for (uint8_t b : bytes) p.feed(b, t);
}

std::vector<uint8_t> pwm_payload(int16_t a, int16_t b, int16_t c) {
  std::vector<uint8_t> p(6);
  proto::put_u16(&p[0], (uint16_t)a);
  proto::put_u16(&p[2], (uint16_t)b);
  proto::put_u16(&p[4], (uint16_t)c);
  return p;
}

// The receive-error total a telemetry frame carries.
unsigned telemetry_rx_errors(const proto::Frame& f) { return f.payload[27]; }

// HOME with mask 0: keeps a homing in progress alive (feeds the link watchdog)
std::vector<uint8_t> home_keepalive() { return std::vector<uint8_t>(PROTO_LEN_HOME, 0); }

std::vector<uint8_t> config_payload(uint16_t watchdog_ms, uint16_t telemetry, uint16_t rest_ms) {
  std::vector<uint8_t> p(PROTO_LEN_SET_CONFIG, 0);
  proto::put_u16(&p[0], watchdog_ms);
  proto::put_u16(&p[2], telemetry);
  proto::put_u16(&p[4], rest_ms);
  return p;
}

std::vector<uint8_t> vel_payload(float a, float b, float c) {
  std::vector<uint8_t> p(12);
  proto::put_f32(&p[0], a);
  proto::put_f32(&p[4], b);
  proto::put_f32(&p[8], c);
  return p;
}

// Decodes every frame the fake board sent so far (and clears the TX buffer).
std::vector<proto::Frame> sent() {
  Collect c;
  proto::Parser p(&Collect::cb, &c);
  feed(p, board.tx);
  board.tx.clear();
  return c.frames;
}

struct Rig {
  Controller ctrl;
  uint32_t t = 1000;
  uint8_t seq = 0;
  Rig() {
    board.reset();
    ctrl.begin(t, 0x01);
  }
  void send(uint8_t type, const std::vector<uint8_t>& payload) {
    for (uint8_t b : frame(type, seq++, payload)) ctrl.on_byte(b, t);
  }
  void send_raw(const std::vector<uint8_t>& bytes) {
    for (uint8_t b : bytes) ctrl.on_byte(b, t);
  }
  void run(uint32_t us, uint32_t step = 500) {
    for (uint32_t k = 0; k < us; k += step) {
      t += step;
      ctrl.poll(t);
    }
  }
};

}  // namespace

TEST_CASE("crc16 is CRC-16/CCITT-FALSE") {
  const char* s = "123456789";
  CHECK(proto::crc16((const uint8_t*)s, 9) == 0x29B1);
  // the nibble table agrees with the bitwise definition on every two-byte input
  for (unsigned v = 0; v < 65536; v += 7) {
    uint8_t d[2] = {(uint8_t)v, (uint8_t)(v >> 8)};
    uint16_t crc = PROTO_CRC_INIT;
    for (uint8_t x : d) {
      crc ^= (uint16_t)x << 8;
      for (int b = 0; b < 8; ++b) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ PROTO_CRC_POLY) : (uint16_t)(crc << 1);
    }
    REQUIRE(proto::crc16(d, 2) == crc);
  }
}

TEST_CASE("little-endian helpers round-trip") {
  uint8_t b[4];
  proto::put_u32(b, 0x12345678u);
  CHECK(b[0] == 0x78);
  CHECK(proto::get_u32(b) == 0x12345678u);
  proto::put_f32(b, -1.5f);
  CHECK(proto::get_f32(b) == -1.5f);
}

TEST_CASE("encode then parse gives the frame back") {
  Collect c;
  proto::Parser p(&Collect::cb, &c);
  std::vector<uint8_t> payload = {1, 2, 3, PROTO_SYNC0, PROTO_SYNC1, 0xFF};
  feed(p, frame(0x42, 7, payload));
  REQUIRE(c.frames.size() == 1);
  CHECK(c.frames[0].type == 0x42);
  CHECK(c.frames[0].seq == 7);
  CHECK(c.frames[0].len == payload.size());
  CHECK(memcmp(c.frames[0].payload, payload.data(), payload.size()) == 0);
  CHECK(p.counters().frames_ok == 1);
  CHECK(p.idle());
}

TEST_CASE("encode_frame refuses a payload above the maximum") {
  uint8_t out[PROTO_OVERHEAD + PROTO_MAX_PAYLOAD + 1];
  uint8_t payload[PROTO_MAX_PAYLOAD + 1] = {0};
  CHECK(proto::encode_frame(out, 1, 0, payload, PROTO_MAX_PAYLOAD + 1) == 0);
  CHECK(proto::encode_frame(out, 1, 0, payload, PROTO_MAX_PAYLOAD) == PROTO_OVERHEAD + PROTO_MAX_PAYLOAD);
}

TEST_CASE("garbage before a frame is dropped and counted") {
  Collect c;
  proto::Parser p(&Collect::cb, &c);
  std::vector<uint8_t> bytes = {0x00, 0x11, PROTO_SYNC0, 0x22, PROTO_SYNC0, PROTO_SYNC0};
  std::vector<uint8_t> f = frame(3, 1, {9, 9});
  bytes.insert(bytes.end(), f.begin(), f.end());
  feed(p, bytes);
  REQUIRE(c.frames.size() == 1);
  CHECK(c.frames[0].type == 3);
  CHECK(p.counters().dropped_bytes == 6);
}

TEST_CASE("every single-bit flip of a frame is rejected") {
  std::vector<uint8_t> good = frame(PROTO_MSG_SET_PWM, 5, pwm_payload(100, -100, 7));
  for (size_t byte = 0; byte < good.size(); ++byte) {
    for (int bit = 0; bit < 8; ++bit) {
      Collect c;
      proto::Parser p(&Collect::cb, &c);
      std::vector<uint8_t> bad = good;
      bad[byte] ^= (uint8_t)(1 << bit);
      feed(p, bad, 0);
      p.poll(1000000);  // flush a frame that now waits for bytes that never come
      CAPTURE(byte);
      CAPTURE(bit);
      CHECK(c.frames.empty());
      const proto::ParserCounters& k = p.counters();
      CHECK(k.crc_errors + k.length_errors + k.timeouts + k.dropped_bytes > 0);
    }
  }
}

TEST_CASE("a truncated frame followed by a good one: the good one is found") {
  Collect c;
  proto::Parser p(&Collect::cb, &c);
  std::vector<uint8_t> a = frame(PROTO_MSG_SET_PWM, 1, pwm_payload(1, 2, 3));
  a.resize(a.size() - 3);
  std::vector<uint8_t> b = frame(PROTO_MSG_PING, 2, {1, 2, 3, 4});
  a.insert(a.end(), b.begin(), b.end());
  feed(p, a);
  REQUIRE(c.frames.size() == 1);
  CHECK(c.frames[0].type == PROTO_MSG_PING);
  CHECK(p.counters().crc_errors == 1);
}

TEST_CASE("a stale partial frame times out and is counted") {
  Collect c;
  proto::Parser p(&Collect::cb, &c);
  std::vector<uint8_t> a = frame(PROTO_MSG_SET_PWM, 1, pwm_payload(1, 2, 3));
  a.resize(a.size() - 1);
  feed(p, a, 100);
  p.poll(100 + PROTO_INTERBYTE_TIMEOUT_US / 2);
  CHECK(p.counters().timeouts == 0);
  p.poll(101 + PROTO_INTERBYTE_TIMEOUT_US);
  CHECK(p.counters().timeouts == 1);
  CHECK(p.idle());
  feed(p, frame(PROTO_MSG_PING, 2, {1, 2, 3, 4}), 200000);
  CHECK(c.frames.size() == 1);
}

TEST_CASE("a length above the maximum is a length error and the parser resyncs") {
  Collect c;
  proto::Parser p(&Collect::cb, &c);
  std::vector<uint8_t> bytes = {PROTO_SYNC0, PROTO_SYNC1, PROTO_MAX_PAYLOAD + 1};
  std::vector<uint8_t> f = frame(1, 0, {});
  bytes.insert(bytes.end(), f.begin(), f.end());
  feed(p, bytes);
  CHECK(p.counters().length_errors == 1);
  CHECK(c.frames.size() == 1);
}

TEST_CASE("rising edges are counted in the latched direction") {
  volatile int32_t counts[3] = {0, 0, 0};
  volatile int8_t dir[3] = {1, -1, 1};
  enc::count_rising_edges(0x00, 0x07, dir, counts);  // all rise
  enc::count_rising_edges(0x07, 0x02, dir, counts);  // falls only
  enc::count_rising_edges(0x02, 0x03, dir, counts);  // encoder 0 rises
  CHECK(counts[0] == 2);
  CHECK(counts[1] == -1);
  CHECK(counts[2] == 1);
}

// Channel levels at `phase` slot pitches, the emulators' convention (firmware/sim/board_pins.h):
// A high over [0, 1/2) of each pitch, B over [1/4, 3/4).
static uint8_t level_a(double phase) { return (phase - std::floor(phase)) < 0.5 ? 1 : 0; }
static uint8_t level_b(double phase) { return level_a(phase - 0.25); }

TEST_CASE("x2 quadrature: every A edge counts, the direction from A xor B, through reversals") {
  // three encoders walk a path in eighth-pitch steps (forward, reversals mid-slot, backward)
  // and the count must equal the A edges crossed, signed, at every step.
  volatile int32_t counts[3] = {0, 0, 0};
  double phase[3] = {0.1, 0.3, 0.7};
  const int path[] = {+9, -3, +1, -12, +20, -1, +1, -25};  // eighth pitches per leg
  int32_t truth[3] = {0, 0, 0};
  uint8_t prev = 0;
  for (int i = 0; i < 3; ++i) prev |= (uint8_t)(level_a(phase[i]) << i);
  for (int leg = 0; leg < 8; ++leg) {
    for (int k = 0; k < (path[leg] > 0 ? path[leg] : -path[leg]); ++k) {
      uint8_t a = 0, b = 0;
      for (int i = 0; i < 3; ++i) {
        double step = (path[leg] > 0 ? 1 : -1) * (0.125 + 0.01 * i);  // the legs out of phase
        double before = phase[i];
        phase[i] += step;
        // A edges at whole and half pitches
        truth[i] += (int32_t)(std::floor(2 * phase[i]) - std::floor(2 * before));
        a |= (uint8_t)(level_a(phase[i]) << i);
        b |= (uint8_t)(level_b(phase[i]) << i);
      }
      enc::count_x2(prev, a, b, counts);
      prev = a;
      for (int i = 0; i < 3; ++i) REQUIRE(counts[i] == truth[i]);
    }
  }
  CHECK(truth[0] != 0);
  // 640 counts per motor turn in the quadrature build: two per slot
  CHECK(enc::kSlotsPerTurn == 320);
  CHECK(enc::kCountsPerTurn == (FALCON_ENCODER_QUADRATURE ? 640 : 320));
}

TEST_CASE("x2 quadrature: B read later than a quarter pitch after the A edge miscounts") {
  // why the budget in firmware/README.md asks for the B sample within a quarter slot
  volatile int32_t counts[3] = {0, 0, 0};
  // forward: A rises at phase 0 with B low -> +1
  enc::count_x2(0x00, 0x01, 0x00, counts);
  CHECK(counts[0] == 1);
  // forward again, but B already rose (read at phase > 1/4): counted backward
  enc::count_x2(0x00, 0x01, 0x01, counts);
  CHECK(counts[0] == 0);
  // a channel that did not change never counts, whatever B does
  enc::count_x2(0x01, 0x01, 0x07, counts);
  CHECK(counts[0] == 0);
  CHECK(counts[1] == 0);
  CHECK(counts[2] == 0);
}

TEST_CASE("the direction latch holds a reversal until the motor rests") {
  enc::DirectionLatch latch;
  const uint32_t rest = 30000;
  latch.reset(0, 0);
  CHECK(latch.apply(100, 0, 1000, rest) == 100);  // same direction: straight through
  CHECK(latch.dir() == 1);
  CHECK(latch.apply(-100, 5, 2000, rest) == 0);  // moving: reversal held
  CHECK(latch.holding());
  CHECK(latch.dir() == 1);
  CHECK(latch.apply(-100, 9, 20000, rest) == 0);  // still counting
  CHECK(latch.apply(-100, 9, 45000, rest) == 0);  // quiet for 25 ms only
  CHECK(latch.apply(-100, 9, 50001, rest) == -100);  // quiet 30 ms, output zero 48 ms
  CHECK(latch.dir() == -1);
  CHECK_FALSE(latch.holding());
}

TEST_CASE("the velocity estimator measures counts per second over its window") {
  enc::VelocityEstimator v;
  v.reset(0, 0);
  float last = 0;
  for (int k = 1; k <= 30; ++k) last = v.update(k * 4, (uint32_t)k * 2000);  // 2000 counts/s
  CHECK(last == doctest::Approx(2000.0f));
}

TEST_CASE("PID: integral removes the steady error, anti-windup bounds the integral") {
  ctl::Pid pid(ctl::Gains{0.5f, 2.0f, 0.0f, 0.0f}, 10.0f);
  // plant y = u (static), loop must converge to the setpoint
  float y = 0;
  for (int k = 0; k < 2000; ++k) y = pid.update(4.0f, y, 0.01f);
  CHECK(y == doctest::Approx(4.0f).epsilon(1e-3));
  pid.reset();
  for (int k = 0; k < 1000; ++k) pid.update(1000.0f, 0.0f, 0.01f);  // saturated
  CHECK(pid.integral() <= 10.0f + 1e-3f);
  float u = pid.update(-1.0f, 0.0f, 0.01f);  // reverses at once, not after unwinding
  CHECK(u < 10.0f);
}

TEST_CASE("controller: hello on boot, then idle with motors off") {
  Rig r;
  std::vector<proto::Frame> f = sent();
  REQUIRE(f.size() == 1);
  CHECK(f[0].type == PROTO_MSG_HELLO);
  CHECK(f[0].len == PROTO_LEN_HELLO);
  CHECK(f[0].payload[0] == PROTO_VERSION);
  // the encoder build: mode at 14, counts per motor turn at 15
  CHECK(f[0].payload[14] ==
        (FALCON_ENCODER_QUADRATURE ? PROTO_ENCODER_QUADRATURE : PROTO_ENCODER_SINGLE));
  CHECK(proto::get_u16(f[0].payload + 15) == (FALCON_ENCODER_QUADRATURE ? 640 : 320));
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  for (int i = 0; i < 3; ++i) CHECK(board.pwm[i] == 0);
}

TEST_CASE("controller: pwm mode drives the motors, telemetry reports it") {
  Rig r;
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});
  r.send(PROTO_MSG_SET_PWM, pwm_payload(120, -80, 255));
  r.run(20000);
  r.send(PROTO_MSG_SET_PWM, pwm_payload(120, -80, 255));
  r.run(4000);
  CHECK(board.pwm[0] == 120);
#if FALCON_ENCODER_QUADRATURE
  CHECK(board.pwm[1] == -80);  // quadrature: the channels give the direction, no latch
  CHECK((r.ctrl.status() & PROTO_STATUS_HOLD1) == 0);
#else
  CHECK(board.pwm[1] == 0);  // reversing a motor waits for rest (latched direction +1)
  CHECK((r.ctrl.status() & PROTO_STATUS_HOLD1) != 0);
#endif
  r.run(40000, 500);
  r.send(PROTO_MSG_SET_PWM, pwm_payload(120, -80, 255));
  r.run(4000);
  CHECK(board.pwm[1] == -80);
  // the single build counts in the latched direction; the quadrature build never sets it
  CHECK(board.dir[1] == (FALCON_ENCODER_QUADRATURE ? 1 : -1));
  CHECK(board.pwm[2] == 255);
  std::vector<proto::Frame> f = sent();
  int telemetry = 0;
  for (auto& x : f) {
    if (x.type == PROTO_MSG_TELEMETRY) {
      ++telemetry;
      CHECK(x.len == PROTO_LEN_TELEMETRY);
    }
  }
  CHECK(telemetry >= 5);
}

TEST_CASE("controller: corrupt and truncated frames are counted and never executed") {
  Rig r;
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});
  std::vector<uint8_t> good = frame(PROTO_MSG_SET_PWM, 50, pwm_payload(200, 200, 200));
  for (size_t byte = 2; byte < good.size(); ++byte) {
    std::vector<uint8_t> bad = good;
    bad[byte] ^= 0x10;
    r.send_raw(bad);
    r.run(PROTO_INTERBYTE_TIMEOUT_US + 1000);
    // keep the watchdog fed with a valid, harmless setpoint
    r.send(PROTO_MSG_SET_PWM, pwm_payload(0, 0, 0));
  }
  std::vector<uint8_t> cut = good;
  cut.resize(cut.size() - 2);
  r.send_raw(cut);
  r.run(PROTO_INTERBYTE_TIMEOUT_US + 1000);
  for (int i = 0; i < 3; ++i) CHECK(board.pwm[i] == 0);
  const proto::ParserCounters& k = r.ctrl.parser_counters();
  CHECK(k.crc_errors + k.length_errors + k.timeouts == good.size() - 2 + 1);
  CHECK(k.timeouts >= 1);
}

TEST_CASE("controller: a setpoint for another mode or out of range is refused") {
  Rig r;
  r.send(PROTO_MSG_SET_PWM, pwm_payload(10, 10, 10));  // idle: bad mode
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_VELOCITY});
  r.send(PROTO_MSG_SET_VELOCITY, vel_payload(NAN, 0, 0));
  r.send(PROTO_MSG_SET_VELOCITY, vel_payload(1e9f, 0, 0));
  r.send(PROTO_MSG_SET_MODE, {7});
  r.send(0x70, {});                                // unknown type
  r.send(PROTO_MSG_SET_MODE, {1, 2});              // wrong length
  CHECK(r.ctrl.counters().rejected == 4);
  CHECK(r.ctrl.counters().unknown_type == 1);
  CHECK(r.ctrl.counters().bad_length == 1);
  std::vector<proto::Frame> f = sent();
  std::vector<uint8_t> results;
  for (auto& x : f)
    if (x.type == PROTO_MSG_ACK) results.push_back(x.payload[2]);
  std::vector<uint8_t> want = {PROTO_ACK_BAD_MODE, PROTO_ACK_OK, PROTO_ACK_BAD_VALUE,
                               PROTO_ACK_BAD_VALUE, PROTO_ACK_BAD_MODE, PROTO_ACK_UNKNOWN,
                               PROTO_ACK_BAD_LENGTH};
  CHECK(results == want);
}

TEST_CASE("controller: the link watchdog stops the motors and latches a fault") {
  Rig r;
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});
  r.send(PROTO_MSG_SET_PWM, pwm_payload(100, 100, 100));
  uint32_t last = r.t;
  r.run(10000);
  CHECK(board.pwm[0] == 100);
  while (board.pwm[0] != 0 && r.t - last < 1000000) r.run(100, 100);
  uint32_t stopped_after = r.t - last;
  CHECK(stopped_after > PROTO_DEFAULT_WATCHDOG_MS * 1000u);
  CHECK(stopped_after <= PROTO_DEFAULT_WATCHDOG_MS * 1000u + 200u);
  CHECK((r.ctrl.faults() & PROTO_FAULT_WATCHDOG) != 0);
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  CHECK(r.ctrl.counters().watchdog_trips == 1);
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});  // refused while faulted
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  r.send(PROTO_MSG_CLEAR_FAULTS, {});
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});
  CHECK(r.ctrl.mode() == PROTO_MODE_PWM);
}

TEST_CASE("controller: SET_CONFIG changes the watchdog time") {
  Rig r;
  std::vector<uint8_t> cfg(6);
  proto::put_u16(&cfg[0], 500);
  proto::put_u16(&cfg[2], 20);
  proto::put_u16(&cfg[4], 30);
  r.send(PROTO_MSG_SET_CONFIG, cfg);
  CHECK(r.ctrl.watchdog_ms() == 500);
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});
  r.run(300000);
  CHECK(r.ctrl.mode() == PROTO_MODE_PWM);
  r.run(250000);
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
}

TEST_CASE("controller: homing drives toward the sensors and zeroes the counts there") {
  Rig r;
  std::vector<uint8_t> home(7);
  home[0] = 0x07;
  proto::put_f32(&home[1], -500.0f);
  proto::put_u16(&home[5], 5000);
  board.counts[0] = 1000;
  board.counts[1] = 2000;
  board.counts[2] = 3000;
  r.send(PROTO_MSG_HOME, home);
  CHECK(r.ctrl.mode() == PROTO_MODE_HOMING);
  // a crude plant: each motor moves one count per tick against its pwm sign
  int ticks = 0;
  while (r.ctrl.mode() == PROTO_MODE_HOMING && ticks < 2000) {
    r.run(2000, 2000);
    r.send(PROTO_MSG_HOME, home_keepalive());
    for (int i = 0; i < 3; ++i) {
      if (board.pwm[i] < 0) board.counts[i] -= 1;
      board.home[i] = board.counts[i] <= 900 + 100 * i;
    }
    ++ticks;
  }
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  CHECK(r.ctrl.faults() == 0);
  CHECK((r.ctrl.status() & 0x07) == 0x07);
  for (int i = 0; i < 3; ++i) {
    CAPTURE(i);
    CHECK(r.ctrl.position(i) >= -2);
    CHECK(r.ctrl.position(i) <= 0);
  }
}

TEST_CASE("controller: a homing sensor never reached raises the homing-timeout fault") {
  Rig r;
  std::vector<uint8_t> home(7);
  home[0] = 0x01;
  proto::put_f32(&home[1], -500.0f);
  proto::put_u16(&home[5], 50);
  r.send(PROTO_MSG_HOME, home);
  for (int k = 0; k < 40; ++k) {
    r.run(2000, 2000);
    r.send(PROTO_MSG_HOME, home_keepalive());
  }
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  CHECK((r.ctrl.faults() & PROTO_FAULT_HOME_TIMEOUT) != 0);
  CHECK(board.pwm[0] == 0);
}

TEST_CASE("controller: a full TX buffer drops telemetry instead of blocking") {
  Rig r;
  sent();
  board.tx_room = 10;
  r.run(100000);
  CHECK(board.tx.empty());
  CHECK(r.ctrl.counters().tx_dropped >= 9);
}

TEST_CASE("controller: telemetry leaves room in the TX buffer for replies") {
  Rig r;
  sent();
  // room for a COUNTERS reply, not for it plus a telemetry frame
  board.tx_room = 2 * PROTO_OVERHEAD + PROTO_LEN_TELEMETRY + PROTO_LEN_COUNTERS - 1;
  r.run(50000);
  CHECK(board.tx.empty());
  r.send(PROTO_MSG_GET_COUNTERS, {});
  std::vector<proto::Frame> f = sent();
  REQUIRE(f.size() == 1);
  CHECK(f[0].type == PROTO_MSG_COUNTERS);
}

TEST_CASE("controller: sequence gaps are counted") {
  Rig r;
  r.send(PROTO_MSG_PING, {0, 0, 0, 0});
  r.seq = (uint8_t)(r.seq + 3);
  r.send(PROTO_MSG_PING, {0, 0, 0, 0});
  CHECK(r.ctrl.counters().seq_gaps == 1);
}

// ---- section 3: the stop path -----------------------------------------------------------

TEST_CASE("stop path: PING, GET_COUNTERS, HELLO_REQ and SET_CONFIG do not feed the link watchdog") {
  Rig r;
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});
  r.send(PROTO_MSG_SET_PWM, pwm_payload(100, 100, 100));
  uint32_t last_setpoint = r.t;
  // everything but a setpoint, every 5 ms, for three watchdog periods
  while (r.t - last_setpoint < 3 * PROTO_DEFAULT_WATCHDOG_MS * 1000u) {
    r.run(5000, 500);
    r.send(PROTO_MSG_PING, {1, 2, 3, 4});
    r.send(PROTO_MSG_GET_COUNTERS, {});
    r.send(PROTO_MSG_HELLO_REQ, {});
    r.send(PROTO_MSG_SET_CONFIG, config_payload(PROTO_DEFAULT_WATCHDOG_MS, 10, 30));
    r.send(PROTO_MSG_CLEAR_FAULTS, {});  // not even this (it clears the latched fault)
    if (r.ctrl.mode() == PROTO_MODE_IDLE) break;
  }
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  CHECK(r.ctrl.counters().watchdog_trips == 1);
  uint32_t after = r.t - last_setpoint;
  CHECK(after > PROTO_DEFAULT_WATCHDOG_MS * 1000u);
  CHECK(after <= PROTO_DEFAULT_WATCHDOG_MS * 1000u + 5000u);
  for (int i = 0; i < 3; ++i) CHECK(board.pwm[i] == 0);
}

TEST_CASE("stop path: setpoints feed the link watchdog, in pwm and velocity mode") {
  Rig r;
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});
  for (int k = 0; k < 50; ++k) {  // 1 s of setpoints every 20 ms
    r.send(PROTO_MSG_SET_PWM, pwm_payload(50, 50, 50));
    r.run(20000);
  }
  CHECK(r.ctrl.mode() == PROTO_MODE_PWM);
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_VELOCITY});
  for (int k = 0; k < 50; ++k) {
    r.send(PROTO_MSG_SET_VELOCITY, vel_payload(100, 100, 100));
    r.run(20000);
  }
  CHECK(r.ctrl.mode() == PROTO_MODE_VELOCITY);
  CHECK(r.ctrl.counters().watchdog_trips == 0);
  r.run(PROTO_DEFAULT_WATCHDOG_MS * 1000u + 1000u);
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
}

TEST_CASE("stop path: a refused setpoint does not feed the link watchdog") {
  Rig r;
  r.send(PROTO_MSG_SET_MODE, {PROTO_MODE_PWM});
  for (int k = 0; k < 30; ++k) {
    r.send(PROTO_MSG_SET_PWM, pwm_payload(300, 0, 0));  // out of range: BAD_VALUE
    r.run(10000);
  }
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  CHECK((r.ctrl.faults() & PROTO_FAULT_WATCHDOG) != 0);
}

TEST_CASE("stop path: HOME with mask 0 keeps homing alive and never starts a motion") {
  Rig r;
  r.send(PROTO_MSG_HOME, home_keepalive());  // not homing: refused
  std::vector<proto::Frame> f = sent();
  REQUIRE(f.size() == 2);  // hello, ack
  CHECK(f[1].payload[2] == PROTO_ACK_BAD_MODE);
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  std::vector<uint8_t> home(7);
  home[0] = 0x01;
  proto::put_f32(&home[1], -500.0f);
  proto::put_u16(&home[5], 5000);
  r.send(PROTO_MSG_HOME, home);
  for (int k = 0; k < 100; ++k) {  // 1 s, keep-alive every 20 ms, sensor never reached
    r.send(PROTO_MSG_HOME, home_keepalive());
    r.run(20000);
  }
  CHECK(r.ctrl.mode() == PROTO_MODE_HOMING);
  CHECK(board.pwm[0] < 0);
  r.run(PROTO_DEFAULT_WATCHDOG_MS * 1000u + 1000u);  // keep-alives stop: the watchdog trips
  CHECK(r.ctrl.mode() == PROTO_MODE_IDLE);
  CHECK((r.ctrl.faults() & PROTO_FAULT_WATCHDOG) != 0);
  CHECK(board.pwm[0] == 0);
}

TEST_CASE("stop path: the link watchdog is bounded to 500 ms") {
  Rig r;
  r.send(PROTO_MSG_SET_CONFIG, config_payload(PROTO_MAX_WATCHDOG_MS + 1, 10, 30));
  r.send(PROTO_MSG_SET_CONFIG, config_payload(60000, 10, 30));
  r.send(PROTO_MSG_SET_CONFIG, config_payload(PROTO_MIN_WATCHDOG_MS - 1, 10, 30));
  CHECK(r.ctrl.watchdog_ms() == PROTO_DEFAULT_WATCHDOG_MS);
  r.send(PROTO_MSG_SET_CONFIG, config_payload(PROTO_MAX_WATCHDOG_MS, 10, 30));
  CHECK(r.ctrl.watchdog_ms() == PROTO_MAX_WATCHDOG_MS);
  std::vector<uint8_t> results;
  for (auto& x : sent())
    if (x.type == PROTO_MSG_ACK) results.push_back(x.payload[2]);
  std::vector<uint8_t> want = {PROTO_ACK_BAD_VALUE, PROTO_ACK_BAD_VALUE, PROTO_ACK_BAD_VALUE,
                               PROTO_ACK_OK};
  CHECK(results == want);
}

TEST_CASE("reset cause: MCUSR first, then the bootloader's r2, bootloader timeouts are external") {
  using namespace rst;
  CHECK(resolve(kWatchdog, 0x00) == kWatchdog);           // no bootloader
  CHECK(resolve(kWatchdog, kWatchdog) == kWatchdog);      // Optiboot 8, hung firmware
  CHECK(resolve(kExternal, kExternal | kWatchdog) == kExternal);  // Optiboot 8, port opened
  CHECK(resolve(0x00, kWatchdog) == kWatchdog);           // Optiboot 5-7 (MCUSR cleared)
  CHECK(resolve(0x00, kPowerOn | kBrownOut) == (kPowerOn | kBrownOut));
  CHECK(resolve(0x00, 0x5C) == 0);                        // 4.4: r2 is left-over data
  CHECK(resolve(kExternal | kWatchdog, 0) == kExternal);  // the bootloader's own timeout
  CHECK(resolve(0x00, 0x00) == 0);                        // unknown
}

TEST_CASE("the .init0 pin code in the sketch matches pins.h") {
  // sketch/falcon_fw.ino drives PD4-PD7, PB0, PB1 low right after reset (constant bits)
  CHECK(kPwmPin[0] == 5);
  CHECK(kPwmPin[1] == 6);
  CHECK(kPwmPin[2] == 9);
  CHECK(kDirPin[0] == 4);
  CHECK(kDirPin[1] == 7);
  CHECK(kDirPin[2] == 8);
}

TEST_CASE("receive losses reach COUNTERS and the telemetry's error total") {
  Rig r;
  sent();
  board.rx_overflow = 7;
  board.rx_hw_errors = 2;
  r.send(PROTO_MSG_GET_COUNTERS, {});
  std::vector<proto::Frame> f = sent();
  REQUIRE(f.size() == 1);
  REQUIRE(f[0].len == PROTO_LEN_COUNTERS);
  CHECK(proto::get_u32(f[0].payload + 40) == r.ctrl.counters().rx_bytes);
  CHECK(r.ctrl.counters().rx_bytes == (uint32_t)(PROTO_OVERHEAD + PROTO_LEN_GET_COUNTERS));
  CHECK(proto::get_u16(f[0].payload + 44) == 7);
  CHECK(proto::get_u16(f[0].payload + 46) == 2);
  r.run(PROTO_DEFAULT_TELEMETRY_MS * 1000u + 1000u);
  f = sent();
  REQUIRE(!f.empty());
  CHECK(f.back().type == PROTO_MSG_TELEMETRY);
  CHECK(telemetry_rx_errors(f.back()) == 9);
}

namespace {

// SYNC-dense garbage built to make the re-scan cascade: candidate frames every 3 bytes, each
// LEN chosen so that it completes inside the previous one's bytes and fails its CRC.
std::vector<uint8_t> cascade(int windows) {
  std::vector<uint8_t> out;
  for (int w = 0; w < windows; ++w) {
    std::vector<uint8_t> win(PROTO_OVERHEAD + PROTO_MAX_PAYLOAD, 0x00);
    for (size_t k = 0; k + 2 < win.size(); k += 3) {
      win[k] = PROTO_SYNC0;
      win[k + 1] = PROTO_SYNC1;
      int len = (int)win.size() - (int)k - PROTO_OVERHEAD;
      win[k + 2] = (uint8_t)(len < 0 ? 0 : len);
    }
    out.insert(out.end(), win.begin(), win.end());
  }
  return out;
}

struct Run {
  std::string log;
  static void cb(const proto::Frame& f, void* ctx) {
    std::string& s = static_cast<Run*>(ctx)->log;
    s += std::to_string(f.type) + ":" + std::to_string(f.seq) + ":";
    for (uint8_t i = 0; i < f.len; ++i) s += std::to_string(f.payload[i]) + ",";
    s += " ";
  }
};

std::string counters_str(const proto::ParserCounters& c) {
  return std::to_string(c.frames_ok) + " " + std::to_string(c.dropped_bytes) + " " +
         std::to_string(c.crc_errors) + " " + std::to_string(c.length_errors) + " " +
         std::to_string(c.timeouts);
}

}  // namespace

TEST_CASE("bounded parser: the same frames and counters as the unbounded one, in slices") {
  // random mixes of good frames, flipped bits, truncations and SYNC-dense garbage
  uint32_t seed = 12345;
  auto rnd = [&seed]() { seed = seed * 1103515245u + 12345u; return (seed >> 16) & 0x7FFF; };
  std::vector<uint8_t> garbage = cascade(2);
  for (int trial = 0; trial < 300; ++trial) {
    std::vector<uint8_t> stream;
    for (int part = 0; part < 6; ++part) {
      int kind = rnd() % 4;
      if (kind == 3) {
        stream.insert(stream.end(), garbage.begin(), garbage.begin() + rnd() % garbage.size());
        continue;
      }
      std::vector<uint8_t> payload(rnd() % (PROTO_MAX_PAYLOAD + 1));
      for (auto& b : payload) b = (uint8_t)(rnd() % 4 == 0 ? PROTO_SYNC0 : rnd());
      std::vector<uint8_t> f = frame((uint8_t)rnd(), (uint8_t)rnd(), payload);
      if (kind == 1) f[rnd() % f.size()] ^= (uint8_t)(1 << (rnd() % 8));
      if (kind == 2) f.resize(1 + rnd() % (f.size() - 1));
      stream.insert(stream.end(), f.begin(), f.end());
    }
    Run a, b;
    proto::Parser whole(&Run::cb, &a), sliced(&Run::cb, &b);
    uint16_t budget = (uint16_t)(1 + rnd() % 40);
    for (uint8_t x : stream) {
      whole.feed(x, 0);
      sliced.push(x, 0);
      while (!sliced.run(budget)) {
      }
    }
    CAPTURE(trial);
    REQUIRE(a.log == b.log);
    REQUIRE(counters_str(whole.counters()) == counters_str(sliced.counters()));
  }
}

TEST_CASE("bounded parser: one slice costs at most its budget plus one step") {
  std::vector<uint8_t> g = cascade(20);
  proto::Parser unbounded(nullptr, nullptr), p(nullptr, nullptr);
  uint32_t worst_feed = 0;
  for (uint8_t x : g) {
    unbounded.push(x, 0);
    uint32_t total = 0;
    while (!unbounded.run(0xFFFF)) total += unbounded.last_run_units();
    total += unbounded.last_run_units();
    if (total > worst_feed) worst_feed = total;
  }
  // one byte of this garbage costs hundreds of units when done at once
  MESSAGE("worst single byte, unbounded: " << worst_feed << " units");
  CHECK(worst_feed > 10 * PROTO_PARSE_BUDGET);
  // the largest single step: a CRC over 51 bytes (1 + 13) and the re-scan hand-back (4)
  const uint16_t max_step = 1 + (PROTO_MAX_PAYLOAD + 3 + 3) / 4 + 4;
  uint16_t worst_slice = 0;
  for (uint8_t x : g) {
    p.push(x, 0);
    bool done;
    do {
      done = p.run(PROTO_PARSE_BUDGET);
      if (p.last_run_units() > worst_slice) worst_slice = p.last_run_units();
    } while (!done);
  }
  CHECK(worst_slice <= PROTO_PARSE_BUDGET + max_step);
  CHECK(counters_str(p.counters()) == counters_str(unbounded.counters()));
}

TEST_CASE("telemetry: the period is set in 0.1 ms, the compact frame carries counts and pwm") {
  Rig r;
  r.send(PROTO_MSG_SET_CONFIG, config_payload(100, 1, 30));  // 0.1 ms: too short, refused
  r.send(PROTO_MSG_SET_CONFIG, config_payload(100, 5, 30));  // 0.5 ms
  board.counts[1] = -1234;
  sent();
  r.run(100000, 50);
  int n = 0;
  for (auto& f : sent()) {
    if (f.type != PROTO_MSG_TELEMETRY) continue;
    ++n;
    REQUIRE(f.len == PROTO_LEN_TELEMETRY);
    CHECK((int32_t)proto::get_u32(f.payload + 8) == -1234);
    CHECK(f.payload[24] == PROTO_MODE_IDLE);
  }
  CHECK(n >= 195);
  CHECK(n <= 201);
}
