"""Type stubs of the extension module ``moirl._moirl`` (re-exported by ``moirl``).

Conventions: arrays in are anything ``numpy.asarray(x, dtype=float64)`` reads, with their shape
checked (``ValueError`` naming the argument and the expected shape) and NaN refused; arrays out
are new float64 arrays. SI units throughout (rad, rad/s, m, kg, N·m, s). Errors: a missing file or
folder is ``FileNotFoundError``, invalid input ``ValueError``, anything else :class:`MoirlError`;
the texts are the Rust library's.
"""

import os
from pathlib import Path
from typing import Any, Dict, List, Literal, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
SOLVERS: List[str]
"""The solver names: ``ddp`` (constrained DDP, augmented Lagrangian) and ``sqp`` (SQP with
Clarabel QPs)."""

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]
PathLike = Union[str, "os.PathLike[str]"]

class MoirlError(RuntimeError):
    """An error of moirl that is not about the input: a solve without a solution to
    differentiate, an internal error (a bug: please report it)."""

class Robot:
    """A fixed-base rigid-body model: joints in Pinocchio's order (depth first), SI units,
    gravity in world coordinates. Immutable; safe to share between threads."""

    @staticmethod
    def from_urdf(path: PathLike) -> "Robot":
        """Loads a URDF file (revolute, continuous, prismatic and fixed joints; fixed joints are
        merged; meshes ignored; every link is a frame). Joint limits become a problem's default
        bounds."""
    @property
    def nq(self) -> int:
        """Number of configuration coordinates."""
    @property
    def nv(self) -> int:
        """Number of velocity coordinates (= nq)."""
    @property
    def path(self) -> Optional[Path]:
        """The URDF file it was loaded from (None for a generated arm or a problem's copy)."""
    @property
    def name(self) -> str:
        """The model's name."""
    @property
    def joint_names(self) -> List[str]:
        """Joint names in coordinate order."""
    @property
    def frame_names(self) -> List[str]:
        """Frame names (one per URDF link)."""
    @property
    def gravity(self) -> FloatArray:
        """Gravity (m/s²) in world coordinates, shape (3,)."""
    @property
    def warnings(self) -> List[str]:
        """Non-fatal remarks made while loading (e.g. 0/0 limits read as unbounded)."""
    @property
    def limits(self) -> Dict[str, FloatArray]:
        """Joint limits: ``lower``, ``upper`` (rad or m), ``velocity``, ``effort``, each (nv,)
        (±inf: unbounded)."""
    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """The joint-space mass matrix M(q) (CRBA), shape (nv, nv)."""
    def rnea(self, q: ArrayLike, v: ArrayLike, a: ArrayLike) -> FloatArray:
        """Inverse dynamics τ = M(q) a + C(q, v) v + g(q) (N·m), shape (nv,)."""
    def nonlinear_effects(self, q: ArrayLike, v: ArrayLike) -> FloatArray:
        """C(q, v) v + g(q) (N·m), shape (nv,)."""
    def gravity_torque(self, q: ArrayLike) -> FloatArray:
        """g(q) (N·m), shape (nv,)."""
    def aba(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Forward dynamics a = M(q)⁻¹ (τ − C(q, v) v − g(q)) (rad/s²), shape (nv,)."""
    def aba_derivatives(
        self, q: ArrayLike, v: ArrayLike, tau: ArrayLike
    ) -> Tuple[FloatArray, FloatArray, FloatArray]:
        """The exact derivatives of forward dynamics: (∂a/∂q, ∂a/∂v, ∂a/∂τ = M⁻¹), each
        (nv, nv)."""
    def frame_position(self, q: ArrayLike, frame: str) -> FloatArray:
        """World position (m) of the frame's origin, shape (3,); an unknown frame is a
        ``ValueError`` listing the known ones."""
    def frame_velocity(self, q: ArrayLike, v: ArrayLike, frame: str) -> FloatArray:
        """World-aligned linear velocity (m/s) of the frame's origin (Pinocchio's
        LOCAL_WORLD_ALIGNED linear part), shape (3,)."""

def human_arm(*, sex: Literal["male", "female"], mass: float, upper_arm: float, forearm: float, hand: float) -> Robot:
    """The planar shoulder–elbow arm of a subject from anthropometrics (Dumas et al. 2007 segment
    masses, centres of mass and radii of gyration): body ``mass`` in kg, segment lengths in m
    (shoulder→elbow, elbow→wrist, wrist→3rd fingertip). Joints ``[shoulder, elbow]`` (rad, 0 with
    the arm hanging down, positive forward); frames ``shoulder_base``, ``upper_arm``,
    ``forearm``, ``wrist``, ``hand`` (the fingertip); gravity (0, 0, −9.81)."""

FeatureSpec = Union[str, Mapping[str, Any]]

class Problem:
    """A direct optimal control problem (DOC): minimise ``Σ_k dt Σ_i W[window(k), i] φ_i(x_k,
    u_k, u_{k−1})`` over T running knots of the robot's discrete dynamics from rest at q0
    (``u_{−1} = g(q0)``), subject to the frame's world coordinates on ``axes`` at knot T equal to
    ``target`` (and v_T = 0 with ``rest``) and box bounds on q, v (every knot) and u. Knot k
    belongs to window ``⌊k·N_w/T⌋``. Immutable: :meth:`with_weights` makes a changed copy."""

    def __new__(
        cls,
        *,
        robot: Union[Robot, PathLike],
        dt: float,
        horizon: int,
        q0: ArrayLike,
        target: Union[float, ArrayLike],
        features: Sequence[FeatureSpec],
        weights: ArrayLike,
        frame: str = "hand",
        axes: Optional[Sequence[Literal["x", "y", "z"]]] = None,
        rest: bool = False,
        bounds: Optional[Mapping[str, ArrayLike]] = None,
        integrator: Literal["semi_implicit_euler", "rk4"] = "semi_implicit_euler",
    ) -> "Problem":
        """A problem from keyword arguments.

        - ``robot``: a :class:`Robot` or a URDF path; ``dt`` the time step (s); ``horizon`` T.
        - ``q0``: start posture (nv,), within the bounds; the arm starts at rest.
        - ``target``: the required coordinate(s) (m) of ``frame``'s origin at knot T on ``axes``
          (default ``["x"]`` for one value, ``["x", "y", "z"]`` for three).
        - ``features``: feature names or dicts ``{"type": name, parameters…}`` (see
          :func:`features`), the columns of ``weights``.
        - ``weights``: (N_w, N_Φ) non-negative, multiplying the raw dt-summed features; a 1-D
          (N_Φ,) array is one window.
        - ``bounds``: any of ``q_lower``, ``q_upper``, ``v_max``, ``tau_max`` (nv,) (inf:
          unbounded); the URDF's limits otherwise.
        """
    @staticmethod
    def from_toml(path: PathLike) -> "Problem":
        """Loads a TOML problem file (the format of ``moirl solve --problem``; ``robot``
        relative to the file); errors name the file and the key."""
    def solve(
        self,
        solver: Literal["ddp", "sqp"] = "ddp",
        warm_start: Union["Solution", Tuple[ArrayLike, ArrayLike], None] = None,
    ) -> "Solution":
        """Solves the problem (the GIL is released) and returns its :class:`Solution` whatever
        the status (non-convergence is a status, not an exception). ``warm_start``: a solution
        of this problem (or one of the same size), or ``(xs, us)`` with xs (T+1, 2·nv) and us
        (T, nv); by default the study's guess (x0 and g(q0) repeated)."""
    def with_weights(self, weights: ArrayLike) -> "Problem":
        """The same problem with other weights, (N_w, N_Φ) or (N_Φ,)."""
    @property
    def robot(self) -> Robot:
        """The problem's robot (a copy)."""
    @property
    def nv(self) -> int:
        """Number of joints."""
    @property
    def horizon(self) -> int:
        """Number of running knots T."""
    @property
    def dt(self) -> float:
        """Time step (s)."""
    @property
    def q0(self) -> FloatArray:
        """Start posture (nv,)."""
    @property
    def frame(self) -> str:
        """The terminal frame."""
    @property
    def axes(self) -> List[str]:
        """The constrained world axes."""
    @property
    def target(self) -> FloatArray:
        """The required coordinates (m), one per axis."""
    @property
    def rest(self) -> bool:
        """Whether v_T = 0 is required."""
    @property
    def feature_names(self) -> List[str]:
        """The features' names, the columns of :attr:`weights`."""
    @property
    def features(self) -> List[Dict[str, Any]]:
        """The features with their parameters, as dicts ``{"type": name, …}``."""
    @property
    def weights(self) -> FloatArray:
        """The weights W, (N_w, N_Φ)."""
    @property
    def bounds(self) -> Dict[str, FloatArray]:
        """``q_lower``, ``q_upper``, ``v_max``, ``tau_max``, each (nv,)."""

