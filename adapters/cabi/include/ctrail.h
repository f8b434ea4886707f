/* ctrail.h: the C ABI of ctrail (adapters/cabi), trust-aware trajectory
 * planning with LLM commonsense (C-TRAIL). Link libctrail_cabi.a.
 *
 * No allocation: the planner lives in storage the caller owns, of
 * ctrail_planner_size() bytes aligned to ctrail_planner_align(). One call
 * per planning cycle, ctrail_plan_step(): update with the reward of the
 * step that led to this observation (NAN on an episode's first cycle),
 * parse the LLM's replies, recall, plan. Every input is checked; a
 * negative status says what was wrong. Units m, m/s, m/s^2, rad, s. */
#ifndef CTRAIL_H
#define CTRAIL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CTRAIL_NEIGHBOURS 32
#define CTRAIL_MAX_REPLIES 8
#define CTRAIL_PREDICTED 5

#define CTRAIL_OK 0
#define CTRAIL_ERR_NULL (-1)             /* a required pointer was null or misaligned */
#define CTRAIL_ERR_STORAGE (-2)          /* storage too small or misaligned */
#define CTRAIL_ERR_TOO_MANY_REPLIES (-3) /* more than CTRAIL_MAX_REPLIES */
#define CTRAIL_ERR_OBSERVATION (-4)      /* bad scenario, count or number */
#define CTRAIL_ERR_PLANNER (-5)          /* the planner refused the observation */

enum ctrail_scenario { CTRAIL_HIGHWAY = 0, CTRAIL_MERGE = 1, CTRAIL_ROUNDABOUT = 2, CTRAIL_INTERSECTION = 3 };
enum ctrail_action { CTRAIL_LANE_LEFT = 0, CTRAIL_IDLE = 1, CTRAIL_LANE_RIGHT = 2, CTRAIL_FASTER = 3, CTRAIL_SLOWER = 4 };

typedef struct ctrail_vehicle { /* 36 bytes; lane 0 is the leftmost */
    uint32_t id;
    int32_t lane;
    int32_t target_lane;
    float x, y, heading, speed, accel, target_speed;
} ctrail_vehicle;

typedef struct ctrail_observation { /* 1216 bytes */
    uint64_t sequence;
    float time;
    uint8_t scenario; /* enum ctrail_scenario */
    uint8_t lanes;
    uint8_t reserved[2];
    float speed_limit;
    float length;
    ctrail_vehicle ego;
    uint32_t neighbour_count;
    ctrail_vehicle neighbours[CTRAIL_NEIGHBOURS];
} ctrail_observation;

typedef struct ctrail_text { /* one reply: len bytes, not NUL-terminated */
    const uint8_t *bytes;   /* NULL for a query that failed */
    size_t len;
} ctrail_text;

typedef struct ctrail_pose {
    float x, y, heading;
} ctrail_pose;

typedef struct ctrail_plan { /* 136 bytes */
    uint8_t action;          /* enum ctrail_action */
    uint8_t rule;            /* 0 trust-aware PUCT, 1 UCB1 */
    uint8_t degraded;        /* 0 none, 1 no valid answer, 2 low trust, 3 deadline missed */
    uint8_t predicted_count;
    float c_t;
    float prior[5];
    uint32_t visits[5];
    float q[5];
    ctrail_pose predicted[CTRAIL_PREDICTED];
    uint64_t cycle;
} ctrail_plan;

_Static_assert(sizeof(ctrail_vehicle) == 36, "ctrail_vehicle layout");
_Static_assert(sizeof(ctrail_observation) == 1216, "ctrail_observation layout");
_Static_assert(sizeof(ctrail_plan) == 136, "ctrail_plan layout");

size_t ctrail_planner_size(void);
size_t ctrail_planner_align(void);
int32_t ctrail_planner_init(void *storage, size_t size, uint64_t seed);
int32_t ctrail_plan_step(void *planner, size_t size, const ctrail_observation *obs,
                         const ctrail_text *replies, size_t reply_count, float reward,
                         bool deadline_missed, ctrail_plan *out);

#ifdef __cplusplus
}
#endif
#endif /* CTRAIL_H */
