"""The rig rehearsal's controller process: the fake UR controller whose joints drive the simulated
page and pad (:class:`~qpflip.testing.rig_world.RigWorld`), stepped in the same tick.

Run as ``python -m qpflip.testing.rig_server '<FakeURConfig json>' '<world json>'`` (the
:class:`~qpflip.testing.rig.RigStandIn` does this). Each controller tick integrates the joint
commands (``FakeRobot.step``), then steps the page by the same period with the new joint
positions. Besides the fake's own control requests, the parent asks for ``pad`` (the pad's latest
raw sample, served by the XELA stand-in) and ``scene`` (page edge and finger, rendered by the
camera stand-in), and ``world`` (a state summary).
"""

from __future__ import annotations

import json
import sys

from qpflip.backends.sim import SimConfig
from qpflip.config import load_robot_config
from qpflip.sim.books import get_book
from qpflip.testing.fake_ur_config import FakeURConfig
from qpflip.testing.fake_ur_server import FakeURServer, serve
from qpflip.testing.rig_world import RigWorld


class RigServer(FakeURServer):
    """A :class:`FakeURServer` that steps a :class:`RigWorld` after every controller tick."""

    def __init__(self, config: FakeURConfig, world: RigWorld) -> None:
        super().__init__(config)
        self.world = world
        self.world_errors = 0

    def _tick(self) -> None:
        super()._tick()
        r = self.robot
        try:
            self.world.step(r.t, r.q, r.dt)
        except Exception as exc:  # a world failure must not take the controller down
            self.world_errors += 1
            if self.world_errors == 1:
                r.event("world_error", f"{type(exc).__name__}: {exc}")

    def _control(self, req: dict[str, object]) -> dict[str, object]:
        op = req.get("op")
        if op == "pad":
            return {"ok": True, **self.world.pad()}
        if op == "scene":
            return {"ok": True, **self.world.scene()}
        if op == "world":
            return {"ok": True, "world": self.world.state(), "world_errors": self.world_errors}
        return super()._control(req)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the rehearsal's controller process."""
    args = sys.argv[1:] if argv is None else argv
    config = FakeURConfig.from_dict(json.loads(args[0]))
    spec = json.loads(args[1])
    robot = load_robot_config(spec.get("robot"))
    world = RigWorld(robot, get_book(spec["book"]), SimConfig(seed=int(spec.get("seed", 0))))
    return serve(RigServer(config, world), config)


if __name__ == "__main__":
    sys.exit(main())
