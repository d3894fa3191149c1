#include "controller.h"

#include <string.h>

#include "hal.h"

namespace {

const uint8_t kAllMotors = (1 << PROTO_N_MOTORS) - 1;
const uint8_t kLatchedFaults = PROTO_FAULT_WATCHDOG | PROTO_FAULT_HOME_TIMEOUT;

int expected_length(uint8_t type) {
  switch (type) {
    case PROTO_MSG_HELLO_REQ: return PROTO_LEN_HELLO_REQ;
    case PROTO_MSG_SET_MODE: return PROTO_LEN_SET_MODE;
    case PROTO_MSG_SET_VELOCITY: return PROTO_LEN_SET_VELOCITY;
    case PROTO_MSG_SET_PWM: return PROTO_LEN_SET_PWM;
    case PROTO_MSG_SET_GAINS: return PROTO_LEN_SET_GAINS;
    case PROTO_MSG_HOME: return PROTO_LEN_HOME;
    case PROTO_MSG_SET_CONFIG: return PROTO_LEN_SET_CONFIG;
    case PROTO_MSG_CLEAR_FAULTS: return PROTO_LEN_CLEAR_FAULTS;
    case PROTO_MSG_PING: return PROTO_LEN_PING;
    case PROTO_MSG_GET_COUNTERS: return PROTO_LEN_GET_COUNTERS;
#ifdef FALCON_TEST_HOOKS
    case PROTO_MSG_HANG_FOR_TEST: return PROTO_LEN_HANG_FOR_TEST;
#endif
    default: return -1;
  }
}

// NaN fails both comparisons, so this is also the finiteness check.
bool in_range(float v, float lo, float hi) { return v >= lo && v <= hi; }

int16_t round_pwm(float u) { return (int16_t)(u >= 0.0f ? u + 0.5f : u - 0.5f); }

bool is_driving(uint8_t mode) {
  return mode == PROTO_MODE_PWM || mode == PROTO_MODE_VELOCITY || mode == PROTO_MODE_HOMING;
}

// Default velocity-loop gains, for the Falcon motor model in firmware/README.md
// (about 200 counts/s per pwm step, 45 ms mechanical time constant).
const ctl::Gains kDefaultGains = {0.01f, 0.2f, 0.0f, 0.005f};

}  // namespace

Controller::Controller() : parser_(&Controller::on_frame_cb, this) {
  for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) pid_[i] = ctl::Pid(kDefaultGains, PROTO_PWM_MAX);
  memset(&ctr_, 0, sizeof ctr_);
  now_us_ = 0;
  mode_ = PROTO_MODE_IDLE;
  faults_ = 0;
  homed_ = 0;
  home_mask_ = 0;
  reset_flags_ = 0;
  tx_seq_ = 0;
  last_rx_seq_ = 0;
  have_rx_seq_ = false;
  last_cmd_seq_ = 0;
  last_valid_us_ = last_tick_us_ = last_telemetry_us_ = last_poll_us_ = 0;
  home_start_us_ = boot_us_ = 0;
  watchdog_ms_ = PROTO_DEFAULT_WATCHDOG_MS;
  telemetry_ms_ = PROTO_DEFAULT_TELEMETRY_MS;
  watchdog_us_ = (uint32_t)watchdog_ms_ * 1000u;
  telemetry_us_ = (uint32_t)telemetry_ms_ * 1000u;  // SET_CONFIG sets it in 0.1 ms
  rest_ms_ = PROTO_DEFAULT_REST_MS;
  home_timeout_ms_ = 0;
  home_speed_ = 0.0f;
  for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
    setpoint_[i] = 0.0f;
    pwm_cmd_[i] = 0;
    out_[i] = 0;
    offset_[i] = 0;
    hal_counts_cache_[i] = 0;
  }
}

