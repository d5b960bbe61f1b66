/* Linker script for QEMU's mps2-an386 (Cortex-M4F on an MPS2 board, FPGA image AN386).
 * QEMU gives this machine the AN385 memory map (hw/arm/mps2.c):
 *   0x00000000 .. 0x003fffff  ZBT SSRAM1, 4 MiB: the vector table (VTOR resets to 0) and code
 *   0x20000000 .. 0x203fffff  ZBT SSRAM2&3, 4 MiB: data, bss, heap and stack
 * QEMU loads the ELF's segments at their load addresses, so .data could stay where it runs;
 * it is still placed in SSRAM1 and copied by the reset handler, as on a real part with flash. */

MEMORY
{
  CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(reset_handler)

SECTIONS
{
  .text :
  {
    KEEP(*(.vectors))
    *(.text .text.*)
    *(.rodata .rodata.*)
    . = ALIGN(4);
  } > CODE

  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > CODE

  .data : ALIGN(4)
  {
    __data_start = .;
    *(.data .data.*)
    . = ALIGN(4);
    __data_end = .;
  } > RAM AT > CODE
  __data_load = LOADADDR(.data);

  .bss (NOLOAD) : ALIGN(4)
  {
    __bss_start__ = .;
    *(.bss .bss.* COMMON)
    . = ALIGN(4);
    __bss_end__ = .;
  } > RAM

  /* newlib's _sbrk grows the heap from `end` towards the stack pointer. */
  end = ALIGN(8);
  __stack_top = ORIGIN(RAM) + LENGTH(RAM);
}
