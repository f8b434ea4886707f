/* scenes.h: the scenes tests/smoke.c (on the host) and firmware/cycles.c
 * (on the host and the emulated Cortex-M4F) plan in: the highway of the
 * smoke test (the ego and two neighbours on three lanes, moving 25 m a
 * step) and a dense variant with `neighbours` others around the ego. */
#ifndef CTRAIL_SCENES_H
#define CTRAIL_SCENES_H

#include "ctrail.h"

static inline ctrail_vehicle scene_car(uint32_t id, float x, int32_t lane, float speed) {
    ctrail_vehicle v = {0};
    v.id = id;
    v.x = x;
    v.y = 4.0f * (float)lane;
    v.speed = speed;
    v.lane = lane;
    v.target_lane = lane;
    v.target_speed = speed;
    return v;
}

static inline void smoke_scene(ctrail_observation *o, uint64_t step) {
    *o = (ctrail_observation){0};
    o->sequence = step;
    o->time = (float)step;
    o->scenario = CTRAIL_HIGHWAY;
    o->lanes = 3;
    o->speed_limit = 30.0f;
    o->length = 2000.0f;
    float dx = 25.0f * (float)step;
    o->ego = scene_car(659, 100.0f + dx, 1, 25.0f);
    o->neighbour_count = 2;
    o->neighbours[0] = scene_car(992, 130.0f + dx, 2, 25.0f);
    o->neighbours[1] = scene_car(712, 160.0f + dx, 1, 22.0f);
}

static inline void dense_scene(ctrail_observation *o, uint32_t neighbours, uint64_t step) {
    smoke_scene(o, step);
    o->neighbour_count = neighbours;
    float dx = 25.0f * (float)step;
    for (uint32_t k = 0; k < neighbours; k++) {
        o->neighbours[k] =
            scene_car(k + 1, 60.0f + 15.0f * (float)k + dx, (int32_t)(k % 3), 22.0f + (float)(k % 5));
    }
}

#endif
