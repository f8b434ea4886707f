/* mcu.c: the bare-metal side of the runner on QEMU's mps2-an386
 * (Cortex-M4F, 25 MHz): vector table and reset (the FPU on before any float
 * instruction, .data copied, .bss zeroed), ARM semihosting for output and
 * exit, and the probe of probe.h:
 * - instructions: under `-icount shift=0` one instruction is one ns of
 *   virtual time, so CMSDK APB timer 0 (25 MHz) ticks once per 40
 *   instructions; it is read before and after each call;
 * - stack: the stack below the caller is painted with a pattern before
 *   each call and scanned from the bottom after it. */
#include "probe.h"

#include <stddef.h>
#include <stdint.h>

int cycles_main(void);

extern uint32_t _data_load[], _data_start[], _data_end[], _bss_start[], _bss_end[];
extern uint32_t _stack_top[], _stack_limit[];

#define CPACR (*(volatile uint32_t *)0xE000ED88u)
#define TIMER0_CTRL (*(volatile uint32_t *)0x40000000u)
#define TIMER0_VALUE (*(volatile uint32_t *)0x40000004u)
#define TIMER0_RELOAD (*(volatile uint32_t *)0x40000008u)
/* Instructions per timer tick: 1 ns per instruction, a 25 MHz timer. */
#define INSTRUCTIONS_PER_TICK 40u
#define PAINT 0xC7A1C7A1u

static uint32_t semihost(uint32_t op, const void *arg) {
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void probe_write(const char *s) { semihost(0x04 /* SYS_WRITE0 */, s); }

int probe_counts(void) { return 1; }

void probe_exit(int code) {
    /* SYS_EXIT_EXTENDED: QEMU exits with the subcode. */
    uint32_t block[2] = {0x20026u /* ADP_Stopped_ApplicationExit */, (uint32_t)code};
    semihost(0x20, block);
    for (;;) {
    }
}

static uint32_t start_ticks;
static uint32_t *painted_top;

static inline uint32_t *stack_pointer(void) {
    uint32_t *sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

void probe_start(void) {
    /* Everything below this frame, less a margin for the calls below,
     * gets the pattern; the measured call starts just above. */
    uint32_t *top = stack_pointer() - 16;
    for (uint32_t *p = _stack_limit; p < top; p++) {
        *p = PAINT;
    }
    painted_top = top + 16;
    start_ticks = TIMER0_VALUE;
}

probe_cost probe_stop(void) {
    uint32_t ticks = start_ticks - TIMER0_VALUE; /* the timer counts down */
    uint32_t *p = _stack_limit;
    while (p < painted_top && *p == PAINT) {
        p++;
    }
    probe_cost cost;
    cost.instructions = (uint64_t)ticks * INSTRUCTIONS_PER_TICK;
    cost.stack_bytes = (uint32_t)((uintptr_t)painted_top - (uintptr_t)p);
    return cost;
}

static void fault_handler(void) {
    probe_write("fault: the core took a hard fault\n");
    probe_exit(3);
}

void reset_handler(void) {
    CPACR |= 0xFu << 20; /* CP10 and CP11: the FPU, full access */
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    for (uint32_t *s = _data_load, *d = _data_start; d < _data_end;) {
        *d++ = *s++;
    }
    for (uint32_t *d = _bss_start; d < _bss_end;) {
        *d++ = 0;
    }
    TIMER0_CTRL = 0;
    TIMER0_RELOAD = 0xFFFFFFFFu;
    TIMER0_VALUE = 0xFFFFFFFFu;
    TIMER0_CTRL = 1; /* enable, no interrupt */
    probe_exit(cycles_main());
}

/* The first 16 entries: the initial stack, reset, and every fault to the
 * fault handler. */
__attribute__((section(".vectors"), used)) static const void *const vectors[16] = {
    _stack_top,    reset_handler, fault_handler, fault_handler, fault_handler, fault_handler,
    fault_handler, 0,             0,             0,             0,             fault_handler,
    fault_handler, 0,             fault_handler, fault_handler,
};