void Controller::begin(uint32_t now_us, uint8_t reset_flags) {
  reset_flags_ = reset_flags;
  if (reset_flags & 0x08) faults_ |= PROTO_FAULT_WDT_RESET;  // MCUSR WDRF
  boot_us_ = last_tick_us_ = last_telemetry_us_ = last_poll_us_ = last_valid_us_ = now_us;
  for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
    hal_counts_cache_[i] = hal_counts(i);
    latch_[i].reset(hal_counts_cache_[i], now_us);
    vel_[i].reset(hal_counts_cache_[i], now_us);
#if !FALCON_ENCODER_QUADRATURE
    hal_set_count_dir(i, latch_[i].dir());
#endif
  }
  stop_all();
  send_hello();
}

void Controller::on_byte(uint8_t byte, uint32_t now_us) {
  now_us_ = now_us;
  ++ctr_.rx_bytes;
  parser_.feed(byte, now_us);
}

void Controller::rx_byte(uint8_t byte, uint32_t now_us) {
  now_us_ = now_us;
  ++ctr_.rx_bytes;
  parser_.push(byte, now_us);
  parser_.run(PROTO_PARSE_BUDGET);
}

void Controller::rx_bulk_done(uint8_t n, uint32_t now_us) {
  now_us_ = now_us;
  ctr_.rx_bytes += n;
  parser_.bulk_done(n, now_us);
}

void Controller::rx_resume(uint32_t now_us) {
  now_us_ = now_us;
  parser_.run(PROTO_PARSE_BUDGET);
}

uint32_t Controller::us_until_tick(uint32_t now_us) const {
  uint32_t since = now_us - last_tick_us_;
  return since >= PROTO_CONTROL_PERIOD_US ? 0 : PROTO_CONTROL_PERIOD_US - since;
}

void Controller::feed_watchdog(uint8_t seq, uint32_t now_us) {
  last_valid_us_ = now_us;
  last_cmd_seq_ = seq;
}

void Controller::on_frame_cb(const proto::Frame& f, void* ctx) {
  Controller* self = static_cast<Controller*>(ctx);
  self->on_frame(f, self->now_us_);
}

void Controller::on_frame(const proto::Frame& f, uint32_t now_us) {
  if (have_rx_seq_ && f.seq != (uint8_t)(last_rx_seq_ + 1)) ++ctr_.seq_gaps;
  have_rx_seq_ = true;
  last_rx_seq_ = f.seq;
  uint8_t result = handle(f, now_us);
  if (result == PROTO_ACK_OK) {
    // Only motion commands feed the link watchdog: setpoints, and HOME (which starts homing,
    // or with mask 0 keeps it going). PING, GET_COUNTERS, HELLO_REQ and configuration do
    // not: a PC that still answers pings but no longer commands must not keep motors running.
    if (f.type == PROTO_MSG_SET_PWM || f.type == PROTO_MSG_SET_VELOCITY ||
        f.type == PROTO_MSG_HOME)
      feed_watchdog(f.seq, now_us);
  } else if (result != PROTO_ACK_BAD_LENGTH && result != PROTO_ACK_UNKNOWN) {
    ++ctr_.rejected;
  }
  bool streamed = f.type == PROTO_MSG_SET_VELOCITY || f.type == PROTO_MSG_SET_PWM ||
                  f.type == PROTO_MSG_PING || f.type == PROTO_MSG_HELLO_REQ ||
                  f.type == PROTO_MSG_GET_COUNTERS;
  if (!streamed || result != PROTO_ACK_OK) send_ack(f.seq, f.type, result);
}

