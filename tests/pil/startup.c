/* Minimal start-up for a Cortex-M4F under QEMU (mps2-an386) with newlib's semihosting
 * (rdimon).  The vector table holds the initial stack pointer and the reset handler; the
 * reset handler grants the FPU, copies .data, zeroes .bss, opens the semihosting handles and
 * returns main()'s status to the host through exit() (SYS_EXIT_EXTENDED under QEMU). */

#include <stdint.h>
#include <stdlib.h>
#include <unistd.h>

extern uint32_t __data_start, __data_end, __data_load, __bss_start__, __bss_end__, __stack_top;
extern void initialise_monitor_handles(void);
extern int main(void);

void reset_handler(void);
void fault_handler(void);

/* Cortex-M4 core vectors; this program enables no interrupts. */
__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(uintptr_t)&__stack_top, /* initial main stack pointer */
    reset_handler,
    fault_handler, /* NMI */
    fault_handler, /* HardFault */
    fault_handler, /* MemManage */
    fault_handler, /* BusFault */
    fault_handler, /* UsageFault (e.g. an FPU instruction with the FPU off) */
};

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

void reset_handler(void)
{
  uint32_t *src = &__data_load, *dst;
  /* Full access to coprocessors 10 and 11 (the FPU), before any floating-point instruction. */
  SCB_CPACR |= (3u << 20) | (3u << 22);
  __asm volatile("dsb\n\tisb" ::: "memory");
  for (dst = &__data_start; dst < &__data_end; ++dst) *dst = *src++;
  for (dst = &__bss_start__; dst < &__bss_end__; ++dst) *dst = 0u;
  initialise_monitor_handles();
  exit(main());
}

/* exit() runs newlib's __libc_fini_array, which ends in _fini (crti.o's, left out with
 * -nostartfiles); this C program has no destructors. */
void _fini(void);
void _fini(void)
{
}

/* A fault ends the run with a distinct status instead of hanging QEMU until the timeout. */
void fault_handler(void)
{
  _exit(99);
}
