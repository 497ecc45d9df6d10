/* Start-up for the STM32F405: the vector table and the reset handler.
 *
 * The Cortex-M4 loads the stack pointer from word 0 of the vector table and
 * jumps to word 1 (ARMv7-M ARM, B1.5.5). Reset_Handler then turns the FPU on
 * before any float instruction can run (the core resets with CP10/CP11
 * denied, and a float instruction would fault), copies .data from flash to
 * SRAM and zeroes .bss, then calls main. Handlers not written elsewhere fall
 * to Default_Handler, which turns the motor bridge off first: a fault must
 * not leave the motor driven.
 */
#include <stdint.h>

#include "board.h"
#include "stm32f405.h"

extern uint32_t _sidata[], _sdata[], _edata[], _sbss[], _ebss[], _sccm[], _eccm[], _estack[];
int main(void);

void Reset_Handler(void);
void Default_Handler(void);

/* The loops below must stay loops, not calls to memcpy/memset (which are fine
 * today but would run before .data exists if they ever used a global). */
__attribute__((optimize("no-tree-loop-distribute-patterns"))) void Reset_Handler(void)
{
    SCB->CPACR |= SCB_CPACR_CP10_CP11_FULL; /* FPU: full access for privileged and user code */
    __asm__ volatile("dsb\n isb" ::: "memory");
    for (uint32_t *src = _sidata, *dst = _sdata; dst < _edata;)
        *dst++ = *src++;
    for (uint32_t *dst = _sbss; dst < _ebss;)
        *dst++ = 0;
    for (uint32_t *dst = _sccm; dst < _eccm;) /* the profile table: a defined start */
        *dst++ = 0;
    SCB->VTOR = FLASH_BASE; /* our table, wherever the boot pins mapped address 0 */
    main();
    for (;;)
        ;
}

void Default_Handler(void)
{
    board_motor_off();
    for (;;)
        ; /* halt here; a debugger shows which exception (IPSR) brought us */
}

#define WEAK_DEFAULT __attribute__((weak, alias("Default_Handler")))
void NMI_Handler(void) WEAK_DEFAULT;
void HardFault_Handler(void) WEAK_DEFAULT;
void MemManage_Handler(void) WEAK_DEFAULT;
void BusFault_Handler(void) WEAK_DEFAULT;
void UsageFault_Handler(void) WEAK_DEFAULT;
void SVC_Handler(void) WEAK_DEFAULT;
void DebugMon_Handler(void) WEAK_DEFAULT;
void PendSV_Handler(void) WEAK_DEFAULT;
void SysTick_Handler(void) WEAK_DEFAULT;
void TIM6_DAC_IRQHandler(void) WEAK_DEFAULT;
void OTG_FS_IRQHandler(void) WEAK_DEFAULT;

typedef void (*vector_t)(void);

/* 16 core exceptions, then the 82 STM32F405 interrupts (RM0090 Table 61). The
 * range initialiser fills every interrupt with Default_Handler and the two used
 * ones are then named; GCC documents that a later designator overrides. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Woverride-init"
__attribute__((section(".isr_vector"), used)) const vector_t vector_table[16 + IRQ_COUNT] = {
    (vector_t)(uintptr_t)_estack, /* initial main stack pointer */
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0, 0, 0, 0, /* reserved */
    SVC_Handler,
    DebugMon_Handler,
    0, /* reserved */
    PendSV_Handler,
    SysTick_Handler,
    [16 ... 16 + IRQ_COUNT - 1] = Default_Handler,
    [16 + TIM6_DAC_IRQn] = TIM6_DAC_IRQHandler, /* the 10 kHz control cycle */
    [16 + OTG_FS_IRQn] = OTG_FS_IRQHandler,     /* USB CDC */
};
#pragma GCC diagnostic pop