uint8_t Controller::handle(const proto::Frame& f, uint32_t now_us) {
  int want = expected_length(f.type);
  if (want < 0) {
    ++ctr_.unknown_type;
    return PROTO_ACK_UNKNOWN;
  }
  if (want != f.len) {
    ++ctr_.bad_length;
    return PROTO_ACK_BAD_LENGTH;
  }
  const uint8_t* p = f.payload;
  switch (f.type) {
    case PROTO_MSG_HELLO_REQ:
      send_hello();
      return PROTO_ACK_OK;
    case PROTO_MSG_SET_MODE: {
      uint8_t m = p[0];
      if (m != PROTO_MODE_IDLE && m != PROTO_MODE_PWM && m != PROTO_MODE_VELOCITY)
        return PROTO_ACK_BAD_MODE;
      if (m != PROTO_MODE_IDLE && (faults_ & kLatchedFaults)) return PROTO_ACK_FAULTED;
      enter_mode(m, now_us);
      return PROTO_ACK_OK;
    }
    case PROTO_MSG_SET_VELOCITY: {
      if (faults_ & kLatchedFaults) return PROTO_ACK_FAULTED;
      if (mode_ != PROTO_MODE_VELOCITY) return PROTO_ACK_BAD_MODE;
      float v[PROTO_N_MOTORS];
      for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
        v[i] = proto::get_f32(p + 4 * i);
        if (!in_range(v[i], -PROTO_MAX_VELOCITY, PROTO_MAX_VELOCITY)) return PROTO_ACK_BAD_VALUE;
      }
      for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) setpoint_[i] = v[i];
      return PROTO_ACK_OK;
    }
    case PROTO_MSG_SET_PWM: {
      if (faults_ & kLatchedFaults) return PROTO_ACK_FAULTED;
      if (mode_ != PROTO_MODE_PWM) return PROTO_ACK_BAD_MODE;
      int16_t v[PROTO_N_MOTORS];
      for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
        v[i] = (int16_t)proto::get_u16(p + 2 * i);
        if (v[i] > PROTO_PWM_MAX || v[i] < -PROTO_PWM_MAX) return PROTO_ACK_BAD_VALUE;
      }
      // applied at once, not at the next control tick: the time from a setpoint's arrival
      // to the motors is then the same for every frame (a tick-aligned apply varied by up to
      // a tick with the phase of the PC's frames, which no fixed-delay model of the drive fits)
      for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
        pwm_cmd_[i] = v[i];
        drive(i, v[i], hal_counts(i), now_us);
      }
      return PROTO_ACK_OK;
    }
    case PROTO_MSG_SET_GAINS: {
      uint8_t mask = p[0];
      if (mask == 0 || (mask & ~kAllMotors)) return PROTO_ACK_BAD_VALUE;
      ctl::Gains g;
      g.kp = proto::get_f32(p + 1);
      g.ki = proto::get_f32(p + 5);
      g.kd = proto::get_f32(p + 9);
      g.kff = proto::get_f32(p + 13);
      if (!in_range(g.kp, 0.0f, 1e4f) || !in_range(g.ki, 0.0f, 1e4f) ||
          !in_range(g.kd, 0.0f, 1e4f) || !in_range(g.kff, 0.0f, 1e4f))
        return PROTO_ACK_BAD_VALUE;
      for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
        if (mask & (1 << i)) {
          pid_[i].set_gains(g);
          pid_[i].reset();
        }
      }
      return PROTO_ACK_OK;
    }
    case PROTO_MSG_HOME: {
      uint8_t mask = p[0];
      float speed = proto::get_f32(p + 1);
      uint16_t timeout_ms = proto::get_u16(p + 5);
      if (mask == 0) {
        // Keep-alive of a homing in progress (feeds the link watchdog, changes nothing);
        // refused when not homing, so a late one never starts a motion.
        if (faults_ & kLatchedFaults) return PROTO_ACK_FAULTED;
        return mode_ == PROTO_MODE_HOMING ? PROTO_ACK_OK : PROTO_ACK_BAD_MODE;
      }
      if (mask & ~kAllMotors) return PROTO_ACK_BAD_VALUE;
      if (!in_range(speed, -PROTO_MAX_VELOCITY, PROTO_MAX_VELOCITY) || speed == 0.0f ||
          timeout_ms == 0)
        return PROTO_ACK_BAD_VALUE;
      if (faults_ & kLatchedFaults) return PROTO_ACK_FAULTED;
      enter_mode(PROTO_MODE_HOMING, now_us);
      homed_ &= (uint8_t)~mask;
      home_mask_ = mask;
      home_speed_ = speed;
      home_timeout_ms_ = timeout_ms;
      home_start_us_ = now_us;
      for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) setpoint_[i] = (mask & (1 << i)) ? speed : 0;
      return PROTO_ACK_OK;
    }
    case PROTO_MSG_SET_CONFIG: {
      uint16_t wd = proto::get_u16(p), tm = proto::get_u16(p + 2), rest = proto::get_u16(p + 4);
      // tm: telemetry period in PROTO_TELEMETRY_UNIT_US (0.1 ms), 0 = off; rest 0: a
      // reversal waits one tick at zero, not for rest
      if (wd < PROTO_MIN_WATCHDOG_MS || wd > PROTO_MAX_WATCHDOG_MS || tm == 1 ||
          tm > PROTO_MAX_TELEMETRY_UNITS || rest > 1000)
        return PROTO_ACK_BAD_VALUE;
      watchdog_ms_ = wd;
      telemetry_ms_ = (uint16_t)(tm / 10);  // HELLO reports it in whole ms
      watchdog_us_ = (uint32_t)wd * 1000u;
      telemetry_us_ = (uint32_t)tm * PROTO_TELEMETRY_UNIT_US;
      rest_ms_ = rest;
      return PROTO_ACK_OK;
    }
    case PROTO_MSG_CLEAR_FAULTS:
      faults_ = 0;
      return PROTO_ACK_OK;
    case PROTO_MSG_PING: {
      uint8_t out[PROTO_LEN_PONG];
      memcpy(out, p, 4);
      proto::put_u32(out + 4, now_us);
      send(PROTO_MSG_PONG, out, sizeof out);
      return PROTO_ACK_OK;
    }
    case PROTO_MSG_GET_COUNTERS:
      send_counters(now_us);
      return PROTO_ACK_OK;
