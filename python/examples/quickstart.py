"""Quickstart: load the planar arm, solve a reach with DDP, look at the result (and plot it when
matplotlib is installed).

    pip install ./python
    python python/examples/quickstart.py
"""

from pathlib import Path

import numpy as np

import moirl

REPO = Path(__file__).resolve().parents[2]

# The arm: a URDF (robots/human_arm_planar.urdf), or one generated from anthropometrics.
arm = moirl.human_arm(sex="male", mass=72.0, upper_arm=0.31, forearm=0.27, hand=0.19)
q, v = np.array([0.0, 0.5]), np.zeros(2)
print(arm)
print("mass matrix at q0:\n", arm.mass_matrix(q))
print("gravity torque at q0 (N·m):", arm.rnea(q, v, np.zeros(2)))
print("fingertip at q0 (m):", arm.frame_position(q, "hand"))

# The reaching DOC of the study: from rest at q0, the fingertip's x at the bar in 1 s
# (100 knots of 10 ms), the seven candidate costs with equal-contribution weights.
problem = moirl.Problem(
    robot=arm,
    dt=0.01,
    horizon=100,
    q0=q,
    target=0.85 * (0.31 + 0.27 + 0.19),
    features=["hand_velocity", {"type": "energy", "epsilon": 0.01}, "geodesic",
              "joint_acceleration", "torque_change", "joint_velocity", "torque"],
    weights=[0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449],
)
solution = problem.solve(solver="ddp")
print(solution)
print("KKT residual:", solution.kkt)
totals = moirl.feature_totals(problem, solution.xs, solution.us)
for name, total, w in zip(problem.feature_names, totals[0], problem.weights[0]):
    print(f"  {name:20s} Φ = {total:10.4f}   W·Φ = {w * total:.4f}")

# The same DOC from a problem file (the format of `moirl solve --problem`).
from_file = moirl.Problem.from_toml(REPO / "examples" / "reach.toml").solve()
print("examples/reach.toml:", from_file)

# How the solution moves with the target (implicit function theorem, no re-solve).
dx = solution.sensitivities()["target"]["dxs"][0]
print("∂q_T/∂target (rad/m):", dx[-1, :2])

try:
    import matplotlib.pyplot as plt
except ImportError:
    print("matplotlib is not installed: no plot (pip install matplotlib)")
else:
    t = np.arange(problem.horizon + 1) * problem.dt
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
    ax1.plot(t, np.degrees(solution.xs[:, :2]), label=arm.joint_names)
    ax1.set(xlabel="time (s)", ylabel="joint angle (deg)", title="optimal reach")
    ax1.legend()
    ax2.plot(t[:-1], solution.us, label=arm.joint_names)
    ax2.set(xlabel="time (s)", ylabel="torque (N·m)")
    ax2.legend()
    fig.tight_layout()
    out = Path("quickstart.png")
    fig.savefig(out, dpi=120)
    print(f"wrote {out.resolve()}")
