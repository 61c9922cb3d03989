/* QEMU mps2-an500 (ARM AN500, Cortex-M7): ZBT SSRAM1 holds the code, ZBT SSRAM2/3 the data.
   The sizes that matter for a real part are reported against an STM32H7 by
   scripts/mcu-size (2 MB flash, 1 MB RAM), not these. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
