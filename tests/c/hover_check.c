/* Hover from the generated trim point for 10 s and check the vehicle stays there.
 * Usage: hover_check DT TOLERANCE   (dt [s], largest allowed |x - x_trim| in any state)
 * Built by tests/test_c_code.py against a generated quadrotor.h / quadrotor.c. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "quadrotor.h"

#define MAX_STEPS 100000

static quadrotor_real inputs[MAX_STEPS * QUADROTOR_NU];
static quadrotor_real states[(MAX_STEPS + 1) * QUADROTOR_NX];

int main(int argc, char **argv)
{
  double dt, tolerance, worst = 0.0;
  int n_steps, k, i, status;
  if (argc != 3) {
    fprintf(stderr, "usage: %s DT TOLERANCE\n", argv[0]);
    return 2;
  }
  dt = atof(argv[1]);
  tolerance = atof(argv[2]);
  n_steps = (int)ceil(10.0 / dt - 1e-9);
  if (n_steps > MAX_STEPS) return 2;
  for (k = 0; k < n_steps; ++k)
    for (i = 0; i < QUADROTOR_NU; ++i) inputs[k * QUADROTOR_NU + i] = quadrotor_trim_u[i];
  status = quadrotor_simulate(quadrotor_trim_x, inputs, n_steps, (quadrotor_real)dt, states);
  if (status != QUADROTOR_OK) {
    fprintf(stderr, "quadrotor_simulate returned %d\n", status);
    return 1;
  }
  for (k = 0; k <= n_steps; ++k)
    for (i = 0; i < QUADROTOR_NX; ++i) {
      double dev = fabs((double)states[k * QUADROTOR_NX + i] - (double)quadrotor_trim_x[i]);
      if (!(dev <= worst)) worst = dev; /* NaN propagates into worst */
    }
  printf("steps %d, t_end %.6g s, max |x - x_trim| %.3e, z_end %.3e m\n", n_steps, n_steps * dt, worst,
         (double)states[n_steps * QUADROTOR_NX + QUADROTOR_STATE_Z]);
  return worst <= tolerance ? 0 : 1;
}
