/* The paired step rows of `quadgen bench` (sims/benchmark.py, _pair_rows): the quaternion + aero
 * step and the airframes' steps, each against the paper form's.
 *
 * Times P_step of two builds (double, one translation unit each: the paper form, prefix
 * quadrotor, and another build whose header, step function and sizes are given by -D:
 * BENCH_OTHER_HEADER, BENCH_OTHER_STEP, BENCH_OTHER_NX, BENCH_OTHER_NU) in alternating rounds,
 * called through function pointers, from start points given by -D as exact hexadecimal literals
 * (BENCH_X_PAPER, BENCH_U_PAPER, BENCH_X_OTHER, BENCH_U_OTHER).  Prints "paper NS" and
 * "other NS" (the best round) and exits 3 if a round ends non-finite.
 * Usage: bench_pair STEPS_PER_ROUND ROUNDS
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "quadrotor.h"
#include BENCH_OTHER_HEADER

typedef int (*step_fn)(const double *, const double *, double, double *);
static const double x_paper[QUADROTOR_NX] = {BENCH_X_PAPER}, u_paper[QUADROTOR_NU] = {BENCH_U_PAPER};
static const double x_other[BENCH_OTHER_NX] = {BENCH_X_OTHER}, u_other[BENCH_OTHER_NU] = {BENCH_U_OTHER};

static double cpu_ns(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

/* ns per step of one round from x0; 0 if the round ends with a non-finite state. */
static double round_ns(step_fn f, const double *x0, const double *u, int nx, long steps, double *sink)
{
  double x[64], t0, ns;
  long k;
  int i;
  for (i = 0; i < nx; ++i) {
    x[i] = x0[i];
  }
  t0 = cpu_ns();
  for (k = 0; k < steps; ++k) {
    f(x, u, 1e-3, x);
  }
  ns = (cpu_ns() - t0) / (double)steps;
  for (i = 0; i < nx; ++i) {
    if (!isfinite(x[i])) {
      return 0.0;
    }
    *sink += x[i];
  }
  return ns;
}

int main(int argc, char **argv)
{
  volatile step_fn paper_fn = quadrotor_step, other_fn = BENCH_OTHER_STEP;
  double best_paper = 1e300, best_other = 1e300, sink = 0.0;
  long steps;
  int rounds, r;
  if (argc != 3 || QUADROTOR_NX > 64 || BENCH_OTHER_NX > 64) {
    return 2;
  }
  steps = atol(argv[1]);
  rounds = atoi(argv[2]);
  for (r = 0; r < rounds; ++r) {
    double a = round_ns(paper_fn, x_paper, u_paper, QUADROTOR_NX, steps, &sink);
    double b = round_ns(other_fn, x_other, u_other, BENCH_OTHER_NX, steps, &sink);
    if (a == 0.0 || b == 0.0) {
      return 3;
    }
    best_paper = fmin(best_paper, a);
    best_other = fmin(best_other, b);
  }
  printf("paper %.3f\nother %.3f\nsink %.17g\n", best_paper, best_other, sink);
  return 0;
}