#ifdef FALCON_TEST_HOOKS
    case PROTO_MSG_HANG_FOR_TEST:
      hal_hang_for_test();
      return PROTO_ACK_OK;
#endif
  }
  return PROTO_ACK_UNKNOWN;  // not reached: expected_length() knows every type above
}

void Controller::enter_mode(uint8_t mode, uint32_t now_us) {
  mode_ = mode;
  for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
    setpoint_[i] = 0.0f;
    pwm_cmd_[i] = 0;
    pid_[i].reset();
  }
  if (mode == PROTO_MODE_IDLE) stop_all();
  if (mode != PROTO_MODE_HOMING) home_mask_ = 0;
  last_valid_us_ = now_us;
}

void Controller::stop_all() {
  for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
    setpoint_[i] = 0.0f;
    pwm_cmd_[i] = 0;
    out_[i] = 0;
    hal_motor(i, 0);
  }
}

void Controller::poll(uint32_t now_us) {
  uint32_t gap = now_us - last_poll_us_;
  if (gap > ctr_.max_loop_gap_us) ctr_.max_loop_gap_us = gap > 0xFFFF ? 0xFFFF : (uint16_t)gap;
  last_poll_us_ = now_us;
  parser_.poll(now_us);

  if (is_driving(mode_) && (uint32_t)(now_us - last_valid_us_) > watchdog_us_) {
    faults_ |= PROTO_FAULT_WATCHDOG;
    ++ctr_.watchdog_trips;
    mode_ = PROTO_MODE_IDLE;
    home_mask_ = 0;
    stop_all();
  }

  uint32_t since = now_us - last_tick_us_;
  if (since >= PROTO_CONTROL_PERIOD_US) {
    if (since >= 2 * PROTO_CONTROL_PERIOD_US) ++ctr_.loop_overruns;
    last_tick_us_ = now_us;
    control_tick(now_us, (float)since * 1e-6f);
  }

  if (telemetry_due(now_us)) send_due_telemetry(now_us);
}

