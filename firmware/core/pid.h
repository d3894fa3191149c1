// Discrete velocity PID with feed-forward and anti-windup; time step passed in, no clock.
// Thesis 6.3 (Fig 20): one PID per motor on the joint velocity estimated from the counts.
#pragma once

namespace ctl {

struct Gains {
  float kp;   // pwm per (count/s) of error
  float ki;   // pwm per count of integrated error
  float kd;   // pwm per (count/s^2), on the measurement
  float kff;  // pwm per (count/s) of setpoint
};

class Pid {
 public:
  explicit Pid(Gains g = Gains{0, 0, 0, 0}, float limit = 255.0f)
      : g_(g), limit_(limit) { reset(); }
  void set_gains(const Gains& g) { g_ = g; }
  const Gains& gains() const { return g_; }
  void reset() { integ_ = 0.0f; prev_meas_ = 0.0f; first_ = true; }
  // u = kff r + kp e + ki sum(e dt) - kd d(y)/dt, clamped to +-limit. The integral stops
  // growing while the output is saturated in the direction of the error (anti-windup).
  float update(float setpoint, float measured, float dt);
  // Keeps the integral where it is (a held output must not wind it up).
  float integral() const { return integ_; }

 private:
  Gains g_;
  float limit_;
  float integ_;
  float prev_meas_;
  bool first_;
};

}  // namespace ctl
