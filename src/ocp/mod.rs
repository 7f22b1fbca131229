//! The direct optimal control problem (DOC) and its solvers.
//!
//! Problem: minimise `Σ_{k<T} dt · Σ_i W[window(k), i] φ_i(x_k, u_k, u_{k−1})` over
//! `x_0…x_T`, `u_0…u_{T−1}` subject to `x_{k+1} = f(x_k, u_k)`, `x_0` given, terminal
//! equalities `h(x_T) = 0` and bounds on q, v (every knot) and u (running knots).
//! A solver returns its status instead of failing: non-convergence is a status, not an error.

mod curvature;
pub mod ddp;
mod evaluation;
mod problem;
mod profile;
mod registry;
pub mod sensitivity;
pub mod sqp;

pub use evaluation::{KnotDerivatives, Multipliers, ProblemWorkspace};
pub use problem::{
    axis_index, axis_name, parse_axes, Bounds, OcpProblem, TargetValue, TerminalConstraint,
    MAX_HORIZON,
};
pub use profile::SolveProfile;
pub use registry::{solver_by_name, SolverChoice, SOLVER_NAMES};

use nalgebra::DVector;

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveStatus {
    /// The KKT residual is below the tolerance.
    Converged,
    /// The iteration limit was reached first.
    MaxIterations,
    /// The constraints cannot be met (e.g. a target out of reach).
    Infeasible,
    /// A NaN, a singular system or a failed line search.
    NumericalFailure,
}

/// ∞-norms of the first-order optimality conditions.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KktResidual {
    /// ‖∇_{x,u} L‖∞ of the Lagrangian.
    pub stationarity: f64,
    /// ‖x_{k+1} − f(x_k, u_k)‖∞ over all knots.
    pub dynamics: f64,
    /// Largest violation of an equality or bound.
    pub constraints: f64,
}

/// States and controls of one trajectory: `xs` has T + 1 states, `us` has T controls.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// States x_0 … x_T.
    pub xs: Vec<DVector<f64>>,
    /// Controls u_0 … u_{T−1}.
    pub us: Vec<DVector<f64>>,
}

/// The result of a solve: status, iterations, cost `Σ_k dt Σ_i W φ_i`, KKT residual, the
/// trajectory and the multipliers of the terminal equalities.
#[derive(Clone, Debug)]
pub struct OcpSolution {
    /// How the solve ended.
    pub status: SolveStatus,
    /// Iterations performed.
    pub iterations: usize,
    /// Cost of the returned trajectory.
    pub cost: f64,
    /// First-order optimality residuals at the returned point.
    pub kkt: KktResidual,
    /// The returned trajectory.
    pub trajectory: Trajectory,
    /// Multipliers of the terminal equality constraints.
    pub terminal_multipliers: Vec<f64>,
}

/// One iteration as reported to an observer.
#[derive(Clone, Copy, Debug)]
pub struct IterationReport {
    /// Iteration number (from 1).
    pub iteration: usize,
    /// Cost at the new iterate.
    pub cost: f64,
    /// KKT residual at the new iterate.
    pub kkt: KktResidual,
    /// Accepted step length.
    pub step: f64,
}

/// A solver of [`OcpProblem`]s, e.g. constrained DDP or SQP. Object-safe, so IRL algorithms hold
/// a `Box<dyn OcpSolver>` and solvers are interchangeable.
pub trait OcpSolver: Send + Sync {
    /// Short name (`ddp`, `sqp`).
    fn name(&self) -> &str;
    /// Solves `problem`, starting from `warm_start` if given (else the problem's default
    /// initial guess); `observer` is called after every iteration.
    fn solve(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&Trajectory>,
        observer: &mut dyn FnMut(&IterationReport),
    ) -> OcpSolution;

    /// This solver with its stationarity tolerance raised to at least `tolerance` (its own
    /// measure: DDP's `‖∇_{x,u}L‖∞ / s_d`, SQP's `‖∇L‖∞ / max(1, ‖∇J‖∞)`), every other
    /// setting as it is; None when the solver has no such setting (the default), and the
    /// caller then uses it unchanged. An algorithm that solves many problems whose solutions
    /// only need to be as exact as its own tests (e.g. gradient IRL's predictions within a
    /// fit, [`crate::irl::GradientIrlSettings::prediction_tolerance`]) asks for this copy.
    fn with_stationarity_tolerance_at_least(
        &self,
        tolerance: f64,
    ) -> Option<Box<dyn OcpSolver + '_>> {
        let _ = tolerance;
        None
    }

    /// This solver with its iteration limit lowered to at most `iterations` (and at least 1),
    /// every other
    /// setting as it is; None when the solver has no such setting (the default; SQP keeps it:
    /// capped, its IRL trials fitted worse). For an
    /// algorithm's tries whose failure it handles, e.g. gradient IRL's trial predictions
    /// ([`crate::irl::GradientIrlSettings::trial_iterations`]): a solve still wandering after
    /// that many iterations rejects the try.
    fn with_max_iterations_at_most(&self, iterations: usize) -> Option<Box<dyn OcpSolver + '_>> {
        let _ = iterations;
        None
    }
}

/// For unit tests: the 2-DOF reference arm (`tests/data/robots/arm2dof.urdf`) with the seven
/// reaching features, dt = 0.01 s, `horizon` knots from q0 = (0.4, 1.6) rad to the hand at
/// x = 0.6375 m at rest, two windows of fixed weights, and `integrator`.
#[cfg(test)]
pub(crate) fn arm_test_problem(integrator: &str, horizon: usize) -> OcpProblem {
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/robots/arm2dof.urdf"
    );
    let features: String = crate::cost::FeatureSet::reaching_study()
        .names()
        .iter()
        .map(|f| format!("[[features]]\ntype = \"{f}\"\n"))
        .collect();
    let text = format!(
        "robot = \"{urdf}\"\ndt = 0.01\nhorizon = {horizon}\nq0 = [0.4, 1.6]\nintegrator = \"{integrator}\"\n\
         [target]\nvalue = 0.6375\nrest = true\n{features}[weights]\n\
         windows = [[0.35, 0.03, 0.42, 0.075, 0.003, 0.22, 0.0045], [0.1, 0.2, 0.3, 0.4, 0.01, 0.1, 0.01]]\n"
    );
    OcpProblem::from_toml_str(&text, "unit test", std::path::Path::new(".")).unwrap()
}
