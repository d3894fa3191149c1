#include "pid.h"

namespace ctl {

float Pid::update(float setpoint, float measured, float dt) {
  float e = setpoint - measured;
  float d = 0.0f;
  if (g_.kd != 0.0f && !first_ && dt > 0.0f) d = (measured - prev_meas_) / dt;  // ~700 cycles
  prev_meas_ = measured;
  first_ = false;
  float base = g_.kff * setpoint + g_.kp * e - g_.kd * d;
  float integ = integ_ + g_.ki * e * dt;
  float u = base + integ;
  if (u > limit_) {
    u = limit_;
    if (e < 0.0f) integ_ = integ;  // only unwinding is allowed while saturated high
  } else if (u < -limit_) {
    u = -limit_;
    if (e > 0.0f) integ_ = integ;
  } else {
    integ_ = integ;
  }
  return u;
}

}  // namespace ctl
