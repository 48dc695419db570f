"""A fixed-rate control loop against a fake robot: what running contarm on a real arm looks like.

    python examples/realtime_loop.py [--rate 100] [--seconds 5] [--backend auto|numba|numpy]

The fake robot integrates the commanded joint velocities and reads its proximity bands from the
paper's tube (contarm.SimulatedSensors); a real robot replaces the three methods of FakeRobot by
its own I/O.  Each tick: read_joints, read_sensors, Controller.step, send_velocity, then sleep to
the next tick.  Prints timing statistics of the step and of the whole tick, and the late ticks.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import contarm


class FakeRobot:
    """A simulated arm with the interface of a real one (joint values, sensor readings, velocity
    commands); readings get a little noise and an occasional dropout (NaN)."""

    def __init__(self, sc, seed: int = 0) -> None:
        self.arm, self.q = sc.arm, sc.arm.start.copy()
        self.sensors = contarm.SimulatedSensors.from_scenario(sc)
        self.qdot = np.zeros(sc.arm.dof)
        self.t_last = time.perf_counter()
        self.t0 = self.t_last
        self.rng = np.random.default_rng(seed)

    def _advance(self) -> None:
        now = time.perf_counter()
        self.q = np.clip(self.q + self.qdot * (now - self.t_last), self.arm.lower, self.arm.upper)
        self.t_last = now

    def read_joints(self) -> np.ndarray:
        self._advance()
        return self.q.copy()

    def read_sensors(self) -> np.ndarray:
        r = self.sensors.read(self.q, self.t_last - self.t0)
        r = r + self.rng.normal(0.0, 2e-4, r.shape)  # 0.2 mm of noise (inf stays inf)
        r[self.rng.random(r.shape) < 0.01] = np.nan  # 1 % dropouts
        return r

    def send_velocity(self, qdot: np.ndarray) -> None:
        self._advance()
        self.qdot[:] = qdot


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=100.0, help="control rate (Hz)")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--backend", default="auto", choices=("auto", "numba", "numpy"))
    args = ap.parse_args()
    sc = contarm.example("paper-tube")
    ctl = contarm.Controller.from_scenario(sc, backend=args.backend)
    robot = FakeRobot(sc)
    qdot = np.zeros(sc.arm.dof)
    targets = list(np.asarray(sc.targets))
    # the first call compiles the kernels (or loads them from numba's disk cache): not in the loop
    ctl.step(robot.read_joints(), robot.read_sensors(), targets[0], 0.0, out=qdot)
    ctl.reset()
    period = 1.0 / args.rate
    n = int(args.seconds * args.rate)
    step_us, tick_us, late = np.empty(n), np.empty(n), 0
    t0 = time.perf_counter()
    next_tick = t0
    for k in range(n):
        tick = time.perf_counter()
        q = robot.read_joints()
        r = robot.read_sensors()
        tip = sc.arm.position(q, float(sc.arm.n_sections))
        while len(targets) > 1 and np.linalg.norm(tip - targets[0]) <= sc.controller["tolerance"]:
            targets.pop(0)
        s0 = time.perf_counter()
        ctl.step(q, r, targets[0], tick - t0, out=qdot)
        step_us[k] = (time.perf_counter() - s0) * 1e6
        robot.send_velocity(qdot)
        tick_us[k] = (time.perf_counter() - tick) * 1e6
        next_tick += period
        wait = next_tick - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        else:
            late += 1
            next_tick = time.perf_counter()  # a late tick: start the next one now (no catching up)
    left = len(targets)
    print(
        f"{n} ticks at {args.rate:g} Hz ({ctl.backend}); {late} late; {len(sc.targets) - left + 1} of "
        f"{len(sc.targets)} targets begun"
    )
    for name, a in (("Controller.step", step_us), ("whole tick", tick_us)):
        print(f"  {name:16s} median {np.median(a):7.1f} us  p99 {np.percentile(a, 99):7.1f} us  max {a.max():7.1f} us")


if __name__ == "__main__":
    main()
