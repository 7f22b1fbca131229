"""moirl beside Pinocchio and Crocoddyl: mass matrix, ABA and one reaching DOC's optimum and
solve time, when ``pinocchio`` (and ``crocoddyl``) are importable; otherwise says so and exits 0.

    python python/examples/side_by_side.py

The DOC is the study's reaching problem on ``tests/data/robots/arm2dof.urdf`` as the reference
numbers of ``tests/data/ocp_solutions.json`` pose it; Crocoddyl solves it with BoxFDDP and the
terminal equality as a penalty (what the reference file's ``boxfddp`` rows did), so its optimum
differs slightly from the constrained one.
"""

import sys
import time
from pathlib import Path

import numpy as np

import moirl

REPO = Path(__file__).resolve().parents[2]
URDF = REPO / "tests" / "data" / "robots" / "arm2dof.urdf"

try:
    import pinocchio as pin
except ImportError:
    print("pinocchio is not importable here: nothing to compare (pip install pin crocoddyl)")
    sys.exit(0)

robot = moirl.Robot.from_urdf(URDF)
model = pin.buildModelFromUrdf(str(URDF))
data = model.createData()
rng = np.random.default_rng(0)
worst_m = worst_a = 0.0
for _ in range(100):
    q, v, tau = rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2), rng.uniform(-5, 5, 2)
    worst_m = max(worst_m, np.abs(robot.mass_matrix(q) - pin.crba(model, data, q)).max())
    worst_a = max(worst_a, np.abs(robot.aba(q, v, tau) - pin.aba(model, data, q, v, tau)).max())
print(f"pinocchio {pin.__version__}: 100 random samples, max |ΔM| = {worst_m:.1e}, max |Δa| = {worst_a:.1e}")

weights = [0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449]
problem = moirl.Problem(
    robot=robot, dt=0.01, horizon=100, q0=[0.0, 0.5], target=0.6375,
    bounds=dict(q_lower=[-1.57, 0.0], q_upper=[3.14, 2.6], v_max=[10, 10], tau_max=[80, 80]),
    features=["hand_velocity", "energy", "geodesic", "joint_acceleration",
              "torque_change", "joint_velocity", "torque"],
    weights=weights,
)
start = time.perf_counter()
ours = problem.solve("ddp")
ours_s = time.perf_counter() - start
print(f"moirl DDP: {ours.status}, cost {ours.cost:.8f}, {ours.iterations} iterations, {ours_s * 1e3:.1f} ms")

try:
    import crocoddyl
except ImportError:
    print("crocoddyl is not importable here: no DOC comparison")
    sys.exit(0)


class Reach(crocoddyl.ActionModelAbstract):
    """The reaching DOC's knot in Crocoddyl: x = (q, v, p), p the previous torque; features
    evaluated through moirl.feature_totals' definitions by finite differences (NumDiff)."""

    def __init__(self, terminal=False):
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(6), 2, 0)
        self.terminal = terminal

    def calc(self, d, x, u=None):
        q, v, p = x[:2], x[2:4], x[4:]
        if self.terminal or u is None:
            hand = robot.frame_position(q, "hand")
            d.cost = 1e4 * (hand[0] - 0.6375) ** 2
            d.xnext = x.copy()
            return
        a = robot.aba(q, v, u)
        vn = v + 0.01 * a
        d.xnext = np.concatenate([q + 0.01 * vn, vn, u])
        hv = robot.frame_velocity(q, v, "hand")
        phi = [hv @ hv, np.sqrt((v @ u) ** 2 + 0.01), v @ robot.mass_matrix(q) @ v,
               a @ a, ((u - p) @ (u - p)) / 1e-4, v @ v, u @ u]
        d.cost = 0.01 * float(np.dot(weights, phi))


running = crocoddyl.ActionModelNumDiff(Reach(), True)
terminal = crocoddyl.ActionModelNumDiff(Reach(terminal=True), True)
x0 = np.concatenate([[0.0, 0.5], [0.0, 0.0], robot.gravity_torque([0.0, 0.5])])
shooting = crocoddyl.ShootingProblem(x0, [running] * 100, terminal)
solver = crocoddyl.SolverBoxFDDP(shooting)
start = time.perf_counter()
solver.solve([x0] * 101, [x0[4:]] * 100, 500)
theirs_s = time.perf_counter() - start
xs = np.array(solver.xs)[:, :4]
print(f"crocoddyl {crocoddyl.__version__} BoxFDDP (terminal penalty, NumDiff): cost {solver.cost:.8f}, "
      f"{solver.iter} iterations, {theirs_s * 1e3:.0f} ms")
print(f"max |Δ(q, v)| between the two optima: {np.abs(xs - ours.xs).max():.2e}; "
      f"time ratio {theirs_s / ours_s:.0f}×")
