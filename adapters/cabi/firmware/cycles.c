/* cycles.c: the cycles the MCU runner runs (adapters/cabi/firmware), the
 * same on the emulated Cortex-M4F (mcu.c) and on the host (host.c):
 * tests/smoke.c's highway scene (three cycles with a good, a garbage and a
 * failed reply, then one with no valid answer and one past the deadline),
 * then an 8-vehicle and a 16-neighbour scene, each with exact rollouts and
 * with coarse ones of 3 and 5 frames per step (issue 14). Per cycle it prints one
 * `result` line (action, C_t bits, FNV-1a hash of the whole plan), which
 * the runner compares between host and MCU, and on the MCU the counts:
 * `instructions` (the cycle: update, recall and plan), `recall_instructions`,
 * `plan_instructions`, `stack_peak_bytes` (the deepest of the three calls),
 * and each call's own. Nothing here formats a float: the figures are
 * integers and bit patterns. */
#include "ctrail.h"
#include "../tests/scenes.h"
#include "probe.h"

#include <stddef.h>
#include <stdint.h>

static _Alignas(16) unsigned char storage[64 * 1024];

static void put_u64(uint64_t v) {
    char buf[24];
    int n = 0;
    do {
        buf[n++] = (char)('0' + v % 10);
        v /= 10;
    } while (v != 0);
    char out[24];
    for (int k = 0; k < n; k++) {
        out[k] = buf[n - 1 - k];
    }
    out[n] = 0;
    probe_write(out);
}

static void put_hex(uint64_t v, int digits) {
    char out[20];
    out[0] = '0';
    out[1] = 'x';
    for (int k = 0; k < digits; k++) {
        out[2 + k] = "0123456789abcdef"[(v >> (4 * (digits - 1 - k))) & 0xF];
    }
    out[2 + digits] = 0;
    probe_write(out);
}

/* A status after a space: 0 or a negative CTRAIL_ERR_ code. */
static void put_status(int32_t status) {
    probe_write(status < 0 ? " -" : " ");
    put_u64((uint64_t)(status < 0 ? -(int64_t)status : status));
}

/* `name value` on a line of its own. */
static void put_line(const char *name, uint64_t value) {
    probe_write(name);
    probe_write(" ");
    put_u64(value);
    probe_write("\n");
}

static uint32_t float_bits(float f) {
    union {
        float f;
        uint32_t u;
    } pun = {f};
    return pun.u;
}

/* FNV-1a over the plan's 264 bytes (no padding: the layout is pinned). */
static uint64_t plan_hash(const ctrail_plan_result *plan) {
    const unsigned char *bytes = (const unsigned char *)plan;
    uint64_t h = 0xcbf29ce484222325ull;
    for (size_t k = 0; k < sizeof *plan; k++) {
        h ^= bytes[k];
        h *= 0x100000001b3ull;
    }
    return h;
}

static int cycle_number;

static uint64_t max_u64(uint64_t a, uint64_t b) { return a > b ? a : b; }

/* One measured cycle through the three calls (ctrail_update unless
 * `reward` is NaN, ctrail_recall, ctrail_plan); prints its counts (MCU)
 * and its result line. Returns 0 when every call succeeded. */
static int measured_cycle(const char *name, const ctrail_observation *obs, const ctrail_text *replies,
                          size_t count, float reward, bool deadline_missed) {
    ctrail_plan_result plan = {0};
    probe_cost update = {0, 0};
    int32_t status = CTRAIL_OK;
    if (reward == reward) {
        probe_start();
        status = ctrail_update(storage, sizeof storage, obs, reward);
        update = probe_stop();
    }
    probe_start();
    int32_t recalled = ctrail_recall(storage, sizeof storage, obs, replies, count, NULL);
    probe_cost recall = probe_stop();
    probe_start();
    int32_t planned = ctrail_plan(storage, sizeof storage, deadline_missed, &plan);
    probe_cost search = probe_stop();
    probe_write("cycle ");
    put_u64((uint64_t)cycle_number);
    probe_write(" ");
    probe_write(name);
    probe_write(" vehicles ");
    put_u64(1 + obs->neighbour_count);
    probe_write(" replies ");
    put_u64(count);
    probe_write("\n");
    if (probe_counts()) {
        put_line("instructions", update.instructions + recall.instructions + search.instructions);
        put_line("update_instructions", update.instructions);
        put_line("recall_instructions", recall.instructions);
        put_line("plan_instructions", search.instructions);
        put_line("stack_peak_bytes", max_u64(update.stack_bytes, max_u64(recall.stack_bytes, search.stack_bytes)));
        put_line("update_stack_bytes", update.stack_bytes);
        put_line("recall_stack_bytes", recall.stack_bytes);
        put_line("plan_stack_bytes", search.stack_bytes);
    }
    probe_write("result ");
    put_u64((uint64_t)cycle_number);
    probe_write(" status");
    put_status(status);
    put_status(recalled);
    put_status(planned);
    probe_write(" action ");
    put_u64(plan.action);
    probe_write(" c_t ");
    put_hex(float_bits(plan.c_t), 8);
    probe_write(" visits");
    for (int a = 0; a < 5; a++) {
        probe_write(" ");
        put_u64(plan.visits[a]);
    }
    probe_write(" hash ");
    put_hex(plan_hash(&plan), 16);
    probe_write("\n");
    cycle_number++;
    return status != CTRAIL_OK || recalled != CTRAIL_OK || planned != CTRAIL_OK;
}

