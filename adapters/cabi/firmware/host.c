/* host.c: the cycles of cycles.c on the host, for the runner to compare
 * with the MCU's results bit for bit. The host counts nothing. */
#include "probe.h"

#include <stdio.h>
#include <stdlib.h>

int cycles_main(void);

void probe_write(const char *s) { fputs(s, stdout); }
int probe_counts(void) { return 0; }
void probe_start(void) {}
probe_cost probe_stop(void) {
    probe_cost none = {0, 0};
    return none;
}
void probe_exit(int code) {
    fflush(stdout);
    exit(code);
}

int main(void) { probe_exit(cycles_main()); }
