/* startup.c - bare-metal start-up of the MPS2 AN386 (Cortex-M4F) image (DESIGN.md "Board image"):
 * vector table at 0x0 with the initial stack pointer from the linker script, FPU enabled through CPACR
 * before any float instruction, .data copied, .bss zeroed, newlib's semihosting handles initialised, then
 * exit(main()) so that main's return value reaches the host as QEMU's exit status. */
#include <stdint.h>
#include <stdlib.h>

extern uint32_t _estack;                      /* top of SRAM (linker script) */
extern uint32_t _sidata, _sdata, _edata;      /* .data: load address in flash, run address in SRAM */
extern uint32_t _sbss, _ebss;
extern void initialise_monitor_handles(void); /* newlib rdimon */
int main(void);

void Reset_Handler(void);
void Default_Handler(void);

void Reset_Handler(void)
{
    /* CP10, CP11 full access: must come before any floating-point instruction. FPSCR keeps its IEEE default
     * (no flush-to-zero): the runtime's tick produces no subnormal number (docs/numerics.md §3), and the
     * results stay those of the host float build bit for bit. */
    volatile uint32_t *const cpacr = (volatile uint32_t *)0xE000ED88u;
    *cpacr |= (0xFu << 20);
    __asm volatile("dsb\n\tisb" ::: "memory");
    const uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    initialise_monitor_handles();
    exit(main());
}

/* Any fault or unexpected interrupt: stop here (QEMU then hits the test's timeout, never a false pass). */
void Default_Handler(void)
{
    for (;;) {
        __asm volatile("wfi");
    }
}

typedef void (*vector_fn)(void);

/* Cortex-M vector table: initial SP, reset, NMI, HardFault, MemManage, BusFault, UsageFault, 4 reserved,
 * SVCall, DebugMon, reserved, PendSV, SysTick. No peripheral interrupts are used. */
__attribute__((section(".isr_vector"), used)) const vector_fn dsm_vector_table[16] = {
    (vector_fn)(uintptr_t)&_estack,
    Reset_Handler,
    Default_Handler,
    Default_Handler,
    Default_Handler,
    Default_Handler,
    Default_Handler,
    0,
    0,
    0,
    0,
    Default_Handler,
    Default_Handler,
    0,
    Default_Handler,
    Default_Handler,
};
