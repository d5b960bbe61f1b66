/* The hand-written baseline of `quadgen bench` (see hand_rk4.c). */
#ifndef HAND_RK4_H
#define HAND_RK4_H
void hand_step(const double x[12], const double u[4], double dt, double x_next[12]);
int hand_step_checked(const double x[12], const double u[4], double dt, double x_next[12]);
void hand_trig_floor(const double x[12], const double u[4], double dt, double x_next[12]);
#endif
