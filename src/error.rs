//! Error types, one enum per concern. Every message names the file, element and field at fault.
//! Non-convergence of a solver is a status, never one of these errors.

use thiserror::Error;

/// An invalid rigid-body model or an invalid input to a rigid-body algorithm.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// A joint, link or frame has an invalid field.
    #[error("'{element}': field '{field}': {reason}")]
    Invalid {
        /// The joint, link or frame name.
        element: String,
        /// The offending field (URDF element/attribute path).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A frame name that the model does not have.
    #[error("unknown frame '{name}' (known frames: {known})")]
    UnknownFrame {
        /// The requested name.
        name: String,
        /// Comma-separated known frame names.
        known: String,
    },
    /// A vector of the wrong length.
    #[error("'{what}' has {got} entries, expected {expected}")]
    Dimension {
        /// What the vector is (e.g. `q`).
        what: String,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A NaN or infinite entry.
    #[error("'{what}'[{index}] is not finite")]
    NonFinite {
        /// What the vector is.
        what: String,
        /// Index of the first bad entry.
        index: usize,
    },
}

impl ModelError {
    /// Shorthand for [`ModelError::Invalid`].
    pub fn invalid(element: &str, field: &str, reason: impl Into<String>) -> Self {
        ModelError::Invalid {
            element: element.to_string(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}

/// A URDF file that cannot be turned into a [`crate::dynamics::Model`].
#[derive(Debug, Error)]
pub enum UrdfError {
    /// The file cannot be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The URDF file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The XML is not a URDF document urdf-rs can parse.
    #[error("{file}: malformed URDF: {message}")]
    Parse {
        /// The URDF file.
        file: String,
        /// The parser's message.
        message: String,
    },
    /// A structural or physical error in a named joint or link.
    #[error("{file}: {kind} '{name}': {field}: {reason}")]
    Invalid {
        /// The URDF file.
        file: String,
        /// `joint`, `link` or `robot`.
        kind: &'static str,
        /// The joint or link name.
        name: String,
        /// The offending element/attribute.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

/// A failure while evaluating the dynamics at one point (a solver turns it into a status).
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum DynamicsError {
    /// M(q) is not positive definite (a chain of massless bodies).
    #[error("the mass matrix is singular at this configuration")]
    SingularMassMatrix,
    /// The next state contains a NaN or an infinity.
    #[error("the next state is not finite")]
    NonFinite,
    /// An argument of the wrong length.
    #[error("'{what}' has {got} entries, expected {expected}")]
    Dimension {
        /// Which argument (`x`, `u`, `x_next`, `fx`, `fu`).
        what: &'static str,
        /// Expected length (entries of a vector, rows·cols of a matrix).
        expected: usize,
        /// Actual length.
        got: usize,
    },
}

/// An invalid cost configuration: unknown feature type, bad parameter, bad weight schedule.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CostError {
    /// A configuration file that cannot be parsed, or a feature entry that cannot be read.
    #[error("{file}: {message}")]
    Parse {
        /// The file (or `<string>`).
        file: String,
        /// Where and what: e.g. `features[2]: unknown variant …, expected one of …`.
        message: String,
    },
    /// A feature parameter with an invalid value.
    #[error("feature '{feature}': parameter '{field}': {reason}")]
    Parameter {
        /// The feature's type name.
        feature: String,
        /// The parameter.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A trajectory whose features cannot be evaluated (wrong length, NaN, singular dynamics).
    #[error("trajectory: '{field}': {reason}")]
    Trajectory {
        /// The offending entry, e.g. `xs[12]`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A weight schedule that does not fit the features or is not non-negative.
    #[error("weights: '{field}': {reason}")]
    Schedule {
        /// The offending field, e.g. `windows[1][3]`.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

/// An optimal-control problem file or value that cannot be used.
#[derive(Debug, Error)]
pub enum ProblemError {
    /// The file cannot be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The problem file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML is malformed or has unknown/missing keys.
    #[error("{file}: {message}")]
    Parse {
        /// The problem file.
        file: String,
        /// The parser's message.
        message: String,
    },
    /// A field with an invalid value (NaN, wrong dimension, wrong unit, out of range).
    #[error("{file}: '{field}': {reason}")]
    Field {
        /// The problem file (or `<problem>` when built in code).
        file: String,
        /// The offending key, e.g. `bounds.v_max`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The robot model cannot be loaded.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    /// The features or weights are invalid (the problem file named once, also when the cost
    /// error names it already).
    #[error("{}", with_file(file, source))]
    Cost {
        /// The problem file.
        file: String,
        /// The cost error.
        source: CostError,
    },
}

/// `file: error`, unless the error's message starts with `file:` already.
fn with_file(file: &str, e: &CostError) -> String {
    let m = e.to_string();
    if m.starts_with(&format!("{file}:")) {
        m
    } else {
        format!("{file}: {m}")
    }
}

/// A fit that cannot start or cannot go on.
#[derive(Debug, Error)]
pub enum IrlError {
    /// Demonstrations and problems do not match (counts, dimensions, horizons).
    #[error("demonstration '{demo}': {reason}")]
    Demonstration {
        /// The demonstration's id.
        demo: String,
        /// What is wrong.
        reason: String,
    },
    /// A demonstration's features cannot be evaluated.
    #[error("demonstration '{demo}': {source}")]
    Features {
        /// The demonstration's id.
        demo: String,
        /// The cost error.
        source: CostError,
    },
    /// No prediction of the initial weights could be made (every solve failed).
    #[error("the initial prediction failed for demonstration '{demo}': solver status {status}")]
    InitialPrediction {
        /// The demonstration's id.
        demo: String,
        /// The solver status.
        status: String,
    },
    /// A setting of the algorithm out of its range (a hand-edited settings or run file).
    #[error("{algorithm} settings: {field}: {reason}")]
    Settings {
        /// The algorithm's name.
        algorithm: String,
        /// The setting (`shrinkage[1]`, `validation_fraction`, …).
        field: String,
        /// What is wrong.
        reason: String,
    },
}

/// A run folder (`run.json`, `recordings.json`, `cases/`) that cannot be read, written, resumed
/// or merged.
#[derive(Debug, Error)]
pub enum ResultsError {
    /// A file that cannot be read or written.
    #[error("{file}: {reason}")]
    Io {
        /// The file.
        file: String,
        /// What went wrong.
        reason: String,
    },
    /// A file whose content is not what moirl writes.
    #[error("{file}: not a moirl results file: {reason}")]
    Format {
        /// The file.
        file: String,
        /// What is wrong.
        reason: String,
    },
    /// A folder that holds another run than the requested one.
    #[error("{file}: field '{field}' differs from {other}{detail}: this folder holds another run (use another output folder, or --force to discard it)")]
    Mismatch {
        /// The run file.
        file: String,
        /// The first field that differs.
        field: String,
        /// What it was compared with.
        other: String,
        /// The first differing value, both ways (` (settings.seed: 3 here, 4 there)`), or empty.
        detail: String,
    },
    /// Folders given to `moirl merge` that hold different runs (not the shards of one run).
    #[error("{file}: field '{field}' differs from {other}{detail}: these folders hold different runs, which cannot be merged (merge the shards of one run: same dataset, solver, protocols and settings)")]
    NotOneRun {
        /// The run file.
        file: String,
        /// The first field that differs.
        field: String,
        /// The run file it was compared with.
        other: String,
        /// The first differing value, both ways, or empty.
        detail: String,
    },
    /// Cases of the plan without a result.
    #[error("{dir}: {} of {total} cases have no result yet: {}", .missing.len(), .missing.join(", "))]
    Incomplete {
        /// The folder(s).
        dir: String,
        /// Planned cases.
        total: usize,
        /// The missing case ids.
        missing: Vec<String>,
    },
}

/// Why the sensitivities of a solution cannot be computed (no numbers are given then).
#[derive(Debug, Error)]
pub enum SensitivityError {
    /// The solve did not converge: its trajectory is not a KKT point.
    #[error("the solution did not converge (status {status}): no sensitivities")]
    NotConverged {
        /// The solver status.
        status: String,
    },
    /// Arguments of the wrong size, or a parameter the problem does not have.
    #[error("sensitivities: {reason}")]
    Dimension {
        /// What is wrong.
        reason: String,
    },
    /// The trajectory violates the dynamics or the terminal equalities.
    #[error("the solution is not feasible (dynamics gap {dynamics:.1e}, terminal violation {terminal:.1e}): no sensitivities")]
    Infeasible {
        /// Largest dynamics gap.
        dynamics: f64,
        /// Largest terminal violation.
        terminal: f64,
    },
    /// No multipliers make the trajectory stationary.
    #[error("the solution is not a KKT point (relative stationarity residual {residual:.1e}): no sensitivities")]
    NotStationary {
        /// Relative residual of the least-squares multipliers.
        residual: f64,
    },
    /// A bound the solution sits on pushes the wrong way: not a minimum with that active set.
    #[error("the {bound} has a multiplier of the wrong sign ({multiplier:.3e}): not a KKT point, no sensitivities")]
    WrongSignBound {
        /// Which bound.
        bound: String,
        /// Its multiplier.
        multiplier: f64,
    },
    /// The linear system of the implicit function theorem is singular.
    #[error("the {what} is singular (column {column}, relative pivot {relative_pivot:.1e}): no sensitivities")]
    SingularKkt {
        /// Which matrix.
        what: String,
        /// Column of the vanishing pivot.
        column: usize,
        /// Its size relative to the largest entry.
        relative_pivot: f64,
    },
    /// A knot could not be evaluated.
    #[error(transparent)]
    Dynamics(#[from] DynamicsError),
}
