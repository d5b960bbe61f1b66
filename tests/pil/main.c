/* Processor-in-the-loop program: steps the reference set of pil_reference.h (written by
 * tests/test_pil.py) with the generated quadrotor_step and prints every result as the hex
 * bits of its floats, so that nothing is lost on the way to the host.
 *
 * Output lines (all numbers hex):
 *   S <bytes> <bytes>      stack used by one quadrotor_step call, by painting (libm included), at
 *                          operating point 0 and at pil_stack_x, whose angles of 1e4 rad take
 *                          libm's deepest path (Payne-Hanek argument reduction)
 *   P <i> <x_next[0..NX)>  operating point i stepped once by PIL_DT
 *   T <k> <x[0..NX)>       trajectory state after k steps of PIL_DT (k = 0 is the start)
 *   E <rc dt=0> <rc NULL>  return codes for an invalid dt and a NULL argument
 *   DONE
 * The exit status is 0, or 1 if a call returned an unexpected code (the line says which). */

#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "quadrotor.h"
#include "pil_reference.h"

#define PAINT_BYTES 4096u
#define PAINT_WORD 0xC5A3E1F7u

static void print_row(char tag, int index, const quadrotor_real v[QUADROTOR_NX])
{
  int i;
  printf("%c %x", tag, (unsigned)index);
  for (i = 0; i < QUADROTOR_NX; ++i) {
    uint32_t bits;
    memcpy(&bits, &v[i], sizeof bits);
    printf(" %08lx", (unsigned long)bits);
  }
  printf("\n");
}

/* Paint PAINT_BYTES below the stack pointer, call quadrotor_step once and return how many of
 * those bytes it overwrote.  Nothing else runs (no interrupts are enabled), and Arm's ABI has
 * no red zone, so the painted words below sp belong to the callee alone. */
__attribute__((noinline)) static uint32_t step_stack_bytes(const quadrotor_real x[QUADROTOR_NX],
                                                          const quadrotor_real u[QUADROTOR_NU],
                                                          quadrotor_real x_next[QUADROTOR_NX], int *rc)
{
  uintptr_t sp;
  volatile uint32_t *p, *low;
  __asm volatile("mov %0, sp" : "=r"(sp));
  low = (volatile uint32_t *)(sp - PAINT_BYTES);
  for (p = low; p < (volatile uint32_t *)sp; ++p) *p = PAINT_WORD;
  *rc = quadrotor_step(x, u, PIL_DT, x_next);
  for (p = low; p < (volatile uint32_t *)sp && *p == PAINT_WORD; ++p) {
  }
  return (uint32_t)(sp - (uintptr_t)p);
}

int main(void)
{
  quadrotor_real x[QUADROTOR_NX];
  int i, k, rc, failed = 0;

  {
    int rc_large;
    uint32_t typical = step_stack_bytes(pil_points_x[0], pil_points_u[0], x, &rc);
    uint32_t large = step_stack_bytes(pil_stack_x, pil_trajectory_u, x, &rc_large);
    printf("S %lx %lx\n", (unsigned long)typical, (unsigned long)large);
    if (rc != QUADROTOR_OK || rc_large != QUADROTOR_OK) {
      printf("stack probe: quadrotor_step returned %d, %d\n", rc, rc_large);
      failed = 1;
    }
  }

  for (i = 0; i < PIL_N_POINTS; ++i) {
    rc = quadrotor_step(pil_points_x[i], pil_points_u[i], PIL_DT, x);
    if (rc != QUADROTOR_OK) {
      printf("point %d: quadrotor_step returned %d\n", i, rc);
      failed = 1;
    }
    print_row('P', i, x);
  }

  memcpy(x, pil_trajectory_x0, sizeof x);
  print_row('T', 0, x);
  for (k = 1; k <= PIL_TRAJECTORY_STEPS; ++k) {
    rc = quadrotor_step(x, pil_trajectory_u, PIL_DT, x); /* in place: x_next may alias x */
    if (rc != QUADROTOR_OK) {
      printf("trajectory step %d: quadrotor_step returned %d\n", k, rc);
      failed = 1;
    }
    print_row('T', k, x);
  }

  {
    int rc_dt = quadrotor_step(pil_trajectory_x0, pil_trajectory_u, (quadrotor_real)0, x);
    int rc_null = quadrotor_step(NULL, pil_trajectory_u, PIL_DT, x);
    printf("E %x %x\n", (unsigned)rc_dt, (unsigned)rc_null);
    failed |= rc_dt != QUADROTOR_ERR_DT || rc_null != QUADROTOR_ERR_NULL;
  }
  printf("DONE\n");
  return failed;
}
