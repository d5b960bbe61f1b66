/* Print the limit and rotor macros of a generated header, one "NAME VALUE" per line, so a test
 * can check each against an independent computation.  Also proves they are valid C99 constant
 * expressions of the right kind (compiled under the strict warning flags).
 * Built by tests/test_c_code.py against a generated quadrotor.h. */
#include <stdio.h>

#include "quadrotor.h"

static void rotor(int i, double x, double y, int spin)
{
  printf("ROTOR%d_X %.17g\n", i, x);
  printf("ROTOR%d_Y %.17g\n", i, y);
  printf("ROTOR%d_SPIN %d\n", i, spin);
}

int main(void)
{
  static const int spins[QUADROTOR_N_ROTORS] = {
    QUADROTOR_ROTOR1_SPIN, QUADROTOR_ROTOR2_SPIN, QUADROTOR_ROTOR3_SPIN, QUADROTOR_ROTOR4_SPIN
  };
  printf("V_NOM %.17g\nOMEGA_MAX %.17g\n", (double)QUADROTOR_V_NOM, (double)QUADROTOR_OMEGA_MAX);
#ifdef QUADROTOR_MAX_STABLE_DT
  printf("MAX_STABLE_DT %.17g\n", (double)QUADROTOR_MAX_STABLE_DT);
#else
  printf("MAX_STABLE_DT none\n");
#endif
  printf("N_ROTORS %d\nERR_NONFINITE %d\n", QUADROTOR_N_ROTORS, QUADROTOR_ERR_NONFINITE);
  rotor(1, (double)QUADROTOR_ROTOR1_X, (double)QUADROTOR_ROTOR1_Y, spins[0]);
  rotor(2, (double)QUADROTOR_ROTOR2_X, (double)QUADROTOR_ROTOR2_Y, spins[1]);
  rotor(3, (double)QUADROTOR_ROTOR3_X, (double)QUADROTOR_ROTOR3_Y, spins[2]);
  rotor(4, (double)QUADROTOR_ROTOR4_X, (double)QUADROTOR_ROTOR4_Y, spins[3]);
  return 0;
}
