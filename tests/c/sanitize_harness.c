/* Exercise every generated function under AddressSanitizer and UndefinedBehaviorSanitizer:
 * seeded states and inputs around the trim point, in-place stepping, and every error path.
 * Exit status 0 when every call behaves; the sanitizers abort on any memory or UB error. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "quadrotor.h"

#define CHECK(cond, what) do { if (!(cond)) { fprintf(stderr, "FAILED: %s\n", what); return 1; } } while (0)

static unsigned long long lcg_state = 20261213ULL;

static double uniform(double lo, double hi)
{
  lcg_state = lcg_state * 6364136223846793005ULL + 1442695040888963407ULL;
  return lo + (hi - lo) * (double)(lcg_state >> 11) / 9007199254740992.0;
}

int main(void)
{
  enum { POINTS = 500, STEPS = 50 };
  quadrotor_real x[QUADROTOR_NX], u[QUADROTOR_NU], xdot[QUADROTOR_NX], xn[QUADROTOR_NX];
  quadrotor_real A[QUADROTOR_NX * QUADROTOR_NX], B[QUADROTOR_NX * QUADROTOR_NU];
  quadrotor_real *useq = malloc(sizeof(quadrotor_real) * STEPS * QUADROTOR_NU);
  quadrotor_real *xs = malloc(sizeof(quadrotor_real) * (STEPS + 1) * QUADROTOR_NX);
  const quadrotor_real dt = (quadrotor_real)1e-4;
  int p, i;
  CHECK(useq && xs, "allocation in the harness");
  for (p = 0; p < POINTS; ++p) {
    for (i = 0; i < QUADROTOR_NX; ++i) x[i] = quadrotor_trim_x[i] * (quadrotor_real)uniform(0.8, 1.2) + (quadrotor_real)uniform(-0.3, 0.3);
    for (i = 0; i < QUADROTOR_NU; ++i) u[i] = quadrotor_trim_u[i] * (quadrotor_real)uniform(0.9, 1.1);
    if (QUADROTOR_NU == 4 && quadrotor_trim_u[1] == 0) { /* wrench inputs: keep the moments small */
      for (i = 1; i < QUADROTOR_NU; ++i) u[i] = (quadrotor_real)uniform(-1e-3, 1e-3);
    }
    CHECK(quadrotor_dynamics(x, u, xdot) == QUADROTOR_OK, "dynamics");
    CHECK(quadrotor_step(x, u, dt, xn) == QUADROTOR_OK, "step");
    CHECK(quadrotor_jacobian(x, u, A, B) == QUADROTOR_OK, "jacobian");
    for (i = 0; i < QUADROTOR_NX; ++i) CHECK(isfinite(xdot[i]) && isfinite(xn[i]), "finite results");
    memcpy(xs, x, sizeof x);
    CHECK(quadrotor_step(xs, u, dt, xs) == QUADROTOR_OK, "in-place step");
    for (i = 0; i < QUADROTOR_NX; ++i) CHECK(xs[i] == xn[i], "in-place step equals out-of-place step");
  }
  for (p = 0; p < STEPS * QUADROTOR_NU; ++p) useq[p] = quadrotor_trim_u[p % QUADROTOR_NU];
  CHECK(quadrotor_simulate(quadrotor_trim_x, useq, STEPS, dt, xs) == QUADROTOR_OK, "simulate");
  CHECK(quadrotor_simulate(quadrotor_trim_x, NULL, 0, dt, xs) == QUADROTOR_OK, "simulate with no steps");
  /* Error paths. */
  CHECK(quadrotor_dynamics(NULL, u, xdot) == QUADROTOR_ERR_NULL, "dynamics NULL x");
  CHECK(quadrotor_dynamics(x, NULL, xdot) == QUADROTOR_ERR_NULL, "dynamics NULL u");
  CHECK(quadrotor_dynamics(x, u, NULL) == QUADROTOR_ERR_NULL, "dynamics NULL xdot");
  CHECK(quadrotor_step(x, u, dt, NULL) == QUADROTOR_ERR_NULL, "step NULL x_next");
  CHECK(quadrotor_step(x, u, 0, xn) == QUADROTOR_ERR_DT, "step dt = 0");
  CHECK(quadrotor_step(x, u, -dt, xn) == QUADROTOR_ERR_DT, "step dt < 0");
  CHECK(quadrotor_step(x, u, (quadrotor_real)NAN, xn) == QUADROTOR_ERR_DT, "step dt NaN");
  CHECK(quadrotor_step(x, u, (quadrotor_real)INFINITY, xn) == QUADROTOR_ERR_DT, "step dt inf");
  CHECK(quadrotor_jacobian(x, u, A, NULL) == QUADROTOR_ERR_NULL, "jacobian NULL B");
  CHECK(quadrotor_simulate(x, NULL, 3, dt, xs) == QUADROTOR_ERR_NULL, "simulate NULL u");
  CHECK(quadrotor_simulate(NULL, useq, 3, dt, xs) == QUADROTOR_ERR_NULL, "simulate NULL x0");
  CHECK(quadrotor_simulate(x, useq, -1, dt, xs) == QUADROTOR_ERR_N_STEPS, "simulate n_steps < 0");
  CHECK(quadrotor_simulate(x, useq, 3, (quadrotor_real)NAN, xs) == QUADROTOR_ERR_DT, "simulate dt NaN");
  /* Non-finite results: a NaN input gives QUADROTOR_ERR_NONFINITE; simulate stops at that step. */
  for (i = 0; i < QUADROTOR_NU; ++i) u[i] = quadrotor_trim_u[i];
  u[0] = (quadrotor_real)NAN;
  CHECK(quadrotor_step(quadrotor_trim_x, u, dt, xn) == QUADROTOR_ERR_NONFINITE, "step NaN input");
  x[0] = (quadrotor_real)INFINITY;
  CHECK(quadrotor_step(x, quadrotor_trim_u, dt, xn) == QUADROTOR_ERR_NONFINITE, "step infinite state");
  for (p = 0; p < (STEPS + 1) * QUADROTOR_NX; ++p) xs[p] = (quadrotor_real)-1;
  useq[2 * QUADROTOR_NU + 1] = (quadrotor_real)NAN; /* over step 2 */
  CHECK(quadrotor_simulate(quadrotor_trim_x, useq, STEPS, dt, xs) == QUADROTOR_ERR_NONFINITE, "simulate NaN input");
  for (p = 0; p < 3 * QUADROTOR_NX; ++p) CHECK(isfinite(xs[p]), "simulate: rows 0..2 finite");
  for (i = 0, p = 0; i < QUADROTOR_NX; ++i) p += !isfinite(xs[3 * QUADROTOR_NX + i]);
  CHECK(p > 0, "simulate: row 3 holds the non-finite state");
  for (p = 4 * QUADROTOR_NX; p < (STEPS + 1) * QUADROTOR_NX; ++p) CHECK(xs[p] == (quadrotor_real)-1, "simulate: later rows not written");
  free(useq);
  free(xs);
  printf("sanitized harness: %d points, all checks passed\n", POINTS);
  return 0;
}
