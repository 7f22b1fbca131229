"""moirl beside Pinocchio and Crocoddyl: mass matrix, ABA and one reaching DOC's optimum and
solve time, when ``pinocchio`` (and ``crocoddyl``) are importable; otherwise says so and exits 0.

    pip install pin crocoddyl   # optional
    python python/examples/side_by_side.py

The DOC is one both can state with their own building blocks: the arm of
``tests/data/robots/arm2dof.urdf`` from rest at q0 = (0, 0.5) rad, 100 knots of 10 ms
(semi-implicit Euler in both), cost ``Σ dt (w_v |v|² + w_τ |τ|²)`` (moirl's joint_velocity and
torque; Crocoddyl's state and control residuals), the hand's x at 0.6375 m at the end — a hard
constraint in moirl, a stiff penalty in Crocoddyl's FDDP (which has no constraints; the residual
is a small Python class on Pinocchio's frame kinematics), so the two optima differ by the
penalty's slack. (Crocoddyl's own frame residuals crashed the pip wheels crocoddyl 3.2.1 /
pin 4.1.0 on this project's machine, hence no hand-velocity cost here.)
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

W_V, W_TAU = 0.1, 1e-3
T, DT, TARGET, Q0 = 100, 0.01, 0.6375, np.array([0.0, 0.5])
problem = moirl.Problem(
    robot=robot, dt=DT, horizon=T, q0=Q0, target=TARGET,
    bounds=dict(q_lower=[-np.inf] * 2, q_upper=[np.inf] * 2, v_max=[np.inf] * 2, tau_max=[np.inf] * 2),
    features=["joint_velocity", "torque"],
    weights=[W_V, W_TAU],
)
ours = problem.solve("ddp")  # warm-up
best = min(problem.solve("ddp").time_s for _ in range(20))
hand = robot.frame_position(ours.xs[-1, :2], "hand")[0]
print(f"moirl DDP: {ours.status}, cost {ours.cost:.6f}, {ours.iterations} iterations, "
      f"{best * 1e3:.2f} ms (best of 20), hand x error {hand - TARGET:+.1e} m")

try:
    import crocoddyl
except ImportError:
    print("crocoddyl is not importable here: no DOC comparison")
    sys.exit(0)

state = crocoddyl.StateMultibody(model)
actuation = crocoddyl.ActuationModelFull(state)
hand_id = model.getFrameId("hand")
PENALTY = 1e7


class HandX(crocoddyl.ResidualModelAbstract):
    """r = x_hand(q) − target (m), with its Jacobian from Pinocchio."""

    def __init__(self):
        crocoddyl.ResidualModelAbstract.__init__(self, state, 1, 2, True, False, False)

    def calc(self, d, x, u=None):
        pin.framesForwardKinematics(model, data, x[:2])
        d.r[0] = data.oMf[hand_id].translation[0] - TARGET

    def calcDiff(self, d, x, u=None):
        jacobian = pin.computeFrameJacobian(model, data, x[:2], hand_id, pin.LOCAL_WORLD_ALIGNED)
        d.Rx[:2] = jacobian[0, :]


def knot(terminal: bool) -> crocoddyl.IntegratedActionModelEuler:
    costs = crocoddyl.CostModelSum(state)
    if terminal:
        costs.addCost("reach", crocoddyl.CostModelResidual(state, HandX()), PENALTY)
    else:
        # crocoddyl's quadratic costs are ½|r|²: twice moirl's weights give w |r|²
        v_only = crocoddyl.ActivationModelWeightedQuad(np.array([0.0, 0.0, 1.0, 1.0]))
        costs.addCost("joint_velocity", crocoddyl.CostModelResidual(
            state, v_only, crocoddyl.ResidualModelState(state, np.zeros(4))), 2 * W_V)
        costs.addCost("torque", crocoddyl.CostModelResidual(
            state, crocoddyl.ResidualModelControl(state)), 2 * W_TAU)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
    return crocoddyl.IntegratedActionModelEuler(dam, 0.0 if terminal else DT)


x0 = np.concatenate([Q0, np.zeros(2)])
# Crocoddyl's knot must be Pinocchio's ABA under semi-implicit Euler; on an install whose
# crocoddyl and pinocchio builds do not match it is not (seen with the pip wheels crocoddyl
# 3.2.1 + pin 4.1.0), and then nothing below would compare like with like.
probe, probe_u = np.array([0.3, 1.0, 0.5, -0.2]), np.array([1.0, 0.5])
running_knot = knot(False)
knot_data = running_knot.createData()
running_knot.calc(knot_data, probe, probe_u)
v_next = probe[2:] + DT * pin.aba(model, data, probe[:2], probe[2:], probe_u)
expected = np.concatenate([probe[:2] + DT * v_next, v_next])
if np.abs(knot_data.xnext - expected).max() > 1e-9:
    print(f"crocoddyl {crocoddyl.__version__}: its Euler step disagrees with pinocchio's ABA by "
          f"{np.abs(knot_data.xnext - expected).max():.1e} on this install (crocoddyl and pinocchio "
          "builds that do not match): no DOC comparison")
    sys.exit(0)
shooting = crocoddyl.ShootingProblem(x0, [running_knot] * T, knot(True))
# the same initial guess as moirl's: the gravity torque of q0 held, from a feasible rollout
us0 = [robot.gravity_torque(Q0)] * T
xs0 = shooting.rollout(us0)
times = []
for _ in range(20):
    solver = crocoddyl.SolverFDDP(shooting)
    start = time.perf_counter()
    solver.solve(xs0, us0, 500)
    times.append(time.perf_counter() - start)
xs = np.array(solver.xs)
theirs_hand = robot.frame_position(xs[-1, :2], "hand")[0]
running = solver.cost - 0.5 * PENALTY * (theirs_hand - TARGET) ** 2
print(f"crocoddyl {crocoddyl.__version__} FDDP: cost {running:.6f} (without the penalty), "
      f"{solver.iter} iterations, {min(times) * 1e3:.2f} ms (best of 20), feasible {solver.isFeasible}, "
      f"hand x error {theirs_hand - TARGET:+.1e} m")
print(f"max |Δ(q, v)| between the two optima: {np.abs(xs - ours.xs).max():.1e}; "
      f"max |Δτ|: {np.abs(np.array(solver.us) - ours.us).max():.1e} N·m")
