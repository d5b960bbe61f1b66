/* Hand-written RK4 of the paper-form, speed-input, '+'-frame quadrotor: the baseline of
 * `quadgen bench`.  Written as a control engineer would: f(x, u) holds the mixer (eq. 7),
 * and RK4 calls f four times.  Parameters come in as macros (-DHAND_M=... etc.), so the
 * equations are the same as those of the generated code for the same parameter file.
 *
 * Paper eqs. (9)-(14) with MODEL.md's signs:
 *   x'' = (c phi s theta c psi + s phi s psi) T/m      y'' = (c phi s theta s psi - s phi c psi) T/m
 *   z'' = -g + c phi c theta T/m
 *   phi''   = (theta' psi' (Iy - Iz) - J theta' Or + l b (O4^2 - O2^2)) / Ix
 *   theta'' = (phi' psi' (Iz - Ix) + J phi' Or + l b (O3^2 - O1^2)) / Iy
 *   psi''   = (phi' theta' (Ix - Iy) + d (O1^2 - O2^2 + O3^2 - O4^2)) / Iz,  Or = -O1 + O2 - O3 + O4 */
#include <math.h>

#include "hand_rk4.h"

static void hand_f(const double x[12], const double u[4], double xdot[12])
{
  const double o1 = u[0] * u[0], o2 = u[1] * u[1], o3 = u[2] * u[2], o4 = u[3] * u[3];
  const double thrust = HAND_B * (o1 + o2 + o3 + o4);
  const double omega_r = -u[0] + u[1] - u[2] + u[3];
  const double cphi = cos(x[6]), sphi = sin(x[6]), cth = cos(x[8]), sth = sin(x[8]);
  const double cpsi = cos(x[10]), spsi = sin(x[10]);
  const double p = x[7], q = x[9], r = x[11];
  xdot[0] = x[1];
  xdot[1] = (cphi * sth * cpsi + sphi * spsi) * thrust / HAND_M;
  xdot[2] = x[3];
  xdot[3] = (cphi * sth * spsi - sphi * cpsi) * thrust / HAND_M;
  xdot[4] = x[5];
  xdot[5] = -HAND_G + cphi * cth * thrust / HAND_M;
  xdot[6] = p;
  xdot[7] = (q * r * (HAND_IY - HAND_IZ) - HAND_J * q * omega_r + HAND_L * HAND_B * (o4 - o2)) / HAND_IX;
  xdot[8] = q;
  xdot[9] = (p * r * (HAND_IZ - HAND_IX) + HAND_J * p * omega_r + HAND_L * HAND_B * (o3 - o1)) / HAND_IY;
  xdot[10] = r;
  xdot[11] = (p * q * (HAND_IX - HAND_IY) + HAND_D * (o1 - o2 + o3 - o4)) / HAND_IZ;
}

void hand_step(const double x[12], const double u[4], double dt, double x_next[12])
{
  double k1[12], k2[12], k3[12], k4[12], xt[12];
  int i;
  hand_f(x, u, k1);
  for (i = 0; i < 12; ++i) xt[i] = x[i] + 0.5 * dt * k1[i];
  hand_f(xt, u, k2);
  for (i = 0; i < 12; ++i) xt[i] = x[i] + 0.5 * dt * k2[i];
  hand_f(xt, u, k3);
  for (i = 0; i < 12; ++i) xt[i] = x[i] + dt * k3[i];
  hand_f(xt, u, k4);
  for (i = 0; i < 12; ++i) x_next[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}
