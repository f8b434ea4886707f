/* QEMU's mps2-an386 (Cortex-M4F): 4 MiB at 0x00000000 used as flash (QEMU
 * loads the ELF there), 4 MiB of RAM at 0x20000000 (hw/arm/mps2.c). Data and
 * bss at the bottom of RAM, the stack at its top, growing down; the runner
 * paints the stack below the caller to find each call's peak. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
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
  } > FLASH

  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

  _data_load = LOADADDR(.data);
  .data :
  {
    _data_start = .;
    *(.data .data.*)
    . = ALIGN(8);
    _data_end = .;
  } > RAM AT > FLASH

  .bss (NOLOAD) :
  {
    _bss_start = .;
    *(.bss .bss.* COMMON)
    . = ALIGN(8);
    _bss_end = .;
  } > RAM

  _stack_top = ORIGIN(RAM) + LENGTH(RAM);
  /* The lowest address the stack may reach: what the runner paints. */
  _stack_limit = _stack_top - 512K;
  ASSERT(_bss_end <= _stack_limit, "static RAM overlaps the stack")
}
