// One motor of the emulated board's plant (falcon_sim.c), pure C with no simavr: the averaged
// DC motor of falcon_twin/motor.py on a rigid shaft, and the true encoder edges it makes.
// firmware/tests/plant_motor.c runs the same functions natively, so the Python test
// (tests/test_emulator_plant.py) checks this plant against the Python one on the same duties.
#ifndef FALCON_SIM_MOTOR_MODEL_H
#define FALCON_SIM_MOTOR_MODEL_H

#include <math.h>

#include "board_pins.h"

// Parameters at the motor shaft: supply V, k_t N m/A, R ohm, i_max A, J kg m^2 (rotor plus
// the leg's lumped inertia reflected through the cable), viscous damping N m s/rad, dry
// friction N m.
typedef struct {
  double supply, kt, R, imax, J, damping, coulomb;
} motor_model_t;

// Advances the shaft angle theta (rad) and speed omega (rad/s) by dt (s) under a signed duty
// in [-1, 1] and an external shaft torque tau_ext (N m). Returns the mean speed over the step.
static inline double motor_model_step(const motor_model_t* p, double duty, double tau_ext,
                                      double* theta, double* omega, double dt) {
  // Averaged H-bridge (thesis 5.2: PWM of the 30 V supply), the model of
  // falcon_twin/motor.py: V = duty * supply,
  // i = clip((V - k_t omega) / R, +-i_max); duty 0 brakes through the back-EMF.
  double cur = (duty * p->supply - p->kt * *omega) / p->R;
  if (cur > p->imax) cur = p->imax;
  if (cur < -p->imax) cur = -p->imax;
  double tau = p->kt * cur - p->damping * *omega + tau_ext;
  // dry friction with stiction: it stops the shaft instead of reversing it
  double w_new;
  if (*omega != 0.0) {
    tau -= p->coulomb * (*omega > 0 ? 1.0 : -1.0);
    w_new = *omega + tau / p->J * dt;
    if ((w_new > 0) != (*omega > 0)) w_new = 0.0;
  } else if (fabs(tau) > p->coulomb) {
    tau -= p->coulomb * (tau > 0 ? 1.0 : -1.0);
    w_new = tau / p->J * dt;
  } else {
    w_new = 0.0;
  }
  double w_mid = 0.5 * (*omega + w_new);
  *omega = w_new;
  *theta += w_mid * dt;
  return w_mid;
}

// True edges of encoder channel A at `phase` slot pitches (board_pins.h: A high over the
// first half of each pitch), the direction taken from the mean speed w_mid of the step:
// `edges` signed rising edges (what the single-channel build counts when its latch is right),
// `rising` all rising edges, `a_edges` signed edges both ways (what x2 decoding counts).
// Returns 1 when the pin level changed (the caller drives the pin).
static inline int motor_encoder_a(double phase, double w_mid, int* level, long long* edges,
                                  long long* rising, long long* a_edges) {
  int now = enc_level_a(phase);
  if (now == *level) return 0;
  *level = now;
  *a_edges += (w_mid >= 0) ? 1 : -1;
  if (now) {
    ++*rising;
    *edges += (w_mid >= 0) ? 1 : -1;
  }
  return 1;
}

#endif
