/* Time the generated quadrotor_step (double and float builds) against the hand-written RK4.
 * Usage: bench_step STEPS ROUNDS.  Prints "generated NS", "generated_p NS" (quadrotor_step_p at
 * quadrotor_params_default, which must end where quadrotor_step ends: exit 3 if not),
 * "generated_float NS", "hand NS" and "hand_checked NS" (hand_step_checked: the same step behind
 * quadrotor_step's checks, which must return 0 and end where hand_step ends, every state bit
 * for bit: exit 3 if not)
 * (nanoseconds per step, the best of ROUNDS rounds of STEPS steps each), "ratio_median R" (the
 * median over the rounds of generated / hand, each ratio of two runs of one round, side by side:
 * robust to a shared machine's slow spells, which a best-of does not pair),
 * "ratio_checked_median R" (the same of generated / hand_checked, in the same round), "trig_floor NS" (the
 * twelve sincos calls of a step alone, hand_trig_floor: what no scalar step can undercut) and
 * "agreement REL"
 * (largest relative difference of the double trajectories, to show that they integrate the
 * same equations).
 *
 * Fair by construction: the step functions live in their own translation units
 * (quadrotor.c, quadrotor_float.c, hand_rk4.c), compiled with the same flags and linked without
 * LTO, and each is called through a function pointer the compiler cannot see through.  The
 * rounds alternate between them, and time is the thread's CPU time, so a round in which the
 * shared machine descheduled us does not count against one of them. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "hand_rk4.h"
#include "quadrotor.h"
#include "quadrotor_float.h"

typedef int (*double_step)(const double *, const double *, double, double *);
typedef int (*float_step)(const float *, const float *, float, float *);
typedef int (*double_step_p)(const double *, const double *, double, const quadrotor_params *, double *);

static int compare_doubles(const void *a, const void *b)
{
  const double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

static double cpu_ns(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static int hand(const double *x, const double *u, double dt, double *x_next)
{
  hand_step(x, u, dt, x_next);
  return 0;
}

static int hand_checked(const double *x, const double *u, double dt, double *x_next)
{
  return hand_step_checked(x, u, dt, x_next);
}

static int trig_floor(const double *x, const double *u, double dt, double *x_next)
{
  hand_trig_floor(x, u, dt, x_next);
  return 0;
}

/* Roll 0.01 rad, pitch rate -0.02 rad/s: a generic point, where libm's sin and cos take their
 * ordinary path (at exactly zero angles they take a fast one). */
static void start_state(double x[QUADROTOR_NX])
{
  int i;
  for (i = 0; i < QUADROTOR_NX; ++i) {
    x[i] = quadrotor_trim_x[i];
  }
  x[QUADROTOR_STATE_PHI] = 0.01;
  x[QUADROTOR_STATE_THETA_DOT] = -0.02;
}

