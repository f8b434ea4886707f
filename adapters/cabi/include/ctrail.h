/* ctrail.h: the C ABI of ctrail (adapters/cabi), trust-aware trajectory
 * planning with LLM commonsense (C-TRAIL). Link libctrail_cabi.a.
 *
 * No allocation: the planner lives in storage the caller owns, of
 * ctrail_planner_size() bytes aligned to ctrail_planner_align(). A planning
 * cycle is ctrail_update() (the reward of the step that led to this
 * observation; skip it on an episode's first cycle), ctrail_recall() (the
 * LLM's replies), ctrail_plan(); ctrail_plan_step() does the three in one
 * call. Every input is checked; a negative status says what was wrong, and
 * no input can make a call panic (the MCU runner's link proves it). Units
 * m, m/s, m/s^2, rad, s.
 *
 * Memory and stack, measured on an emulated Cortex-M4F (thumbv7em, QEMU
 * mps2-an386, painted stack; `bash .ci/mcu.sh`, 2026-12-18, 3 to 17
 * vehicles, K = 50, depth 10):
 *   storage                 ctrail_planner_size(): 50 208 bytes on thumbv7em
 *                           (50 392 on x86_64; 2026-12-24): the planner, its two worlds,
 *                           one call's observation and parsed replies
 *   ctrail_config_default   no storage, a few bytes of stack
 *   ctrail_planner_init*    28.6 KB of stack, once per episode (the planner's
 *                           blank worlds pass through the stack once)
 *   ctrail_update           0.4 KB of stack
 *   ctrail_recall           8.4 KB of stack (6.5 KB when no reply names an action)
 *   ctrail_plan             5.9 KB of stack (4.4 KB before the RSS shield,
 *                           SPEC §11; measured 2026-12-24)
 *   ctrail_plan_step        the three in one call; not measured apart
 * No call's stack grows with the number of vehicles or replies: every
 * capacity is fixed, and no cycle's call builds a world on the stack. */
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
#define CTRAIL_MAX_DEPTH 32

#define CTRAIL_OK 0
#define CTRAIL_ERR_NULL (-1)             /* a required pointer was null or misaligned */
#define CTRAIL_ERR_STORAGE (-2)          /* storage too small or misaligned */
#define CTRAIL_ERR_TOO_MANY_REPLIES (-3) /* more than CTRAIL_MAX_REPLIES */
#define CTRAIL_ERR_OBSERVATION (-4)      /* bad scenario, count or number */
#define CTRAIL_ERR_PLANNER (-5)          /* the planner refused the observation */
#define CTRAIL_ERR_CONFIG (-6)           /* a configuration field out of its domain */
#define CTRAIL_ERR_NO_RECALL (-7)        /* ctrail_plan() without a ctrail_recall() first */

/* Ablation bits of ctrail_config.ablation (the paper's ablation rows). */
#define CTRAIL_WITHOUT_TRUST 1u           /* C_t fixed at 1 */
#define CTRAIL_WITHOUT_DIRICHLET 2u       /* UCB1 instead of trust-aware PUCT */
#define CTRAIL_WITHOUT_ADAPTIVE_UPDATE 4u /* fresh trust only, no EMA */

enum ctrail_scenario { CTRAIL_HIGHWAY = 0, CTRAIL_MERGE = 1, CTRAIL_ROUNDABOUT = 2, CTRAIL_INTERSECTION = 3 };
enum ctrail_action { CTRAIL_LANE_LEFT = 0, CTRAIL_IDLE = 1, CTRAIL_LANE_RIGHT = 2, CTRAIL_FASTER = 3, CTRAIL_SLOWER = 4 };

/* The planner's configuration (SPEC §3-§8). Fill it with
 * ctrail_config_default(), then change what you need. */
typedef struct ctrail_config { /* 96 bytes */
    uint32_t simulations; /* K, at least 1 (50) */
    uint32_t depth;       /* cut-off depth, 1 to CTRAIL_MAX_DEPTH (10) */
    float gamma;          /* discount (0.99) */
    float tau;            /* a simulation stops once gamma^d < tau (0.01) */
    float lambda;         /* PUCT's prior weight (1) */
    float c_uct;          /* UCB1's exploration constant (sqrt 2) */
    float trust_floor;    /* below this C_t the plan degrades to UCB1 (0.05) */
    float alpha_llm;      /* entropy penalty of commonsense trust, SPEC §3 (0.3) */
    float weights[4];     /* speed, acceleration, heading, lane weights, SPEC §4 (0.25) */
    float lambda_acc;     /* acceleration sensitivity, SPEC §4 (0.5) */
    float v_max;          /* speed normaliser, m/s, SPEC §4 (40) */
    float eta;            /* gate threshold, SPEC §5 (0.8) */
    float kappa;          /* gate steepness, SPEC §5 (20) */
    float gamma_decay;    /* slowest trust decay, SPEC §6 (0.95) */
    float c0;             /* prior trust, SPEC §6 (0.5) */
    float kappa_r;        /* reward sensitivity of the decay, SPEC §6 (5) */
    float eps;            /* floor of every action's share, SPEC §7 (0.1) */
    float beta;           /* trust sharpening, SPEC §7 (1.5) */
    float gamma_diri;     /* EMA weight of the Dirichlet target, SPEC §7 (1 ctrail, 0.3 paper) */
    uint8_t profile;      /* SPEC v2 profile the defaults came from: 0 ctrail, 1 paper */
    uint8_t prior;        /* the prior, SPEC §7: 0 the mean of alpha, 1 one Dirichlet draw */
    uint8_t ablation;     /* CTRAIL_WITHOUT_* bits */
    uint8_t score;        /* PUCT's score, SPEC §8: 0 the trust blend, 1 the paper's */
    uint8_t shield;       /* the RSS safety shield, SPEC §11: 1 on (ctrail; the core's default veto rule), 0 off (paper) */
    uint8_t rollout_frames; /* the search's random rollouts: 0 exact, n a step in n frames instead
                             * of 15 (15 or more is exact); the tree's own steps stay exact (0) */
    uint8_t reserved[2];  /* 0 */
} ctrail_config;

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