class Solution:
    """The result of :meth:`Problem.solve`."""

    @property
    def status(self) -> Literal["converged", "max_iterations", "infeasible", "numerical_failure"]:
        """How the solve ended."""
    @property
    def converged(self) -> bool:
        """``status == "converged"``."""
    @property
    def solver(self) -> str:
        """The solver's name."""
    @property
    def cost(self) -> float:
        """Cost ``Σ_k dt Σ_i W φ_i`` of the returned trajectory."""
    @property
    def iterations(self) -> int:
        """Iterations performed."""
    @property
    def kkt(self) -> Dict[str, float]:
        """∞-norms of the KKT residual: ``stationarity`` (‖∇L‖), ``dynamics`` (gaps),
        ``constraints`` (largest violation)."""
    @property
    def xs(self) -> FloatArray:
        """States (q, v) at knots 0…T, shape (T+1, 2·nv)."""
    @property
    def us(self) -> FloatArray:
        """Joint torques (N·m) at knots 0…T−1, shape (T, nv)."""
    @property
    def terminal_multipliers(self) -> FloatArray:
        """Multipliers of the terminal equalities (position rows, then v_T with ``rest``)."""
    @property
    def time_s(self) -> float:
        """Wall time of the solve (s), measured in Rust around the solver call."""
    def sensitivities(self) -> Dict[str, Any]:
        """The derivatives of the converged solution (implicit function theorem on the KKT
        system with the active bounds held):

        - ``weights``: ``{"dxs": (N_w, N_Φ, T+1, 2·nv), "dus": (N_w, N_Φ, T, nv)}``,
          ``dxs[s, i, k, j] = ∂x_k[j]/∂W[s, i]``;
        - ``target``: ``{"dxs": (m, T+1, 2·nv), "dus": (m, T, nv)}`` per constrained coordinate;
        - ``q0``: ``{"dxs": (nv, T+1, 2·nv), "dus": (nv, T, nv)}`` (the start staying at rest);
        - ``features``, ``weakly_active`` and ``strongly_active`` (the held bounds: variable,
          knot, index, side, multiplier), ``stationarity``, ``time_s``.

        A :class:`MoirlError` when the solve did not converge or the KKT system is degenerate."""

