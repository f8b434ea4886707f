/* probe.h: what the cycles (cycles.c) need of the machine they run on.
 * mcu.c implements it on the emulated Cortex-M4F (semihosting output, the
 * CMSDK timer under QEMU's -icount shift=0, a painted stack); host.c on the
 * host (stdout, no counting). */
#ifndef CTRAIL_PROBE_H
#define CTRAIL_PROBE_H

#include <stdint.h>

/* What one measured call cost. */
typedef struct probe_cost {
    uint64_t instructions; /* retired instructions (to CTRAIL_PROBE_RESOLUTION) */
    uint32_t stack_bytes;  /* peak stack below the caller's frame */
} probe_cost;

/* Writes a NUL-terminated string. */
void probe_write(const char *s);
/* Whether this machine counts (the MCU does, the host does not). */
int probe_counts(void);
/* Paints the stack below the caller and starts the counter. */
void probe_start(void);
/* Stops the counter and scans the painted stack. */
probe_cost probe_stop(void);
/* Ends the program with `code` (0: every check held). */
void probe_exit(int code) __attribute__((noreturn));

#endif