void Controller::send_due_telemetry(uint32_t now_us) {
  last_telemetry_us_ += telemetry_us_;
  if ((uint32_t)(now_us - last_telemetry_us_) >= telemetry_us_)
    last_telemetry_us_ = now_us;  // fell behind: do not burst
  send_telemetry(now_us);
}

void Controller::drive(uint8_t i, int16_t wanted, int32_t counts, uint32_t now_us) {
#if FALCON_ENCODER_QUADRATURE
  int16_t out = wanted;  // the channels give the direction: no latch, no held reversal
#else
  int16_t out = latch_[i].apply(wanted, counts, now_us, (uint32_t)rest_ms_ * 1000u);
  if (latch_[i].holding()) pid_[i].reset();  // a held output must not wind the loop up
  hal_set_count_dir(i, latch_[i].dir());
#endif
  out_[i] = out;
  hal_motor(i, out);
}

void Controller::control_tick(uint32_t now_us, float dt) {
  for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
    int32_t c = hal_counts(i);
    hal_counts_cache_[i] = c;
    float v = vel_[i].update(c, now_us);
    if (mode_ == PROTO_MODE_HOMING && (home_mask_ & (1 << i)) && !(homed_ & (1 << i)) &&
        hal_home_active(i)) {
      offset_[i] = c;  // the sensor edge is count zero
      homed_ |= (uint8_t)(1 << i);
      setpoint_[i] = 0.0f;
    }
    int16_t wanted = 0;
    if (mode_ == PROTO_MODE_VELOCITY || mode_ == PROTO_MODE_HOMING) {
      wanted = round_pwm(pid_[i].update(setpoint_[i], v, dt));
      if (setpoint_[i] == 0.0f && mode_ == PROTO_MODE_HOMING) wanted = 0;
    } else if (mode_ == PROTO_MODE_PWM) {
      wanted = pwm_cmd_[i];
    }
    drive(i, wanted, c, now_us);
  }
  if (mode_ == PROTO_MODE_HOMING) {
    if ((homed_ & home_mask_) == home_mask_) {
      enter_mode(PROTO_MODE_IDLE, now_us);
    } else if ((uint32_t)(now_us - home_start_us_) > (uint32_t)home_timeout_ms_ * 1000u) {
      faults_ |= PROTO_FAULT_HOME_TIMEOUT;
      enter_mode(PROTO_MODE_IDLE, now_us);
    }
  }
}

uint16_t Controller::status() const {
  uint16_t s = homed_ & kAllMotors;
  if (mode_ == PROTO_MODE_HOMING) s |= PROTO_STATUS_HOMING;
  for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
    if (hal_home_active(i)) s |= (uint16_t)(PROTO_STATUS_SENSOR0 << i);
    if (latch_[i].holding()) s |= (uint16_t)(PROTO_STATUS_HOLD0 << i);
  }
  return s;
}

uint16_t Controller::rx_errors() const {
  const proto::ParserCounters& pc = parser_.counters();
  uint16_t overflow, hw;
  hal_serial_rx_lost(&overflow, &hw);
  return (uint16_t)(pc.crc_errors + pc.length_errors + pc.timeouts + ctr_.bad_length +
                    ctr_.unknown_type + overflow + hw);
}

void Controller::send(uint8_t type, const uint8_t* payload, uint8_t len) {
  uint8_t buf[PROTO_OVERHEAD + PROTO_MAX_PAYLOAD];
  size_t n = proto::encode_frame(buf, type, tx_seq_++, payload, len);
  if (hal_serial_write(buf, (uint8_t)n)) {
    ++ctr_.tx_frames;
  } else {
    ++ctr_.tx_dropped;
  }
}

