"""The smallest controller: one observation out, its answer back
(docs/ipc.md, "A minimal client in Python"). Start `ctrail serve`, then
`python3 adapters/python/minimal_client.py [PREFIX [ROOT]]`."""
import sys
import time

import ctrail_ipc as ipc


def car(ident, x, lane):
    return {"id": ident, "x": x, "y": 4.0 * lane, "heading": 0.0, "speed": 25.0,
            "accel": 0.0, "lane": lane, "target_lane": lane, "target_speed": 25.0}


def main(prefix=ipc.DEFAULT_PREFIX, root=None):
    link = ipc.Link(prefix, root, "minimal-client")
    # A 4-lane highway, the ego in lane 1 at 25 m/s, one car 30 m ahead.
    observation = {
        "sequence": 0, "time": 0.0,
        "road": {"scenario": "highway", "lanes": 4, "speed_limit": 30.0, "length": 10000.0},
        "ego": car(0, 100.0, 1),
        "neighbours": [car(1, 130.0, 1)],
    }
    episode = ipc.fresh_episode_id()  # a fresh random id per episode
    start = time.monotonic()
    while link.planners() == 0 and time.monotonic() - start < 30:
        time.sleep(0.01)
    msg = ipc.observation_msg(episode, observation, 0, None)
    link.publish(msg)
    answer, _others = ipc.wait_for_answer(link, episode, 0, timeout=30, resend=msg)
    link.close()
    if answer is None:
        sys.exit("no answer within 30 s: is `ctrail serve` running with the same prefix?")
    refusal = ipc.refusal_of(answer)
    if refusal is not None:
        print(f"refused: {refusal}")
    else:
        print(f"action {ipc.ACTIONS[answer.action]} (C_t {answer.c_t:.3f})")


if __name__ == "__main__":
    main(*sys.argv[1:])
