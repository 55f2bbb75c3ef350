/* nRF52832 (DWM1001): 512 KB flash at 0x00000000, 64 KB RAM at 0x20000000.
 * The last two flash pages (0x7E000..0x7FFFF) hold the A/B settings records; the image may not use them. */
MEMORY
{
  FLASH (rx)     : ORIGIN = 0x00000000, LENGTH = 0x7E000
  SETTINGS (r)   : ORIGIN = 0x0007E000, LENGTH = 0x2000
  RAM (rwx)      : ORIGIN = 0x20000000, LENGTH = 64K
}

ENTRY(Reset_Handler)
__settings_start = ORIGIN(SETTINGS);
__stack_size = 4K;

SECTIONS
{
  .text :
  {
    KEEP(*(.isr_vector))
    *(.text*)
    *(.rodata*)
    . = ALIGN(4);
  } > FLASH

  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

  __etext = .;

  .data : AT (__etext)
  {
    __data_start = .;
    *(.data*)
    . = ALIGN(4);
    __data_end = .;
  } > RAM

  .bss (NOLOAD) :
  {
    __bss_start = .;
    *(.bss*)
    *(COMMON)
    . = ALIGN(4);
    __bss_end = .;
  } > RAM

  /* no heap: the firmware never allocates. The stack starts at the end of RAM and may use all that is
   * free; this section only reserves (and accounts for) its guaranteed minimum above .bss. */
  .stack (NOLOAD) :
  {
    . = ALIGN(8);
    . = . + __stack_size;
    __stack_limit = .;
  } > RAM

  __stack_top = ORIGIN(RAM) + LENGTH(RAM);
  ASSERT(__stack_limit <= __stack_top, "RAM overflow: .data + .bss + the minimum stack exceed 64 KB")
}
