/* Cortex-M4 startup for the nRF52832: vector table, .data/.bss initialisation, FPU enable, main(). */
#include <stdint.h>

#include "nrf52.h"

extern uint32_t __etext, __data_start, __data_end, __bss_start, __bss_end, __stack_top;
extern int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void HardFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void UARTE0_UART0_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));
void RTC1_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));

void Default_Handler(void)
{
    /* an unexpected fault or interrupt: reset (the boot banner then reports "lockup"/"other") */
    SCB_AIRCR = AIRCR_SYSRESETREQ;
    for (;;) {
    }
}

/* 16 core exceptions + 39 nRF52832 interrupts */
__attribute__((section(".isr_vector"), used)) static const void *const vectors[16 + 39] = {
    [0] = &__stack_top,
    [1] = Reset_Handler,
    [2] = Default_Handler,   /* NMI */
    [3] = HardFault_Handler,
    [4] = Default_Handler,   /* MemManage */
    [5] = Default_Handler,   /* BusFault */
    [6] = Default_Handler,   /* UsageFault */
    [11] = Default_Handler,  /* SVCall */
    [12] = Default_Handler,  /* DebugMonitor */
    [14] = Default_Handler,  /* PendSV */
    [15] = Default_Handler,  /* SysTick */
    [16 + IRQ_UARTE0] = UARTE0_UART0_IRQHandler,
    [16 + IRQ_RTC1] = RTC1_IRQHandler,
};

void Reset_Handler(void)
{
    uint32_t *src = &__etext, *dst = &__data_start;
    while (dst < &__data_end) *dst++ = *src++;
    for (dst = &__bss_start; dst < &__bss_end;) *dst++ = 0;
    SCB_CPACR |= (0xFu << 20); /* CP10 + CP11 full access: the core uses the FPU */
    __asm volatile("dsb\n isb");
    main();
    for (;;) {
    }
}

/* newlib: the firmware has no heap; anything that tries to grow one fails loudly instead */
void *_sbrk(int incr)
{
    (void)incr;
    return (void *)-1;
}