int main(int argc, char **argv)
{
  const double dt = 1e-3;
  volatile double_step gen_fn = quadrotor_step, hand_fn = hand, checked_fn = hand_checked, trig_fn = trig_floor;
  volatile float_step float_fn = quadrotor_float_step;
  volatile double_step_p gen_p_fn = quadrotor_step_p;
  quadrotor_params params = quadrotor_params_default;
  double best_p = 1e300, best_checked = 1e300, z = 0.0;
  long steps, k;
  int rounds, r, i;
  double best_gen = 1e300, best_hand = 1e300, best_float = 1e300, best_trig = 1e300, worst = 0.0, sink = 0.0;
  double x[QUADROTOR_NX], y[QUADROTOR_NX], u[QUADROTOR_NU];
  float xf[QUADROTOR_FLOAT_NX], uf[QUADROTOR_FLOAT_NU];
  double *ratios, *checked_ratios, median, checked_median;
  if (argc != 3) {
    return 2;
  }
  steps = atol(argv[1]);
  rounds = atoi(argv[2]);
  if (steps < 1 || rounds < 1 || (ratios = malloc((size_t)rounds * sizeof *ratios)) == NULL) {
    return 2;
  }
  if ((checked_ratios = malloc((size_t)rounds * sizeof *checked_ratios)) == NULL) {
    free(ratios);
    return 2;
  }
  for (i = 0; i < QUADROTOR_NU; ++i) {
    u[i] = quadrotor_trim_u[i] * (1.0 + 1e-3 * i);
    uf[i] = (float)u[i];
  }
  for (r = 0; r < rounds; ++r) {
    double t0, gen_round, hand_round, checked_round, hand_end[QUADROTOR_NX];
    int checked_status = 0;
    double_step g = gen_fn, h = hand_fn, hc = checked_fn, tf = trig_fn;
    float_step f = float_fn;
    double_step_p gp = gen_p_fn;
    start_state(x);
    t0 = cpu_ns();
    for (k = 0; k < steps; ++k) {
      g(x, u, dt, x);
    }
    gen_round = (cpu_ns() - t0) / (double)steps;
    best_gen = fmin(best_gen, gen_round);
    z = x[QUADROTOR_STATE_Z];
    start_state(x);
    t0 = cpu_ns();
    for (k = 0; k < steps; ++k) {
      gp(x, u, dt, &params, x);
    }
    best_p = fmin(best_p, (cpu_ns() - t0) / (double)steps);
    if (x[QUADROTOR_STATE_Z] != z) {
      return 3; /* step_p at the default must equal step bit for bit */
    }
    start_state(y);
    t0 = cpu_ns();
    for (k = 0; k < steps; ++k) {
      h(y, u, dt, y);
    }
    hand_round = (cpu_ns() - t0) / (double)steps;
    best_hand = fmin(best_hand, hand_round);
    ratios[r] = gen_round / hand_round;
    memcpy(hand_end, y, sizeof hand_end);
    start_state(y);
    t0 = cpu_ns();
    for (k = 0; k < steps; ++k) {
      checked_status |= hc(y, u, dt, y);
    }
    checked_round = (cpu_ns() - t0) / (double)steps;
    best_checked = fmin(best_checked, checked_round);
    checked_ratios[r] = gen_round / checked_round;
    if ((checked_status != 0) || (memcmp(y, hand_end, sizeof hand_end) != 0)) {
      return 3; /* the checked hand-written step must succeed and equal hand_step bit for bit */
    }
    for (i = 0; i < QUADROTOR_NX; ++i) {
      double rel = fabs(x[i] - y[i]) / (fabs(y[i]) + 1.0);
      if (!(rel <= worst)) {
        worst = rel;
      }
    }
    start_state(y);
    for (i = 0; i < QUADROTOR_NX; ++i) {
      xf[i] = (float)y[i];
    }
    t0 = cpu_ns();
    for (k = 0; k < steps; ++k) {
      f(xf, uf, (float)dt, xf);
    }
    best_float = fmin(best_float, (cpu_ns() - t0) / (double)steps);
    start_state(y);
    t0 = cpu_ns();
    for (k = 0; k < steps; ++k) {
      tf(y, u, dt, y);
    }
    best_trig = fmin(best_trig, (cpu_ns() - t0) / (double)steps);
    sink += x[QUADROTOR_STATE_Z] + y[QUADROTOR_STATE_PHI] + (double)xf[QUADROTOR_FLOAT_STATE_Z];
  }
  qsort(ratios, (size_t)rounds, sizeof *ratios, compare_doubles);
  median = (rounds % 2 == 1) ? ratios[rounds / 2] : 0.5 * (ratios[rounds / 2 - 1] + ratios[rounds / 2]);
  qsort(checked_ratios, (size_t)rounds, sizeof *checked_ratios, compare_doubles);
  checked_median = (rounds % 2 == 1) ? checked_ratios[rounds / 2]
                                     : 0.5 * (checked_ratios[rounds / 2 - 1] + checked_ratios[rounds / 2]);
  free(ratios);
  free(checked_ratios);
  printf("generated %.3f\ngenerated_p %.3f\ngenerated_float %.3f\nhand %.3f\nhand_checked %.3f\nratio_median %.4f\n"
         "ratio_checked_median %.4f\ntrig_floor %.3f\nagreement %.3e\nsink %.17g\n",
         best_gen, best_p, best_float, best_hand, best_checked, median, checked_median, best_trig, worst, sink);
  return 0;
}
