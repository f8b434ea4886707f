/* The C ABI from C: a planner in static storage plans three cycles of a
 * highway scene with one good reply, one garbage reply and one failed
 * query, then every refusal the header lists, then one cycle of a
 * 16-vehicle scene on a thread with a STACK_KB stack (the stack an ECU task
 * needs: it crashes, and fails CI, if a call ever needs more). Exits 0 when
 * every check holds, else the number of the failed check. Built and run by
 * .ci/cabi.sh. */
#include "ctrail.h"
#include "scenes.h"

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <string.h>

static _Alignas(16) unsigned char storage[64 * 1024];

/* One call at 16 vehicles needed 68-72 KB on x86_64 (release) when this was
 * written; the margin covers other compilers' frames. */
#define STACK_KB 96

#define CHECK(n, cond)                                           \
    do {                                                         \
        if (!(cond)) {                                           \
            fprintf(stderr, "check %d failed: %s\n", n, #cond); \
            return n;                                            \
        }                                                        \
    } while (0)

/* One cycle of a 16-vehicle scene with five replies; its status. */
static void *dense_cycle(void *status) {
    ctrail_observation o;
    dense_scene(&o, 16, 0);
    const char *reply = "Action: Faster\nRelation: [(659, 1, Back)]";
    ctrail_text replies[5];
    for (int k = 0; k < 5; k++) {
        replies[k].bytes = (const uint8_t *)reply;
        replies[k].len = strlen(reply);
    }
    ctrail_plan_result plan;
    *(int32_t *)status = ctrail_plan_step(storage, sizeof storage, &o, replies, 5, NAN, false, &plan);
    return NULL;
}

int main(void) {
    size_t size = ctrail_planner_size();
    CHECK(1, size > 0 && size <= sizeof storage);
    CHECK(2, ((uintptr_t)storage % ctrail_planner_align()) == 0);
    CHECK(3, ctrail_planner_init(storage, sizeof storage, 7) == CTRAIL_OK);

    const char *good = "Action: Turn-Left\nRelation: [(659, 992, RightAhead), (659, 712, Ahead)]";
    const char *garbage = "I cannot help with driving.";
    ctrail_text replies[3] = {
        {(const uint8_t *)good, strlen(good)},
        {(const uint8_t *)garbage, strlen(garbage)},
        {NULL, 0},
    };
    ctrail_observation obs;
    ctrail_plan_result plan;
    uint32_t vetoed = 0;
    for (uint64_t step = 0; step < 3; step++) {
        smoke_scene(&obs, step);
        float reward = step == 0 ? NAN : 0.8f;
        int32_t status = ctrail_plan_step(storage, sizeof storage, &obs, replies, 3, reward, false, &plan);
        CHECK(10, status == CTRAIL_OK);
        CHECK(11, plan.action <= CTRAIL_SLOWER);
        CHECK(12, plan.c_t > 0.0f && plan.c_t <= 1.0f);
        CHECK(13, plan.rule == 0 && plan.degraded == 0);
        CHECK(14, plan.cycle == step);
        uint32_t visits = 0;
        float prior = 0.0f;
        for (int a = 0; a < 5; a++) {
            visits += plan.visits[a];
            prior += plan.prior[a];
        }
        CHECK(15, visits == 50);
        CHECK(16, fabsf(prior - 1.0f) < 1e-4f);
        CHECK(17, plan.predicted_count >= 1 && plan.predicted_count <= CTRAIL_PREDICTED);
        CHECK(18, plan.predicted[0].x > obs.ego.x);
        /* The shield is on by default; a vetoed action is never searched
         * (unless all were, and the plan is SLOWER), and its pair is in
         * RSS danger after it. */
        CHECK(100, (plan.shield == 1 || plan.shield == 2) && plan.veto_count <= 5);
        for (int k = 0; k < plan.veto_count; k++) {
            const ctrail_veto *v = &plan.vetoes[k];
            CHECK(101, v->action <= CTRAIL_SLOWER && v->reason <= 2);
            CHECK(102, v->gap_lon < v->d_lon && v->gap_lat < v->d_lat);
            CHECK(103, plan.shield == 2 || plan.visits[v->action] == 0);
            CHECK(108, k == 0 || v->action > plan.vetoes[k - 1].action);
        }
        vetoed += plan.veto_count;
        printf("cycle %llu: action %u, C_t %.3f, visits %u %u %u %u %u, shield %u, vetoes %u\n",
               (unsigned long long)step, plan.action, plan.c_t, plan.visits[0], plan.visits[1],
               plan.visits[2], plan.visits[3], plan.visits[4], plan.shield, plan.veto_count);
    }
    /* The smoke scene's neighbours do make the shield veto, so 101-103 bite. */
    CHECK(109, vetoed > 0);

    /* No valid answer: the plan degrades to UCB1 and still comes. */
    ctrail_text none[1] = {{NULL, 0}};
    smoke_scene(&obs, 3);
    CHECK(20, ctrail_plan_step(storage, sizeof storage, &obs, none, 1, 0.8f, false, &plan) == CTRAIL_OK);
    CHECK(21, plan.rule == 1 && plan.degraded == 1 && plan.c_t == 0.0f);
    /* The deadline missed: UCB1 too. */
    smoke_scene(&obs, 4);
    CHECK(22, ctrail_plan_step(storage, sizeof storage, &obs, replies, 1, 0.8f, true, &plan) == CTRAIL_OK);
    CHECK(23, plan.rule == 1 && plan.degraded == 3);

    /* Refusals. */
    ctrail_plan_result untouched;
    memset(&untouched, 0xAB, sizeof untouched);
    ctrail_plan_result probe = untouched;
    CHECK(30, ctrail_planner_init(NULL, sizeof storage, 1) == CTRAIL_ERR_NULL);
    CHECK(31, ctrail_planner_init(storage, 16, 1) == CTRAIL_ERR_STORAGE);
    CHECK(32, ctrail_planner_init(storage + 1, sizeof storage - 1, 1) == CTRAIL_ERR_STORAGE);
    CHECK(33, ctrail_plan_step(storage, sizeof storage, NULL, replies, 1, NAN, false, &probe) == CTRAIL_ERR_NULL);
    CHECK(34, ctrail_plan_step(storage, sizeof storage, &obs, NULL, 1, NAN, false, &probe) == CTRAIL_ERR_NULL);
    CHECK(35, ctrail_plan_step(storage, sizeof storage, &obs, replies, 9, NAN, false, &probe) == CTRAIL_ERR_TOO_MANY_REPLIES);
    smoke_scene(&obs, 5);
    obs.scenario = 9;
    CHECK(36, ctrail_plan_step(storage, sizeof storage, &obs, replies, 1, NAN, false, &probe) == CTRAIL_ERR_OBSERVATION);
    smoke_scene(&obs, 5);
    obs.neighbour_count = 33;
    CHECK(37, ctrail_plan_step(storage, sizeof storage, &obs, replies, 1, NAN, false, &probe) == CTRAIL_ERR_OBSERVATION);
    smoke_scene(&obs, 5);
    obs.neighbours[1].speed = INFINITY;
    CHECK(38, ctrail_plan_step(storage, sizeof storage, &obs, replies, 1, NAN, false, &probe) == CTRAIL_ERR_OBSERVATION);
    smoke_scene(&obs, 5);
    obs.lanes = 1; /* the ego's lane 1 is not on a one-lane road */
    CHECK(39, ctrail_plan_step(storage, sizeof storage, &obs, replies, 1, NAN, false, &probe) == CTRAIL_ERR_PLANNER);
    CHECK(40, memcmp(&probe, &untouched, sizeof probe) == 0);

    /* After every refusal the planner still plans. */
    smoke_scene(&obs, 5);
    CHECK(41, ctrail_plan_step(storage, sizeof storage, &obs, replies, 3, 0.8f, false, &plan) == CTRAIL_OK);
    CHECK(42, plan.action <= CTRAIL_SLOWER && plan.degraded == 0);
    /* Configuration: the defaults, a refused one, a smaller K. */
    ctrail_config config;
    CHECK(60, ctrail_config_default(NULL) == CTRAIL_ERR_NULL);
    CHECK(61, ctrail_config_default(&config) == CTRAIL_OK);
    CHECK(62, config.simulations == 50 && config.depth == 10 && config.profile == 0 && config.ablation == 0);
    ctrail_config paper;
    CHECK(90, ctrail_config_for_profile(1, &paper) == CTRAIL_OK);
    CHECK(91, paper.profile == 1 && paper.prior == 1 && paper.score == 1 && paper.gamma_diri == 0.3f);
    CHECK(92, config.prior == 0 && config.score == 0 && config.gamma_diri == 1.0f);
    CHECK(93, ctrail_config_for_profile(2, &paper) == CTRAIL_ERR_CONFIG);
    CHECK(95, config.shield == 1 && paper.shield == 0);
    CHECK(94, ctrail_planner_init_with(storage, sizeof storage, &paper, 1) == CTRAIL_OK);
    ctrail_config bad = config;
    bad.depth = 0;
    CHECK(63, ctrail_planner_init_with(storage, sizeof storage, &bad, 1) == CTRAIL_ERR_CONFIG);
    bad = config;
    bad.eta = NAN;
    CHECK(64, ctrail_planner_init_with(storage, sizeof storage, &bad, 1) == CTRAIL_ERR_CONFIG);
    bad = config;
    bad.shield = 2;
    CHECK(104, ctrail_planner_init_with(storage, sizeof storage, &bad, 1) == CTRAIL_ERR_CONFIG);
    /* The shield off: no report. */
    ctrail_config open = config;
    open.shield = 0;
    CHECK(105, ctrail_planner_init_with(storage, sizeof storage, &open, 7) == CTRAIL_OK);
    smoke_scene(&obs, 0);
    CHECK(106, ctrail_plan_step(storage, sizeof storage, &obs, replies, 3, NAN, false, &plan) == CTRAIL_OK);
    CHECK(107, plan.shield == 0 && plan.veto_count == 0);
    /* The coarse rollout (issue 14): exact by default, opt-in by frames. */
    CHECK(110, config.rollout_frames == 0 && paper.rollout_frames == 0);
    bad = config;
    bad.reserved[1] = 1;
    CHECK(111, ctrail_planner_init_with(storage, sizeof storage, &bad, 1) == CTRAIL_ERR_CONFIG);
    ctrail_config coarse = config;
    coarse.rollout_frames = 5;
    CHECK(112, ctrail_planner_init_with(storage, sizeof storage, &coarse, 7) == CTRAIL_OK);
    CHECK(113, ctrail_plan_step(storage, sizeof storage, &obs, replies, 3, NAN, false, &plan) == CTRAIL_OK);
    CHECK(114, plan.action <= CTRAIL_SLOWER);
    CHECK(115, plan.visits[0] + plan.visits[1] + plan.visits[2] + plan.visits[3] + plan.visits[4] == 50);
    config.simulations = 10;
    CHECK(65, ctrail_planner_init_with(storage, sizeof storage, &config, 7) == CTRAIL_OK);
    CHECK(66, ctrail_plan(storage, sizeof storage, false, &plan) == CTRAIL_ERR_NO_RECALL);
    smoke_scene(&obs, 0);
    ctrail_recall_report report;
    CHECK(67, ctrail_recall(storage, sizeof storage, &obs, replies, 3, &report) == CTRAIL_OK);
    CHECK(68, report.queries == 3 && report.valid_answers == 1 && report.majority_action == CTRAIL_LANE_LEFT);
    CHECK(69, report.c_t > 0.0f && report.c_t <= 1.0f && report.cycle == 0);
    CHECK(70, ctrail_plan(storage, sizeof storage, false, &plan) == CTRAIL_OK);
    CHECK(71, plan.visits[0] + plan.visits[1] + plan.visits[2] + plan.visits[3] + plan.visits[4] == 10);
    CHECK(72, plan.c_t == report.c_t);
    CHECK(73, ctrail_plan(storage, sizeof storage, false, &plan) == CTRAIL_ERR_NO_RECALL);

    /* The three calls are the one-call step, bit for bit. */
    static _Alignas(16) unsigned char other[sizeof storage];
    CHECK(80, ctrail_planner_init(storage, sizeof storage, 11) == CTRAIL_OK);
    CHECK(81, ctrail_planner_init(other, sizeof other, 11) == CTRAIL_OK);
    for (uint64_t step = 0; step < 3; step++) {
        ctrail_plan_result one, three;
        smoke_scene(&obs, step);
        float reward = step == 0 ? NAN : 0.6f;
        CHECK(82, ctrail_plan_step(storage, sizeof storage, &obs, replies, 3, reward, false, &one) == CTRAIL_OK);
        if (step > 0) {
            CHECK(83, ctrail_update(other, sizeof other, &obs, reward) == CTRAIL_OK);
        }
        CHECK(84, ctrail_recall(other, sizeof other, &obs, replies, 3, NULL) == CTRAIL_OK);
        CHECK(85, ctrail_plan(other, sizeof other, false, &three) == CTRAIL_OK);
        CHECK(86, memcmp(&one, &three, sizeof one) == 0);
    }
    CHECK(87, ctrail_update(other, sizeof other, NULL, 0.5f) == CTRAIL_ERR_NULL);
    CHECK(88, ctrail_update(other, sizeof other, &obs, INFINITY) == CTRAIL_ERR_OBSERVATION);

    /* The stack a call needs. */
    CHECK(50, ctrail_planner_init(storage, sizeof storage, 3) == CTRAIL_OK);
    pthread_attr_t attr;
    pthread_t thread;
    int32_t status = -100;
    CHECK(51, pthread_attr_init(&attr) == 0);
    CHECK(52, pthread_attr_setstacksize(&attr, STACK_KB * 1024) == 0);
    CHECK(53, pthread_create(&thread, &attr, dense_cycle, &status) == 0);
    CHECK(54, pthread_join(thread, NULL) == 0);
    CHECK(55, status == CTRAIL_OK);
    printf("ctrail C ABI: every check passed (planner %zu bytes, align %zu; a 16-vehicle cycle in a %d KB stack)\n",
           size, ctrail_planner_align(), STACK_KB);
    return 0;
}
