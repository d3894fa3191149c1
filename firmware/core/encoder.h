// Encoder logic: the build-time encoder mode, single-channel rising-edge counting with the
// direction latch, x2 quadrature decoding, velocity estimate.
// Thesis 5.5: each RISING edge of a slit counts +1 or -1 by the motor's direction; the
// direction latch until rest is ours (NOTES: a coasting motor otherwise counts backwards).
// Quadrature (a second channel B a quarter slot pitch from A): x2 decoding, one count per
// edge of A, the direction from A xor B (firmware/README.md says why x2 and not x4).
// Portable: the AVR interrupt calls count_rising_edges() or count_x2(); the control tick
// calls the rest.
#pragma once

#include <stdint.h>

// Build-time encoder mode (firmware/Makefile ENCODER=single|quadrature): 0 one channel per
// encoder, rising edges, latched direction; 1 two channels in quadrature, x2 decoding.
#ifndef FALCON_ENCODER_QUADRATURE
#define FALCON_ENCODER_QUADRATURE 0
#endif

namespace enc {

// Adds dir[i] to counts[i] for every encoder bit i (mask bit0 -> encoder 0, ...) that went
// from low to high between two samples of the port. Inline: it runs in the pin-change ISR.
static inline void count_rising_edges(uint8_t prev, uint8_t now, const volatile int8_t* dir,
                                      volatile int32_t* counts) {
  uint8_t rising = (uint8_t)(now & (uint8_t)~prev);
  if (rising & 0x01) counts[0] += dir[0];
  if (rising & 0x02) counts[1] += dir[1];
  if (rising & 0x04) counts[2] += dir[2];
}

// Slots per motor turn of the prototype's encoder disks, and counts per motor turn as the
// firmware reads them: one per rising edge (single) or one per edge of channel A (x2).
enum {
  kSlotsPerTurn = 320,
  kCountsPerTurn = FALCON_ENCODER_QUADRATURE ? 2 * kSlotsPerTurn : kSlotsPerTurn,
};

// x2 quadrature: call on any change of channel A. prev_a, a: channel-A bits before and now
// (bit i = encoder i), b: channel-B bits read together with a. Channel B is high over
// [1/4, 3/4) of each slot pitch, A over [0, 1/2): turning forward A rises while B is low and
// falls while B is high, so after an A edge A xor B is 1 forward and 0 backward. B must be
// read within a quarter slot of the A edge (the limit firmware/README.md measures).
static inline void count_x2(uint8_t prev_a, uint8_t a, uint8_t b, volatile int32_t* counts) {
  uint8_t changed = (uint8_t)(prev_a ^ a);
  uint8_t fwd = (uint8_t)(a ^ b);
  // ++/-- rather than += +-1: a 32-bit increment needs no constant registers (fewer pushes,
  // so the ISR reaches its port reads sooner)
  if (changed & 0x01) { if (fwd & 0x01) ++counts[0]; else --counts[0]; }
  if (changed & 0x02) { if (fwd & 0x02) ++counts[1]; else --counts[1]; }
  if (changed & 0x04) { if (fwd & 0x04) ++counts[2]; else --counts[2]; }
}

// A single-channel encoder cannot see the direction of motion, so each edge is counted in
// the direction latched here. The latch follows the commanded direction only while the
// motor is at rest: a command that reverses a moving (or just driven) motor is held at zero
// output until no edge has come for rest_us and the output has been zero for rest_us.
// With dry friction decelerating the coasting motor, any further edge would have come
// sooner than rest_us (see PROTOCOL.md), so no edge is ever counted the wrong way.
class DirectionLatch {
 public:
  DirectionLatch() : dir_(1), last_counts_(0), last_move_us_(0), zero_since_us_(0),
                     out_zero_(true), holding_(false) {}
  // Returns the pwm to apply this tick (wanted, or 0 while a reversal waits).
  int16_t apply(int16_t wanted, int32_t counts, uint32_t now_us, uint32_t rest_us) {
    if (counts != last_counts_) {
      last_counts_ = counts;
      last_move_us_ = now_us;
    }
    int8_t want_dir = wanted > 0 ? 1 : (wanted < 0 ? -1 : 0);
    int16_t out = wanted;
    holding_ = false;
    if (want_dir != 0 && want_dir != dir_) {
      bool rest = out_zero_ && (uint32_t)(now_us - last_move_us_) >= rest_us &&
                  (uint32_t)(now_us - zero_since_us_) >= rest_us;
      if (rest) {
        dir_ = want_dir;
      } else {
        out = 0;
        holding_ = true;
      }
    }
    if (out == 0 && !out_zero_) zero_since_us_ = now_us;
    out_zero_ = (out == 0);
    return out;
  }
  void reset(int32_t counts, uint32_t now_us) {
    last_counts_ = counts;
    last_move_us_ = now_us;
    zero_since_us_ = now_us;
    out_zero_ = true;
    holding_ = false;
  }
  int8_t dir() const { return dir_; }
  bool holding() const { return holding_; }

 private:
  int8_t dir_;
  int32_t last_counts_;
  uint32_t last_move_us_;
  uint32_t zero_since_us_;
  bool out_zero_;
  bool holding_;
};

// Velocity from counts over a sliding window of control ticks, counts/s.
class VelocityEstimator {
 public:
  enum { WINDOW = 10 };
  VelocityEstimator() { reset(0, 0); }
  void reset(int32_t counts, uint32_t now_us) {
    for (uint8_t k = 0; k < WINDOW; ++k) { c_[k] = counts; t_[k] = now_us; }
    head_ = 0;
    v_ = 0.0f;
  }
  float update(int32_t counts, uint32_t now_us) {
    // oldest sample sits at head_; replace it with the newest.
    int32_t dc = counts - c_[head_];
    uint32_t dt = now_us - t_[head_];
    c_[head_] = counts;
    t_[head_] = now_us;
    head_ = (uint8_t)((head_ + 1) % WINDOW);
    v_ = dt ? (float)dc * 1e6f / (float)dt : 0.0f;
    return v_;
  }
  float value() const { return v_; }

 private:
  int32_t c_[WINDOW];
  uint32_t t_[WINDOW];
  uint8_t head_;
  float v_;
};

}  // namespace enc
