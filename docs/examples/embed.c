/* embed.c: the generated model in a control loop, as firmware would run it.
 *
 * Starts at the hover trim (quadrotor_trim_x, quadrotor_trim_u), raises every rotor speed by
 * 5 % for 1 s in steps of 1 ms, and checks the status of every step.  Build and run:
 *
 *   cc -std=c99 -Wall -Wextra -Wpedantic -Wconversion -Wshadow -Wcast-qual -Werror -Igenerated \
 *      embed.c generated/quadrotor.c -lm -o embed
 *   ./embed
 */
#include <stdio.h>

#include "quadrotor.h"

int main(void)
{
    quadrotor_real x[QUADROTOR_NX];
    quadrotor_real u[QUADROTOR_NU];
    const quadrotor_real dt = 0.001; /* [s], one control period */
    int i, k;

    for (i = 0; i < QUADROTOR_NX; ++i) {
        x[i] = quadrotor_trim_x[i];
    }
    for (i = 0; i < QUADROTOR_NU; ++i) {
        u[i] = 1.05 * quadrotor_trim_u[i]; /* rotor speeds [rad/s], 5 % above hover */
    }
    for (k = 0; k < 1000; ++k) {
        /* x_next may be the same array as x */
        int status = quadrotor_step(x, u, dt, x);
        if (status != QUADROTOR_OK) {
            fprintf(stderr, "quadrotor_step failed at step %d with status %d\n", k, status);
            return 1;
        }
    }
    printf("t = %.3f s: z = %.6f m, z_dot = %.6f m/s, phi = %.3g rad\n", 1000 * dt,
           (double)x[QUADROTOR_STATE_Z], (double)x[QUADROTOR_STATE_Z_DOT], (double)x[QUADROTOR_STATE_PHI]);
    return 0;
}