void Controller::send_hello() {
  uint8_t p[PROTO_LEN_HELLO];
  p[0] = PROTO_VERSION;
  p[1] = PROTO_FW_MAJOR;
  p[2] = PROTO_FW_MINOR;
  p[3] = PROTO_FW_PATCH;
  p[4] = PROTO_N_MOTORS;
  p[5] = reset_flags_;
  proto::put_u16(p + 6, PROTO_CONTROL_PERIOD_US);
  proto::put_u16(p + 8, watchdog_ms_);
  proto::put_u16(p + 10, telemetry_ms_);
  proto::put_u16(p + 12, rest_ms_);
  p[14] = FALCON_ENCODER_QUADRATURE ? PROTO_ENCODER_QUADRATURE : PROTO_ENCODER_SINGLE;
  proto::put_u16(p + 15, enc::kCountsPerTurn);
  send(PROTO_MSG_HELLO, p, sizeof p);
}

void Controller::send_telemetry(uint32_t now_us) {
  // Telemetry leaves room for the largest reply, so an ACK, PONG or COUNTERS is never lost
  // to a TX buffer filled with telemetry on a slow link.
  if (hal_serial_tx_free() < 2 * PROTO_OVERHEAD + PROTO_LEN_TELEMETRY + PROTO_LEN_COUNTERS) {
    ++ctr_.tx_dropped;
    ++tx_seq_;
    return;
  }
  // Version 2, compact (28 bytes, 35 on the line): no velocity (the PC estimates it from
  // the counts over the same 20 ms window), one byte of receive errors (COUNTERS has them all).
  uint8_t p[PROTO_LEN_TELEMETRY];
  proto::put_u32(p, now_us);
  for (uint8_t i = 0; i < PROTO_N_MOTORS; ++i) {
    proto::put_u32(p + 4 + 4 * i, (uint32_t)(hal_counts(i) - offset_[i]));
    proto::put_u16(p + 16 + 2 * i, (uint16_t)out_[i]);
  }
  proto::put_u16(p + 22, status());
  p[24] = mode_;
  p[25] = faults_;
  p[26] = last_cmd_seq_;
  p[27] = (uint8_t)rx_errors();
  send(PROTO_MSG_TELEMETRY, p, sizeof p);
}

void Controller::send_counters(uint32_t now_us) {
  const proto::ParserCounters& pc = parser_.counters();
  uint8_t p[PROTO_LEN_COUNTERS];
  proto::put_u32(p + 0, pc.frames_ok);
  proto::put_u32(p + 4, pc.dropped_bytes);
  proto::put_u16(p + 8, pc.crc_errors);
  proto::put_u16(p + 10, pc.length_errors);
  proto::put_u16(p + 12, pc.timeouts);
  proto::put_u16(p + 14, ctr_.bad_length);
  proto::put_u16(p + 16, ctr_.unknown_type);
  proto::put_u16(p + 18, ctr_.rejected);
  proto::put_u16(p + 20, ctr_.seq_gaps);
  proto::put_u16(p + 22, ctr_.tx_dropped);
  proto::put_u16(p + 24, ctr_.watchdog_trips);
  proto::put_u16(p + 26, ctr_.loop_overruns);
  proto::put_u32(p + 28, ctr_.tx_frames);
  proto::put_u32(p + 32, (now_us - boot_us_) / 1000u);
  proto::put_u16(p + 36, ctr_.max_loop_gap_us);
  p[38] = faults_;
  p[39] = reset_flags_;
  proto::put_u32(p + 40, ctr_.rx_bytes);
  uint16_t overflow, hw;
  hal_serial_rx_lost(&overflow, &hw);
  proto::put_u16(p + 44, overflow);
  proto::put_u16(p + 46, hw);
  send(PROTO_MSG_COUNTERS, p, sizeof p);
  ctr_.max_loop_gap_us = 0;  // a maximum since the previous GET_COUNTERS
}

void Controller::send_ack(uint8_t seq, uint8_t type, uint8_t result) {
  uint8_t p[PROTO_LEN_ACK] = {seq, type, result};
  send(PROTO_MSG_ACK, p, sizeof p);
}