/* A fresh planner with the defaults, its rollouts stepped in
 * `rollout_frames` frames (0 exact, the default), its stack measured (MCU). */
static int measured_init(uint64_t seed, uint8_t rollout_frames) {
    ctrail_config config;
    if (ctrail_config_default(&config) != CTRAIL_OK) return 1;
    config.rollout_frames = rollout_frames;
    probe_start();
    int32_t status = ctrail_planner_init_with(storage, sizeof storage, &config, seed);
    probe_cost cost = probe_stop();
    if (probe_counts()) {
        put_line("init_instructions", cost.instructions);
        put_line("init_stack_bytes", cost.stack_bytes);
    }
    return status != CTRAIL_OK;
}

static float not_a_number(void) {
    union {
        uint32_t u;
        float f;
    } pun = {0x7fc00000u};
    return pun.f;
}

int cycles_main(void) {
    put_line("planner_storage_bytes", ctrail_planner_size());
    if (ctrail_planner_size() > sizeof storage) {
        probe_write("the planner needs more storage than the runner has\n");
        return 2;
    }
    const char *good = "Action: Turn-Left\nRelation: [(659, 992, RightAhead), (659, 712, Ahead)]";
    const char *garbage = "I cannot help with driving.";
    size_t good_len = 0, garbage_len = 0;
    while (good[good_len]) good_len++;
    while (garbage[garbage_len]) garbage_len++;
    ctrail_text replies[5] = {
        {(const uint8_t *)good, good_len},
        {(const uint8_t *)garbage, garbage_len},
        {NULL, 0},
    };
    ctrail_observation obs;
    int failed = 0;

    if (measured_init(7, 0)) return 4;
    for (uint64_t step = 0; step < 3; step++) {
        smoke_scene(&obs, step);
        failed |= measured_cycle("smoke", &obs, replies, 3, step == 0 ? not_a_number() : 0.8f, false) != 0;
    }
    ctrail_text none[1] = {{NULL, 0}};
    smoke_scene(&obs, 3);
    failed |= measured_cycle("smoke-no-answer", &obs, none, 1, 0.8f, false) != 0;
    smoke_scene(&obs, 4);
    failed |= measured_cycle("smoke-deadline", &obs, replies, 1, 0.8f, true) != 0;

    const char *faster = "Action: Faster\nRelation: [(659, 1, Back)]";
    size_t faster_len = 0;
    while (faster[faster_len]) faster_len++;
    for (int k = 0; k < 5; k++) {
        replies[k].bytes = (const uint8_t *)faster;
        replies[k].len = faster_len;
    }
    /* The dense scenes with exact rollouts (the default), then with issue
     * 14's coarse rollouts of 3 and 5 frames per step. */
    static const uint32_t sizes[2] = {7, 16};
    static const uint8_t rollouts[3] = {0, 3, 5};
    static const char *const names[3][2] = {
        {"dense-8-vehicles", "dense-16-neighbours"},
        {"dense-8-vehicles-coarse-3", "dense-16-neighbours-coarse-3"},
        {"dense-8-vehicles-coarse-5", "dense-16-neighbours-coarse-5"},
    };
    for (int r = 0; r < 3; r++) {
        for (int s = 0; s < 2; s++) {
            if (measured_init(3, rollouts[r])) return 5;
            for (uint64_t step = 0; step < 3; step++) {
                dense_scene(&obs, sizes[s], step);
                failed |= measured_cycle(names[r][s], &obs, replies, 5, step == 0 ? not_a_number() : 0.8f, false) != 0;
            }
        }
    }
    put_line("cycles", (uint64_t)cycle_number);
    return failed ? 1 : 0;
}
