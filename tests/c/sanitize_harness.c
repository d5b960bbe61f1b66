/* Exercise every generated function under AddressSanitizer and UndefinedBehaviorSanitizer:
 * seeded states and inputs around the trim point, in-place stepping, and every error path.
 * Exit status 0 when every call behaves; the sanitizers abort on any memory or UB error. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "quadrotor_batch.h" /* and quadrotor.h, which it includes */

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
  quadrotor_real xp[QUADROTOR_NX], xnp[QUADROTOR_NX], Jp[QUADROTOR_NX * QUADROTOR_NP];
  quadrotor_real Ap[QUADROTOR_NX * QUADROTOR_NX], Bp[QUADROTOR_NX * QUADROTOR_NU];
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
    CHECK(quadrotor_dynamics_p(x, u, &quadrotor_params_default, xp) == QUADROTOR_OK, "dynamics_p");
    CHECK(quadrotor_step_p(x, u, dt, &quadrotor_params_default, xnp) == QUADROTOR_OK, "step_p");
    CHECK(quadrotor_jacobian_p(x, u, &quadrotor_params_default, Ap, Bp) == QUADROTOR_OK, "jacobian_p");
    CHECK(quadrotor_jacobian_params(x, u, &quadrotor_params_default, Jp) == QUADROTOR_OK, "jacobian_params");
    CHECK(quadrotor_step(x, u, dt, xn) == QUADROTOR_OK, "step");
    CHECK(quadrotor_jacobian(x, u, A, B) == QUADROTOR_OK, "jacobian");
    for (i = 0; i < QUADROTOR_NX; ++i) CHECK(isfinite(xdot[i]) && isfinite(xn[i]), "finite results");
    CHECK(memcmp(xdot, xp, sizeof xp) == 0 && memcmp(xn, xnp, sizeof xnp) == 0, "_p at the default = built-in");
    CHECK(memcmp(A, Ap, sizeof A) == 0 && memcmp(B, Bp, sizeof B) == 0, "jacobian_p at the default = jacobian");
    for (i = 0; i < QUADROTOR_NX * QUADROTOR_NP; ++i) CHECK(isfinite(Jp[i]), "jacobian_params finite");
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
  /* Runtime parameters: the checker and the error paths of the _p forms. */
  {
    quadrotor_params bad = quadrotor_params_default;
    CHECK(quadrotor_params_check(&quadrotor_params_default) == QUADROTOR_OK, "default parameters pass");
    CHECK(quadrotor_params_check(NULL) == QUADROTOR_ERR_NULL, "params_check NULL");
    bad.m = (quadrotor_real)-1;
    CHECK(quadrotor_params_check(&bad) == QUADROTOR_ERR_PARAMS, "m < 0 refused");
    CHECK(quadrotor_step_p(quadrotor_trim_x, quadrotor_trim_u, dt, &bad, xn) == QUADROTOR_ERR_PARAMS, "step_p m < 0");
    CHECK(quadrotor_dynamics_p(quadrotor_trim_x, quadrotor_trim_u, &bad, xn) == QUADROTOR_ERR_PARAMS, "dynamics_p m < 0");
    CHECK(quadrotor_jacobian_p(quadrotor_trim_x, quadrotor_trim_u, &bad, A, B) == QUADROTOR_ERR_PARAMS, "jacobian_p m < 0");
    CHECK(quadrotor_jacobian_params(quadrotor_trim_x, quadrotor_trim_u, &bad, Jp) == QUADROTOR_ERR_PARAMS, "jacobian_params m < 0");
    CHECK(quadrotor_simulate_p(quadrotor_trim_x, useq, 3, dt, &bad, xs) == QUADROTOR_ERR_PARAMS, "simulate_p m < 0");
    bad = quadrotor_params_default;
    bad.Ix = bad.Iy + bad.Iz + bad.Iz;
    CHECK(quadrotor_params_check(&bad) == QUADROTOR_ERR_PARAMS, "triangle inequality refused");
    bad = quadrotor_params_default;
    bad.g = (quadrotor_real)NAN;
    CHECK(quadrotor_params_check(&bad) == QUADROTOR_ERR_PARAMS, "NaN refused");
    CHECK(quadrotor_step_p(quadrotor_trim_x, quadrotor_trim_u, dt, NULL, xn) == QUADROTOR_ERR_NULL, "step_p NULL p");
    CHECK(quadrotor_step_p(quadrotor_trim_x, quadrotor_trim_u, 0, &quadrotor_params_default, xn) == QUADROTOR_ERR_DT, "step_p dt = 0");
    CHECK(quadrotor_simulate_p(quadrotor_trim_x, NULL, 0, dt, &quadrotor_params_default, xs) == QUADROTOR_OK, "simulate_p no steps");
    CHECK(quadrotor_simulate_p(quadrotor_trim_x, useq, -1, dt, &quadrotor_params_default, xs) == QUADROTOR_ERR_N_STEPS, "simulate_p n < 0");
  }
  /* Batches: three runs, the middle one fed a NaN over step 2 (open loop) or started at inf. */
  {
    enum { N = 3 };
    quadrotor_params ps[N];
    quadrotor_real x0s[N * QUADROTOR_NX], K[QUADROTOR_NU * QUADROTOR_NX], lo[QUADROTOR_NU], hi[QUADROTOR_NU];
    quadrotor_real *us = malloc(sizeof(quadrotor_real) * N * STEPS * QUADROTOR_NU);
    quadrotor_real *outs = malloc(sizeof(quadrotor_real) * N * (STEPS + 1) * QUADROTOR_NX);
    int status[N], r;
    CHECK(us && outs, "allocation in the harness");
    for (r = 0; r < N; ++r) {
      ps[r] = quadrotor_params_default;
      for (i = 0; i < QUADROTOR_NX; ++i) x0s[r * QUADROTOR_NX + i] = quadrotor_trim_x[i];
      for (p = 0; p < STEPS * QUADROTOR_NU; ++p) us[r * STEPS * QUADROTOR_NU + p] = quadrotor_trim_u[p % QUADROTOR_NU];
    }
    ps[2].m = ps[2].m * (quadrotor_real)1.1;
    us[(1 * STEPS + 2) * QUADROTOR_NU] = (quadrotor_real)NAN;
    for (p = 0; p < N * (STEPS + 1) * QUADROTOR_NX; ++p) outs[p] = (quadrotor_real)-1;
    CHECK(quadrotor_simulate_batch(N, x0s, us, STEPS, dt, ps, outs, status) == QUADROTOR_OK, "simulate_batch");
    CHECK(status[0] == QUADROTOR_BATCH_DONE && status[1] == 2 && status[2] == QUADROTOR_BATCH_DONE, "batch status");
    CHECK(outs[(1 * (STEPS + 1) + 4) * QUADROTOR_NX] == (quadrotor_real)-1, "batch: a stopped run's later rows not written");
    CHECK(quadrotor_simulate_batch(N, x0s, us, STEPS, dt, NULL, outs, status) == QUADROTOR_OK, "simulate_batch default p");
    CHECK(quadrotor_simulate_batch(-1, x0s, us, STEPS, dt, ps, outs, status) == QUADROTOR_ERR_N_STEPS, "batch n < 0");
    CHECK(quadrotor_simulate_batch(N, x0s, us, STEPS, dt, ps, outs, NULL) == QUADROTOR_ERR_NULL, "batch NULL status");
    CHECK(quadrotor_simulate_batch(N, x0s, us, STEPS, -dt, ps, outs, status) == QUADROTOR_ERR_DT, "batch dt < 0");
    ps[1].m = 0; /* every model has m > 0 (l only the shorthand frames) */
    CHECK(quadrotor_simulate_batch(N, x0s, us, STEPS, dt, ps, outs, status) == QUADROTOR_ERR_PARAMS, "batch m = 0");
    ps[1].m = quadrotor_params_default.m;
    for (i = 0; i < QUADROTOR_NU * QUADROTOR_NX; ++i) K[i] = 0;
    for (i = 0; i < QUADROTOR_NU; ++i) {
      lo[i] = quadrotor_trim_u[i] - (quadrotor_real)1;
      hi[i] = quadrotor_trim_u[i] + (quadrotor_real)1;
    }
    x0s[1 * QUADROTOR_NX] = (quadrotor_real)INFINITY;
    CHECK(quadrotor_simulate_feedback(N, x0s, ps, STEPS / 5, 5, dt, K, quadrotor_trim_x, quadrotor_trim_u, lo, hi, outs,
                                      status) == QUADROTOR_OK, "simulate_feedback");
    CHECK(status[0] == QUADROTOR_BATCH_DONE && status[1] == 0 && status[2] == QUADROTOR_BATCH_DONE, "feedback status");
    CHECK(quadrotor_simulate_feedback(N, x0s, ps, STEPS, 0, dt, K, quadrotor_trim_x, quadrotor_trim_u, lo, hi, outs,
                                      status) == QUADROTOR_ERR_N_STEPS, "feedback n_sub = 0");
    CHECK(quadrotor_simulate_feedback(N, x0s, ps, STEPS, 1, dt, NULL, quadrotor_trim_x, quadrotor_trim_u, lo, hi, outs,
                                      status) == QUADROTOR_ERR_NULL, "feedback NULL K");
    free(us);
    free(outs);
  }
  free(useq);
  free(xs);
  printf("sanitized harness: %d points, all checks passed\n", POINTS);
  return 0;
}
