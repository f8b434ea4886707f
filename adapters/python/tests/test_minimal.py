"""minimal_client.py against `ctrail serve`, and a refusal decoded on
the Python side: a NaN in the ego is refused, typed, within the answer
to that very observation, and the planner keeps serving."""
import contextlib
import io
import unittest

import support
import ctrail_ipc as ipc
import minimal_client


class Minimal(unittest.TestCase):
    def setUp(self):
        self.ns = support.Namespace("min")
        self.addCleanup(self.ns.close)
        self.serve = support.Serve(self.ns)
        self.addCleanup(self.serve.stop)

    def test_the_minimal_client_gets_an_action(self):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            minimal_client.main(self.ns.prefix, self.ns.root)
        self.assertRegex(out.getvalue(), r"^action (LANE_LEFT|IDLE|LANE_RIGHT|FASTER|SLOWER) \(C_t ")

    def test_a_nan_is_refused_with_its_reason_and_the_next_one_planned(self):
        link = ipc.Link(self.ns.prefix, self.ns.root, "test-refusal")
        self.addCleanup(link.close)
        car = minimal_client.car
        obs = {"sequence": 0, "time": 0.0,
               "road": {"scenario": "highway", "lanes": 4, "speed_limit": 30.0, "length": 10000.0},
               "ego": dict(car(0, 100.0, 1), speed=float("nan")),
               "neighbours": [car(1, 130.0, 1)]}
        episode = ipc.fresh_episode_id()
        bad = ipc.observation_msg(episode, obs, 1, None)
        link.publish(bad)
        answer, _ = ipc.wait_for_answer(link, episode, 0, support.HUNG, resend=bad)
        self.assertIsNotNone(answer)
        self.assertEqual(answer.status, ipc.STATUS_REFUSED)
        refusal = ipc.refusal_of(answer)
        self.assertEqual((refusal.reason, refusal.problem, refusal.field),
                         ("invalid", "non_finite", "ego.speed"))
        self.assertEqual(str(refusal), "ego.speed: non_finite")
        with self.assertRaises(ValueError):
            ipc.plan_dict(answer)
        good = ipc.observation_msg(episode, dict(obs, ego=car(0, 100.0, 1)), 2, None)
        link.publish(good)
        answer, _ = ipc.wait_for_answer(link, episode, 0, support.HUNG, resend=good)
        self.assertEqual(answer.status, ipc.STATUS_PLANNED)
        self.assertIn(ipc.plan_dict(answer)["action"], ipc.ACTION_VARIANTS)


if __name__ == "__main__":
    unittest.main()