def features() -> Dict[str, Dict[str, Any]]:
    """Every registered cost feature: ``{name: {"unit": ..., "parameters": {...defaults}}}``
    (hand_velocity, energy, geodesic, joint_acceleration, torque_change, joint_velocity,
    torque)."""

def feature_totals(problem: Problem, xs: ArrayLike, us: ArrayLike, per_knot: bool = False) -> FloatArray:
    """The per-window feature totals ``Φ_si = Σ_{k ∈ window s} dt·φ_i(k)`` of a trajectory under
    ``problem``'s features, dt, u_{−1} = g(q0) and N_w: shape (N_w, N_Φ), so that the cost is
    ``(W * Φ).sum()``. ``xs``: (T+1 or T, 2·nv); ``us``: (T, nv). With ``per_knot=True``, φ_i(k)
    per running knot instead, (T, N_Φ), without dt."""

class Dataset:
    """A dataset folder (``manifest.toml`` and trial files: joint or marker CSV, C3D, TRC),
    validated whole on loading (every error names its file, line and field)."""

    @staticmethod
    def load(dir: PathLike, study: Optional[PathLike] = None) -> "Dataset":
        """Loads and validates the dataset; with a ``study`` file naming a URDF model the
        subjects need no anthropometrics."""
    @property
    def dir(self) -> Path:
        """The dataset folder."""
    @property
    def subjects(self) -> List[Dict[str, Any]]:
        """Dicts ``id``, ``arm`` (sex, body_mass, upper_arm, forearm, hand, or None),
        ``target`` (m), ``sources``."""
    @property
    def trials(self) -> List[Dict[str, Any]]:
        """The recordings: dicts ``subject``, ``posture``, ``trial``, ``file``, ``kind``,
        ``target``, ``time`` (N,) s and ``q`` (N, n) rad, ``v`` (N, n) or None (joint files) or
        ``markers`` ``{shoulder, elbow, wrist[, finger]: (N, 3) m}`` (marker files)."""
    def demonstrations(self) -> List[Dict[str, Any]]:
        """Every trial through the manifest's pipeline (IK, filter, onset/offset, resampling):
        dicts ``id``, ``subject``, ``posture``, ``trial``, ``file``, ``dt``, ``q`` and ``v``
        (T_d+1, n), ``target``, ``trial_target``, ``onset``, ``offset``, ``sample_rate_hz``."""
    def __len__(self) -> int:
        """Number of trials."""

