/* Time the generated quadrotor_step against the hand-written RK4, in one process.
 * Usage: bench_step STEPS REPEATS.  Prints "generated NS" and "hand NS" (best of REPEATS,
 * nanoseconds per step) and "agreement REL" (largest relative difference of the two
 * trajectories, to show that they integrate the same equations). */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "hand_rk4.h"
#include "quadrotor.h"

static double now_ns(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static void start_state(double x[QUADROTOR_NX])
{
  int i;
  for (i = 0; i < QUADROTOR_NX; ++i) x[i] = quadrotor_trim_x[i];
  x[QUADROTOR_STATE_PHI] = 0.01;
  x[QUADROTOR_STATE_THETA_DOT] = -0.02;
}

int main(int argc, char **argv)
{
  const double dt = 1e-3;
  long steps, k;
  int repeats, r, i;
  double best_gen = 1e300, best_hand = 1e300, worst = 0.0;
  double x[QUADROTOR_NX], y[QUADROTOR_NX], u[QUADROTOR_NU];
  if (argc != 3) return 2;
  steps = atol(argv[1]);
  repeats = atoi(argv[2]);
  for (i = 0; i < QUADROTOR_NU; ++i) u[i] = quadrotor_trim_u[i] * (1.0 + 1e-3 * i);
  for (r = 0; r < repeats; ++r) {
    double t0, t1;
    start_state(x);
    t0 = now_ns();
    for (k = 0; k < steps; ++k) quadrotor_step(x, u, dt, x);
    t1 = now_ns();
    if ((t1 - t0) / steps < best_gen) best_gen = (t1 - t0) / steps;
    start_state(y);
    t0 = now_ns();
    for (k = 0; k < steps; ++k) hand_step(y, u, dt, y);
    t1 = now_ns();
    if ((t1 - t0) / steps < best_hand) best_hand = (t1 - t0) / steps;
    for (i = 0; i < QUADROTOR_NX; ++i) {
      double rel = fabs(x[i] - y[i]) / (fabs(y[i]) + 1.0);
      if (!(rel <= worst)) worst = rel;
    }
  }
  printf("generated %.3f\nhand %.3f\nagreement %.3e\nsink %.17g\n", best_gen, best_hand, worst, x[4] + y[4]);
  return 0;
}
