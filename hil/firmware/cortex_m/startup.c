/* Bare-metal start-up of the Cortex-M replay image (QEMU mps2-an500 / mps2-an386): the vector
 * table, the reset handler (FPU on, .data copied, .bss zeroed, main, exit) and the semihosting
 * calls the image reports through. No interrupts are used: every other vector parks the core.
 *
 * The FPU must be on before the first VFP instruction (CPACR bits 20-23 = CP10/CP11 full
 * access, then DSB/ISB), and C code compiled with -mfloat-abi=hard may use one in any
 * prologue: the reset handler is naked and does it in assembly before calling C. */
#include <stdint.h>

#include "target.h"

extern uint32_t __stack_top, __data_load, __data_start, __data_end, __bss_start, __bss_end;
int main(void);

static void c_start(void);
__attribute__((naked, noreturn)) void reset_handler(void)
{
    __asm volatile(
        "ldr r0, =0xE000ED88\n" /* CPACR */
        "ldr r1, [r0]\n"
        "orr r1, r1, #(0xF << 20)\n"
        "str r1, [r0]\n"
        "dsb\n"
        "isb\n"
        "b %0\n" ::"i"(c_start));
}

__attribute__((noreturn)) static void park(void)
{
    target_exit(99);
}

__attribute__((used, section(".vectors"))) static const void *const vectors[16] = {
    &__stack_top, (const void *)reset_handler, (const void *)park, (const void *)park,
    (const void *)park, (const void *)park, (const void *)park, 0, 0, 0, 0,
    (const void *)park, (const void *)park, 0, (const void *)park, (const void *)park,
};

__attribute__((noreturn, used)) static void c_start(void)
{
    uint32_t *src = &__data_load, *dst = &__data_start;
    while (dst < &__data_end) *dst++ = *src++;
    for (dst = &__bss_start; dst < &__bss_end;) *dst++ = 0;
    target_exit(main());
}

/* semihosting: operation in r0, argument block in r1, result in r0 (BKPT 0xAB in Thumb) */
static int semihost(int op, const void *arg)
{
    register int r0 __asm("r0") = op;
    register const void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void target_write(const char *text)
{
    semihost(0x04, text); /* SYS_WRITE0: a NUL-terminated string to the debug channel */
}

void target_exit(int code)
{
    /* SYS_EXIT_EXTENDED: (ADP_Stopped_ApplicationExit, code) - QEMU exits with `code` */
    const uint32_t block[2] = {0x20026u, (uint32_t)code};
    semihost(0x20, block);
    for (;;) {
    }
}

/* SysTick on the processor clock as a free-running 24-bit down counter */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

void target_timer_start(void)
{
    SYST_CSR = 0;
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 5u; /* enable, processor clock, no interrupt */
}

uint32_t target_timer_read(void)
{
    return SYST_CVR;
}