typedef struct ctrail_recall_report { /* 32 bytes: what a recall found */
    uint64_t cycle;
    float c_t;               /* scalar trust C_t, SPEC §6.6 */
    float c_llm;             /* mean fresh commonsense trust, SPEC §3 */
    float c_kin;             /* feasibility of the majority action, SPEC §6.5 */
    uint16_t queries;        /* replies taken, failed ones included */
    uint16_t valid_answers;  /* replies with a valid action or relation */
    uint8_t majority_action; /* enum ctrail_action, 255 for none */
    uint8_t reserved[7];
} ctrail_recall_report;

typedef struct ctrail_pose {
    float x, y, heading;
} ctrail_pose;

typedef struct ctrail_veto { /* 24 bytes: one action the RSS shield vetoed, SPEC §11 */
    uint8_t action;   /* enum ctrail_action */
    uint8_t reason;   /* 0 it creates an RSS danger, 1 it leaves one worse than SLOWER would, 2 the ego hits the vehicle within the step */
    uint8_t reserved[2];
    uint32_t vehicle; /* the vehicle that caused it */
    float gap_lon, d_lon, gap_lat, d_lat; /* m, after the action: dangerous = both gaps below */
} ctrail_veto;

typedef struct ctrail_plan_result { /* 264 bytes */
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
    uint8_t shield;     /* 0 off, 1 on, 2 on and every offered action vetoed (the plan is SLOWER) */
    uint8_t veto_count; /* valid entries of vetoes */
    uint8_t reserved[2];
    ctrail_veto vetoes[5];
    uint32_t reserved_tail;
} ctrail_plan_result;

_Static_assert(sizeof(ctrail_config) == 96, "ctrail_config layout");
_Static_assert(sizeof(ctrail_veto) == 24, "ctrail_veto layout");
_Static_assert(sizeof(ctrail_vehicle) == 36, "ctrail_vehicle layout");
_Static_assert(sizeof(ctrail_observation) == 1216, "ctrail_observation layout");
_Static_assert(sizeof(ctrail_recall_report) == 32, "ctrail_recall_report layout");
_Static_assert(sizeof(ctrail_plan_result) == 264, "ctrail_plan_result layout");

/* The storage one planner needs. */
size_t ctrail_planner_size(void);
size_t ctrail_planner_align(void);
/* The core's defaults (profile ctrail) into *out. */
int32_t ctrail_config_default(ctrail_config *out);
/* The defaults of profile 0 (ctrail) or 1 (paper) into *out. */
int32_t ctrail_config_for_profile(uint8_t profile, ctrail_config *out);
/* A fresh planner (a new episode) in storage; config NULL for the defaults. */
int32_t ctrail_planner_init_with(void *storage, size_t size, const ctrail_config *config, uint64_t seed);
int32_t ctrail_planner_init(void *storage, size_t size, uint64_t seed);
/* The [0, 1] reward of the step that led to obs (SPEC §6.3). */
int32_t ctrail_update(void *planner, size_t size, const ctrail_observation *obs, float reward);
/* The replies to obs become trust (SPEC §3-§7); out may be NULL. */
int32_t ctrail_recall(void *planner, size_t size, const ctrail_observation *obs,
                      const ctrail_text *replies, size_t reply_count, ctrail_recall_report *out);
/* The search (SPEC §7-§8) for the last recall's observation. */
int32_t ctrail_plan(void *planner, size_t size, bool deadline_missed, ctrail_plan_result *out);
/* update (unless reward is NAN), recall and plan in one call. */
int32_t ctrail_plan_step(void *planner, size_t size, const ctrail_observation *obs,
                         const ctrail_text *replies, size_t reply_count, float reward,
                         bool deadline_missed, ctrail_plan_result *out);

#ifdef __cplusplus
}
#endif
#endif /* CTRAIL_H */
