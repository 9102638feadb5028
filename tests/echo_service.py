"""A tiny test service (not part of the user surface): ``python -m tests.echo_service``.

Answers plan queries with the first candidate (policy "explode" raises inside the handler),
turns each Features message into a Decision, prints a greeting to stdout.
"""

from __future__ import annotations

import os
import sys
import time

from shared.bus.entry import service_main
from shared.bus.service import Service
from shared.contract import Known, keys
from shared.contract import messages as m

ACTIONS = Known(actions={"look", "grasp", "hit", "shake"}, modalities={"v", "h", "ah", "as"})


class Echo(Service):
    name = "echo"

    def setup(self) -> None:
        print(f"echo says hello from {self.instance}", flush=True)
        if os.environ.get("ECHO_SLOW_START"):
            time.sleep(float(os.environ["ECHO_SLOW_START"]))
        self.serve(keys.plan(self.robot), m.PlanQuery, m.PlanReply, self.on_plan, ACTIONS)
        self.subscribe(keys.features(self.robot, "*"), m.Features, self.on_features, ACTIONS)

    def on_plan(self, q: m.PlanQuery) -> m.PlanReply:
        if q.policy == "explode":
            raise RuntimeError("asked to explode")
        return m.PlanReply(header=self.header(), action=(q.candidates or [None])[0],
                           policy=q.policy, remaining=m.Gain(0.0, 0.0))

    def on_features(self, msg: m.Features, key: str) -> None:
        self.publish(keys.decision(self.robot), m.Decision(
            header=self.header(msg.header.episode, msg.header.step), action=msg.action,
            policy="echo", gains={}, remaining=m.Gain(0.0, 0.0), n_evals=0, compute_ms=0.0))


def main(argv=None) -> int:
    return service_main(Echo, argv)


if __name__ == "__main__":
    sys.exit(main())
