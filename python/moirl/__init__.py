"""moirl — inverse optimal control and inverse reinforcement learning of human and robot motion.

The Python front of the Rust library (the same code as the ``moirl`` command, no second
implementation): numpy float64 arrays in and out, shapes checked (``ValueError`` naming the
argument), NaN refused, Rust errors raised with the same text (``FileNotFoundError`` for a
missing file or folder, ``ValueError`` for invalid input, :class:`MoirlError` otherwise), the
GIL released during solves, fits and simulations, Ctrl-C stopping a long ``learn`` cleanly.

- :class:`Robot` — a URDF model (or :func:`human_arm`) and its dynamics: ``mass_matrix``,
  ``rnea``, ``aba``, ``aba_derivatives``, ``frame_position``, ``frame_velocity``.
- :class:`Problem` — a reaching DOC (``Problem.from_toml`` or keyword arguments);
  ``problem.solve(solver="ddp")`` gives a :class:`Solution` (``xs``, ``us``, ``cost``, ``kkt``,
  ``sensitivities()``).
- :func:`features`, :func:`feature_totals` — the cost features and a trajectory's totals.
- :class:`Dataset`, :func:`learn` → :class:`Run`, :func:`simulate` — the study's pipeline.
"""

from ._moirl import (
    SOLVERS,
    Dataset,
    MoirlError,
    Problem,
    Robot,
    Run,
    Solution,
    __version__,
    feature_totals,
    features,
    human_arm,
    learn,
    simulate,
)

__all__ = [
    "SOLVERS",
    "Dataset",
    "MoirlError",
    "Problem",
    "Robot",
    "Run",
    "Solution",
    "__version__",
    "feature_totals",
    "features",
    "human_arm",
    "learn",
    "simulate",
]
