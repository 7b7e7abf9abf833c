/* What the Cortex-M replay image's start-up provides (startup.c). */
#ifndef TARGET_H
#define TARGET_H

#include <stdint.h>

/* a NUL-terminated text to the host (semihosting SYS_WRITE0) */
void target_write(const char *text);
/* end the run with an exit code (semihosting SYS_EXIT_EXTENDED) */
__attribute__((noreturn)) void target_exit(int code);
/* SysTick as a free-running 24-bit down counter on the processor clock; a read is its value
 * (elapsed ticks between two reads a, b: (a - b) & 0xFFFFFF) */
void target_timer_start(void);
uint32_t target_timer_read(void);

#endif
