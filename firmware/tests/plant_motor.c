// The emulated board's motor plant (sim/motor_model.h, what falcon_sim.c integrates every
// plant step) run natively on a duty sequence: the C side of the check of the C plant
// against the Python plant (tests/test_emulator_plant.py).
//
//   plant_motor [--supply V --kt K --R OHM --imax A --J KGM2 --damping NMS --coulomb NM
//                --slots N --ratio R --plant-dt S --theta0 A,B,C]   (falcon_sim's options)
//
// stdin, one line per interval:  d0 d1 d2 steps   (signed duties, held for `steps` plant steps)
// stdout, one line per interval, per motor: joint angle (rad), joint speed (rad/s), signed
// rising edges, signed edges of channel A (the single and x2 builds' true counts).
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim/motor_model.h"

int main(int argc, char** argv) {
  motor_model_t p = {30.0, 0.030, 8.0, 2.0, 5e-6, 2e-6, 1e-3};
  double slots = 320, ratio = 110.0 / 14.25, dt = 4e-6, theta0[3] = {0.3, 0.2, 0.4};
  for (int k = 1; k + 1 < argc; k += 2) {
    const char *a = argv[k], *v = argv[k + 1];
    if (!strcmp(a, "--supply")) p.supply = atof(v);
    else if (!strcmp(a, "--kt")) p.kt = atof(v);
    else if (!strcmp(a, "--R")) p.R = atof(v);
    else if (!strcmp(a, "--imax")) p.imax = atof(v);
    else if (!strcmp(a, "--J")) p.J = atof(v);
    else if (!strcmp(a, "--damping")) p.damping = atof(v);
    else if (!strcmp(a, "--coulomb")) p.coulomb = atof(v);
    else if (!strcmp(a, "--slots")) slots = atof(v);
    else if (!strcmp(a, "--ratio")) ratio = atof(v);
    else if (!strcmp(a, "--plant-dt")) dt = atof(v);
    else if (!strcmp(a, "--theta0")) {
      if (sscanf(v, "%lf,%lf,%lf", &theta0[0], &theta0[1], &theta0[2]) != 3) return 2;
    } else {
      fprintf(stderr, "plant_motor: unknown option %s\n", a);
      return 2;
    }
  }
  double theta[3], omega[3] = {0, 0, 0};
  int level[3];
  long long edges[3] = {0, 0, 0}, rising[3] = {0, 0, 0}, a_edges[3] = {0, 0, 0};
  for (int i = 0; i < 3; ++i) {
    theta[i] = theta0[i] * ratio;
    level[i] = enc_level_a(theta[i] * slots / (2.0 * M_PI));
  }
  double d[3];
  long steps;
  while (scanf("%lf %lf %lf %ld", &d[0], &d[1], &d[2], &steps) == 4) {
    for (long s = 0; s < steps; ++s) {
      for (int i = 0; i < 3; ++i) {
        double w_mid = motor_model_step(&p, d[i], 0.0, &theta[i], &omega[i], dt);
        motor_encoder_a(theta[i] * slots / (2.0 * M_PI), w_mid, &level[i], &edges[i],
                        &rising[i], &a_edges[i]);
      }
    }
    for (int i = 0; i < 3; ++i)
      printf("%s%.17g %.17g %lld %lld", i ? " " : "", theta[i] / ratio, omega[i] / ratio,
             edges[i], a_edges[i]);
    printf("\n");
  }
  return 0;
}
