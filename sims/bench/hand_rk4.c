/* Hand-written RK4 of the paper-form, speed-input, '+'-frame quadrotor: the baseline of
 * `quadgen bench`, written as an embedded expert would write it for speed:
 *   - one function: the four RK4 stages are expanded in place (HAND_STAGE), nothing is called
 *     but libm, so the compiler sees the whole step;
 *   - the mixer runs once per step, and every parameter quotient (T/m, tau/I, J Or/I,
 *     (Iy - Iz)/Ix, ...) is formed once, outside the stages;
 *   - one sin and one cos per angle per stage (the compiler pairs them into sincos).
 * Parameters come in as macros (-DHAND_M=... etc.), so the equations are the same as those of
 * the generated code for the same parameter file.
 *
 * Paper eqs. (9)-(14) with MODEL.md's signs:
 *   x'' = (c phi s theta c psi + s phi s psi) T/m      y'' = (c phi s theta s psi - s phi c psi) T/m
 *   z'' = -g + c phi c theta T/m
 *   phi''   = (theta' psi' (Iy - Iz) - J theta' Or + l b (O4^2 - O2^2)) / Ix
 *   theta'' = (phi' psi' (Iz - Ix) + J phi' Or + l b (O3^2 - O1^2)) / Iy
 *   psi''   = (phi' theta' (Ix - Iy) + d (O1^2 - O2^2 + O3^2 - O4^2)) / Iz,  Or = -O1 + O2 - O3 + O4
 * State order: x, x', y, y', z, z', phi, phi', theta, theta', psi, psi'. */
#include <math.h>
#include <stddef.h>

#include "hand_rk4.h"

/* xdot of the state s (an array of 12) into k (an array of 12), with the step's mixer terms. */
#define HAND_STAGE(s, k)                                                                 \
  do {                                                                                   \
    const double cphi = cos((s)[6]), sphi = sin((s)[6]);                                 \
    const double cth = cos((s)[8]), sth = sin((s)[8]);                                   \
    const double cpsi = cos((s)[10]), spsi = sin((s)[10]);                               \
    const double cphi_sth = cphi * sth;                                                  \
    (k)[0] = (s)[1];                                                                     \
    (k)[1] = (cphi_sth * cpsi + sphi * spsi) * thrust_m;                                 \
    (k)[2] = (s)[3];                                                                     \
    (k)[3] = (cphi_sth * spsi - sphi * cpsi) * thrust_m;                                 \
    (k)[4] = (s)[5];                                                                     \
    (k)[5] = cphi * cth * thrust_m - HAND_G;                                             \
    (k)[6] = (s)[7];                                                                     \
    (k)[7] = (s)[9] * ((s)[11] * iyz_x - gyro_x) + roll;                                 \
    (k)[8] = (s)[9];                                                                     \
    (k)[9] = (s)[7] * ((s)[11] * izx_y + gyro_y) + pitch;                                \
    (k)[10] = (s)[11];                                                                   \
    (k)[11] = (s)[7] * (s)[9] * ixy_z + yaw;                                             \
  } while (0)

/* The step itself, inlined into both entry points below (hand_step and hand_step_checked), so
 * that each is one function as an expert writes it. */
static inline __attribute__((always_inline)) void hand_rk4(const double x[12], const double u[4], double dt, double x_next[12])
{
  /* The mixer and every parameter quotient, once per step. */
  const double o1 = u[0] * u[0], o2 = u[1] * u[1], o3 = u[2] * u[2], o4 = u[3] * u[3];
  const double omega_r = -u[0] + u[1] - u[2] + u[3];
  const double thrust_m = HAND_B * (o1 + o2 + o3 + o4) * (1.0 / HAND_M);
  const double roll = HAND_L * HAND_B * (o4 - o2) * (1.0 / HAND_IX);
  const double pitch = HAND_L * HAND_B * (o3 - o1) * (1.0 / HAND_IY);
  const double yaw = HAND_D * (o1 - o2 + o3 - o4) * (1.0 / HAND_IZ);
  const double gyro_x = HAND_J * omega_r * (1.0 / HAND_IX);
  const double gyro_y = HAND_J * omega_r * (1.0 / HAND_IY);
  const double iyz_x = (HAND_IY - HAND_IZ) / HAND_IX;
  const double izx_y = (HAND_IZ - HAND_IX) / HAND_IY;
  const double ixy_z = (HAND_IX - HAND_IY) / HAND_IZ;
  const double half = 0.5 * dt, sixth = dt / 6.0;
  double k1[12], k2[12], k3[12], k4[12], s[12];
  int i;
  HAND_STAGE(x, k1);
  for (i = 0; i < 12; ++i) {
    s[i] = x[i] + half * k1[i];
  }
  HAND_STAGE(s, k2);
  for (i = 0; i < 12; ++i) {
    s[i] = x[i] + half * k2[i];
  }
  HAND_STAGE(s, k3);
  for (i = 0; i < 12; ++i) {
    s[i] = x[i] + dt * k3[i];
  }
  HAND_STAGE(s, k4);
  for (i = 0; i < 12; ++i) {
    x_next[i] = x[i] + sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
  }
}

void hand_step(const double x[12], const double u[4], double dt, double x_next[12])
{
  hand_rk4(x, u, dt, x_next);
}

/* The same step behind the generated P_step's contract and its checks: 1 for a NULL pointer, 2
 * for a dt that is not a finite number > 0, 4 if an element of x_next is NaN or infinite (the
 * sums of x_next[i] * 0 over even and odd i, after the step), else 0.  The bench times it beside
 * hand_step, so that the cost of the checks is measured apart from the arithmetic. */
int hand_step_checked(const double x[12], const double u[4], double dt, double x_next[12])
{
  int status = 0;
  int i;
  if ((x == NULL) || (u == NULL) || (x_next == NULL)) {
    status = 1;
  } else if (!(dt > 0.0) || (isfinite(dt) == 0)) {
    status = 2;
  } else {
    double zeros_even = 0.0, zeros_odd = 0.0;
    hand_rk4(x, u, dt, x_next);
    for (i = 0; i < 12; i += 2) {
      zeros_even = zeros_even + (x_next[i] * 0.0);
      zeros_odd = zeros_odd + (x_next[i + 1] * 0.0);
    }
    if (isnan(zeros_even + zeros_odd) != 0) {
      status = 4;
    }
  }
  return status;
}

/* The trigonometry of one step alone: the sin and cos of the three angles at each of the four
 * stages (twelve sincos calls), each stage's angles moved by the previous stage's values as the
 * RK4 stages are, and nothing else of the step.  No scalar step of these equations can cost
 * less: the floor that `quadgen bench` sets beside the steps and C simulate.  x_next is x with
 * the angles moved (by about 1e-9 rad), so that consecutive calls form one dependent chain. */
void hand_trig_floor(const double x[12], const double u[4], double dt, double x_next[12])
{
  double phi = x[6], theta = x[8], psi = x[10];
  int stage, i;
  (void)u;
  for (stage = 0; stage < 4; ++stage) {
    const double cphi = cos(phi), sphi = sin(phi);
    const double cth = cos(theta), sth = sin(theta);
    const double cpsi = cos(psi), spsi = sin(psi);
    phi += dt * 1e-6 * (cphi * sth);
    theta += dt * 1e-6 * (cth * spsi);
    psi += dt * 1e-6 * (cpsi * sphi);
  }
  for (i = 0; i < 12; ++i) {
    x_next[i] = x[i];
  }
  x_next[6] = phi;
  x_next[8] = theta;
  x_next[10] = psi;
}
