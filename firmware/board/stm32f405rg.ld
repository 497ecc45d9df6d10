/* Linker script for the STM32F405xG (1 MB flash, 192 KB RAM).
 *
 * The paper names an "STM32F405RB"; ST's STM32F405/407 datasheet (DS8626)
 * offers the F405 with flash code E (512 KB) or G (1 MB) only, and the issue
 * gives 1 MB and 192 KB, which is the STM32F405RG (LQFP64). Memory map, RM0090
 * section 2.3 and DS8626 Figure 18:
 *   flash   0x0800 0000, 1024 KB (sectors 0-3 16 KB, 4 64 KB, 5-11 128 KB)
 *   SRAM1   0x2000 0000, 112 KB, and SRAM2 0x2001 C000, 16 KB: contiguous,
 *           so one 128 KB region
 *   CCM     0x1000 0000, 64 KB of core-coupled data RAM: CPU data bus only
 *           (no DMA, no instruction fetch)
 * 112 + 16 + 64 = 192 KB. (The 4 KB backup SRAM at 0x4002 4000 is not used.)
 *
 * Placement: code and constants in flash; .data/.bss and the main stack in
 * SRAM; the CCM holds exactly the profile table (16384 float32 = 64 KB,
 * section .ccm), read by the control interrupt every cycle.
 */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
    SRAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
    CCM   (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

_stack_size = 8K; /* measured need is far lower (no recursion, no large locals in handlers) */
_estack = ORIGIN(SRAM) + LENGTH(SRAM);

SECTIONS
{
    .isr_vector : ALIGN(4)
    {
        KEEP(*(.isr_vector))
    } > FLASH

    .text : ALIGN(4)
    {
        *(.text .text.*)
        *(.rodata .rodata.*)
        KEEP(*(.init))
        KEEP(*(.fini))
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    .data : ALIGN(4)
    {
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > SRAM AT > FLASH
    _sidata = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4)
    {
        _sbss = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > SRAM

    /* Reserve the stack below _estack, so an SRAM overflow is a link error. */
    .stack (NOLOAD) : ALIGN(8)
    {
        . = . + _stack_size;
    } > SRAM
    ASSERT(ADDR(.stack) + SIZEOF(.stack) <= _estack, "SRAM overflow: no room for the stack")

    .ccm (NOLOAD) : ALIGN(4)
    {
        _sccm = .;
        *(.ccm .ccm.*)
        . = ALIGN(4);
        _eccm = .;
    } > CCM
}
