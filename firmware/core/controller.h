// The firmware application, portable: protocol handling, modes, on-board velocity loops,
// homing, the link watchdog, telemetry and error counters. Talks to the board through
// hal.h only and takes the time as an argument, so the native tests drive it directly.
#pragma once

#include <stdint.h>

#include "encoder.h"
#include "pid.h"
#include "protocol.h"

struct Counters {
  uint16_t bad_length;    // valid CRC, wrong LEN for the type
  uint16_t unknown_type;  // valid CRC, unknown TYPE
  uint16_t rejected;      // well-formed but refused (mode, range, fault): ACK result != OK
  uint16_t seq_gaps;      // PC sequence numbers skipped
  uint16_t tx_dropped;    // frames not sent because the TX buffer was full
  uint16_t watchdog_trips;
  uint16_t loop_overruns;  // control ticks that came more than one period late
  uint32_t tx_frames;
  uint16_t max_loop_gap_us;  // longest time between two poll() calls since GET_COUNTERS
  uint32_t rx_bytes;         // bytes handed to the parser (on_byte / rx_byte)
};

class Controller {
 public:
  Controller();
  // Call once after reset; reset_flags is MCUSR (bit 3 = hardware watchdog reset).
  void begin(uint32_t now_us, uint8_t reset_flags);
  // One received byte, parsed to the end (native tests, fuzzing).
  void on_byte(uint8_t byte, uint32_t now_us);
  // The firmware loop's bounded parsing: rx_byte takes a byte when !rx_pending() and does
  // at most PROTO_PARSE_BUDGET units of parser work; rx_resume continues a pending re-scan.
  bool rx_pending() const { return parser_.pending(); }
  void rx_byte(uint8_t byte, uint32_t now_us);
  void rx_resume(uint32_t now_us);
  // The fast path (proto::Parser::bulk_need): up to rx_bulk_need() received bytes copied to
  // rx_bulk_dst(), then rx_bulk_done(n) — for the body of a frame whose LEN is in.
  uint8_t rx_bulk_need(uint32_t now_us) const { return parser_.bulk_need(now_us); }
  uint8_t* rx_bulk_dst() { return parser_.bulk_dst(); }
  void rx_bulk_done(uint8_t n, uint32_t now_us);
  // Telemetry on time while the loop parses: due() is a compare, send_due() what poll()
  // does when it is due.
  bool telemetry_due(uint32_t now_us) const {
    return telemetry_us_ && (uint32_t)(now_us - last_telemetry_us_) >= telemetry_us_;
  }
  void send_due_telemetry(uint32_t now_us);
  // Microseconds until the next control tick is due (0 when it is due now). The loop parses
  // until then: stopping for telemetry too starved the parser at a 0.5 ms telemetry period
  // (measured: the setpoints fell behind and the link watchdog tripped).
  uint32_t us_until_tick(uint32_t now_us) const;
  // Call as often as possible: control tick, telemetry, watchdog, parser timeout.
  void poll(uint32_t now_us);

  // -- read access for tests ----------------------------------------------------------
  uint8_t mode() const { return mode_; }
  uint8_t faults() const { return faults_; }
  uint16_t status() const;
  int32_t position(uint8_t i) const { return hal_counts_cache_[i] - offset_[i]; }
  int16_t output(uint8_t i) const { return out_[i]; }
  float velocity(uint8_t i) const { return vel_[i].value(); }
  float integral(uint8_t i) const { return pid_[i].integral(); }
  const Counters& counters() const { return ctr_; }
  const proto::ParserCounters& parser_counters() const { return parser_.counters(); }
  uint16_t watchdog_ms() const { return watchdog_ms_; }

 private:
  static void on_frame_cb(const proto::Frame& f, void* ctx);
  void on_frame(const proto::Frame& f, uint32_t now_us);
  uint8_t handle(const proto::Frame& f, uint32_t now_us);  // returns an ACK result
  void control_tick(uint32_t now_us, float dt);
  // Applies ``wanted`` to motor i now (through the direction latch on the single build).
  void drive(uint8_t i, int16_t wanted, int32_t counts, uint32_t now_us);
  void stop_all();
  void enter_mode(uint8_t mode, uint32_t now_us);
  void feed_watchdog(uint8_t seq, uint32_t now_us);
  void send(uint8_t type, const uint8_t* payload, uint8_t len);
  void send_hello();
  void send_telemetry(uint32_t now_us);
  void send_counters(uint32_t now_us);
  void send_ack(uint8_t seq, uint8_t type, uint8_t result);
  uint16_t rx_errors() const;

  proto::Parser parser_;
  uint32_t now_us_;  // time of the byte being parsed (set by on_byte)
  uint8_t mode_;
  uint8_t faults_;
  uint8_t homed_;     // bit per motor
  uint8_t home_mask_;
  uint8_t reset_flags_;
  uint8_t tx_seq_;
  uint8_t last_rx_seq_;
  bool have_rx_seq_;
  uint8_t last_cmd_seq_;   // seq of the last frame that fed the link watchdog
  uint32_t last_valid_us_;  // when the link watchdog was last fed (motion setpoints only)
  uint32_t last_tick_us_;
  uint32_t last_telemetry_us_;
  uint32_t last_poll_us_;
  uint32_t home_start_us_;
  uint32_t boot_us_;
  uint16_t watchdog_ms_;
  uint16_t telemetry_ms_;
  uint32_t watchdog_us_;   // the two above in us, kept in step (no multiply in poll())
  uint32_t telemetry_us_;
  uint16_t rest_ms_;
  uint16_t home_timeout_ms_;
  float home_speed_;
  float setpoint_[PROTO_N_MOTORS];  // counts/s (velocity, homing)
  int16_t pwm_cmd_[PROTO_N_MOTORS];  // raw pwm (pwm mode)
  int16_t out_[PROTO_N_MOTORS];      // applied, after the direction latch
  int32_t offset_[PROTO_N_MOTORS];
  int32_t hal_counts_cache_[PROTO_N_MOTORS];
  enc::DirectionLatch latch_[PROTO_N_MOTORS];
  enc::VelocityEstimator vel_[PROTO_N_MOTORS];
  ctl::Pid pid_[PROTO_N_MOTORS];
  Counters ctr_;
};
