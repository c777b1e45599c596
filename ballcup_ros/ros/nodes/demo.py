"""``demo``: one short simulated episode on the embedded robot, printed (no ROS graph).

The arm swings the cup up and down through the computed-torque controller for
``--duration`` seconds; the demo prints where the ball went. It is the smoke test of
the simulated robot: MuJoCo arm + cup + string, Pinocchio inverse dynamics.

usage: python -m ballcup_ros demo [--duration S]
"""
from __future__ import annotations

import argparse

import numpy as np

from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.sim.simulator import BallCupSim


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="seconds (default 3)")
    args = parser.parse_args(argv)
    if not 0 < args.duration <= 60:
        parser.error(f"--duration = {args.duration} is not allowed: expected 0 < duration <= 60")

    sim, ctrl = BallCupSim(), InverseDynamics()
    q0 = sim.q
    amp = np.array([0.0, 0.25, 0.0, -0.35, 0.0, 0.3, 0.0])   # rad, a shoulder/elbow/wrist swing
    omega = 2 * np.pi * 1.5                                   # rad/s
    n = int(round(args.duration / sim.dt))
    top, slack = -np.inf, 0
    for k in range(n):
        t = k * sim.dt
        s = np.sin(omega * t) * min(1.0, t / 0.5)            # ramped in over 0.5 s
        q_ref = q0 + amp * s
        qd_ref = amp * omega * np.cos(omega * t) * min(1.0, t / 0.5)
        qdd_ref = -amp * omega ** 2 * s
        sim.step(ctrl.computed_torque(sim.q, sim.qd, q_ref, qd_ref, qdd_ref))
        rel = sim.ball_pos - sim.anchor_pos
        top = max(top, float(rel @ sim.cup_axis))
        slack += np.linalg.norm(rel) < sim.string_length - 1e-3
    print(f"simulated {n} control steps ({sim.time:.2f} s at {1 / sim.dt:.0f} Hz)")
    print(f"ball highest above the string anchor: {top:+.3f} m (string {sim.string_length:.2f} m)")
    print(f"string slack during {slack * sim.dt:.2f} s; ball in cup at the end: {sim.ball_in_cup()}")
    print(f"final ball position {np.round(sim.ball_pos, 3).tolist()} m, "
          f"rim centre {np.round(sim.cup_pos, 3).tolist()} m")
    return 0
