"""The margin the Cartesian rows' linearisation needs (docs/servo.md, "Cartesian constraints").

Run: ``python benchmarks/linearisation_margin.py [--samples 20000] [--seed 0]``.

For random joint states inside the working range and joint velocities at the servo's caps (every
joint at +-qd_max, random signs: the largest step the box can allow), the second-order error of
the row's model ``p(q + qd dt) ~ p(q) + J_p qd dt`` is measured with exact forward kinematics,
``|p(q + qd dt) - p(q) - J_p qd dt|`` (the worst over all normals n), per robot point and period,
and set against the bound ``e2 = 1/2 |delta|' Lambda |delta|`` that the servo adds to its margin
every cycle (:mod:`qpflip.servo.constraints`). The bound must never be below the measurement.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pinocchio as pin

from qpflip.app.stress import _plane_candidates
from qpflip.config import load_robot_config
from qpflip.servo.constraints import ConstraintStack, make_constraint
from qpflip.servo.robot import FingerRobot


def measure(samples: int = 20_000, seed: int = 0, periods: tuple[float, ...] = (0.008, 0.002)) -> str:
    """Worst measured second-order error and the bound, per point and period, as Markdown."""
    base = load_robot_config()
    config = _plane_candidates(base)
    robot = FingerRobot(config)
    constraints = [make_constraint(c, robot) for c in config.constraints]
    lim = config.limits
    rng = np.random.default_rng(seed)
    lines = [
        "| point | period | worst measured [mm] | bound e2 at the caps [mm] | measured / bound |",
        "|---|---|---|---|---|",
    ]
    for dt in periods:
        ConstraintStack(constraints, lim, dt)  # the same bounds the servo uses
        worst = np.zeros(len(constraints))
        for _ in range(samples):
            q = rng.uniform(lim.q_min + lim.position_margin, lim.q_max - lim.position_margin)
            qd = lim.velocity_max * rng.choice([-1.0, 1.0], 6)
            pin.computeJointJacobians(robot.model, robot.data, q)
            pin.updateFramePlacements(robot.model, robot.data)
            p0, J = [], []
            for c in constraints:
                fid = c.frame_id  # type: ignore[attr-defined]
                p0.append(robot.data.oMf[fid].translation.copy())
                J.append(pin.getFrameJacobian(robot.model, robot.data, fid, pin.LOCAL_WORLD_ALIGNED)[:3])
            p1 = robot.frame_positions(q + qd * dt, [c.frame_id for c in constraints])  # type: ignore[attr-defined]
            for k in range(len(constraints)):
                worst[k] = max(worst[k], float(np.linalg.norm(p1[k] - p0[k] - J[k] @ qd * dt)))
        step = lim.velocity_max * dt
        for k, c in enumerate(constraints):
            bound = 0.5 * step @ c.curvature @ step
            lines.append(
                f"| {c.name.split('@')[1]} | {dt * 1e3:g} ms | {worst[k] * 1e3:.4f} | {bound * 1e3:.4f} | "
                f"{worst[k] / bound:.2f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--samples", type=int, default=20_000, help="random states per period (default 20000)"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(f"{args.samples} random states per period, every joint at +-qd_max")
    print(measure(args.samples, args.seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