class Run:
    """A run folder of :func:`learn` and its results."""

    @staticmethod
    def load(dir: PathLike) -> "Run":
        """Reads a run folder (``run.json``, ``cases/``)."""
    @property
    def dir(self) -> Path:
        """The run folder."""
    @property
    def protocols(self) -> List[str]:
        """The protocols, in order (``oracle`` added when the dataset has a ground truth)."""
    @property
    def solver(self) -> str:
        """The solver of every DOC."""
    @property
    def features(self) -> List[str]:
        """The columns of every schedule."""
    @property
    def schedules(self) -> Dict[str, FloatArray]:
        """The learned weights by fit id (``sdpd/S01/P1``, ``sdpi/S01``, ``sipi``,
        ``baseline/S01``, ``oracle``): (N_w, N_Φ) multiplying the raw dt-summed features; failed
        fits left out."""
    @property
    def rmse(self) -> List[Dict[str, Any]]:
        """One dict per predicted trial (``pandas.DataFrame(run.rmse)``): protocol, fit, subject,
        posture, trial, held_out, rmse_q1_deg, rmse_q2_deg (None: a failed prediction),
        mean_deg."""
    @property
    def fits(self) -> List[Dict[str, Any]]:
        """One dict per fit: id, protocol, error, ocp_solves, time_s, training, covered,
        history (merit, step, accepted, ocp_solves, time_s, n_windows, kind, selection;
        sensitivity_failures when not 0)."""
    @property
    def predictions(self) -> List[Dict[str, Any]]:
        """The converged predictions: fit, subject, posture, trial, q (T_d+1, n) rad."""
    @property
    def failed(self) -> List[str]:
        """``"id: error"`` of each failed fit."""
    @property
    def summary(self) -> str:
        """The summary ``moirl learn`` prints."""

def learn(
    dataset: Union[Dataset, PathLike],
    protocol: Union[str, Sequence[str], None] = None,
    *,
    out: PathLike,
    rest: bool = False,
    algorithm: Optional[Literal["gradient", "moirl", "bilevel"]] = None,
    solver: Optional[Literal["ddp", "sqp"]] = None,
    jobs: Optional[int] = None,
    study: Optional[PathLike] = None,
    windows: Optional[int] = None,
    seed: int = 1,
    baseline: bool = False,
    variant: Optional[Literal["robust", "literal"]] = None,
    smoothness: Optional[float] = None,
    calibration: Optional[Literal["end_posture", "off"]] = None,
    force: bool = False,
    quiet: bool = False,
    verbose: bool = False,
) -> Run:
    """``moirl learn`` as a call: fits the protocols' cases (``protocol``: ``"sipi"`` by default,
    or ``"sdpd,sdpi,sipi,baseline"`` / a list) on the dataset into the run folder ``out``
    (resuming a run found there; ``force`` starts afresh), then writes its tables and figures,
    and returns the :class:`Run`.

    ``algorithm=None`` is the command's default: the study file's, else ``"gradient"``
    (gradient IRL with validated shrinkage toward the fixed-weight fit — the default the project
    settled on; ``"moirl"`` is MO-IRL, ``"bilevel"`` the derivative-free baseline). ``solver``:
    the study file's, else ``"ddp"``. ``rest``: v_T = 0 in every DOC. ``windows``: N_w (default
    ⌊min T_d/2⌋). ``calibration``: ``"end_posture"`` (the default for the human arm: each fit
    scales every subject's arm so that its training demonstrations end on the target) or
    ``"off"``. ``jobs``: worker threads (default one per CPU; results do not depend on it).
    Progress goes to stderr as on the command line (``quiet`` silences it; ``verbose``: a line
    per IRL iteration). Failed fits are results (NaN rows) and raise a ``RuntimeWarning``.

    The GIL is released; Ctrl-C stops the run within a fraction of a second
    (``KeyboardInterrupt``): the fits finished so far stay in ``out`` and the same call
    resumes."""

def simulate(
    out: PathLike,
    *,
    preset: Literal["default", "realistic"] = "default",
    subjects: Optional[int] = None,
    postures: Optional[int] = None,
    trials: Optional[int] = None,
    seed: Optional[int] = None,
    solver: Optional[Literal["ddp", "sqp"]] = None,
    format: Optional[Literal["markers", "joints", "both"]] = None,
    windows: Optional[int] = None,
    energy_epsilon: Optional[float] = None,
    force: bool = False,
    quiet: bool = False,
    jobs: Optional[int] = None,
) -> Dict[str, Any]:
    """``moirl simulate``: a Berret-protocol synthetic dataset with its ground truth in
    ``out/truth/`` (defaults of the preset: 15 subjects, postures P1…P5, 20 trials, seed 1, sqp
    with ddp as fallback, both formats, 10 windows). Written whole or not at all; returns the
    summary the command prints. The GIL is released; it cannot be interrupted midway (Ctrl-C
    takes effect when it returns)."""
