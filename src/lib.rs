//! # moirl — inverse optimal control and inverse reinforcement learning of human and robot motion
//!
//! Layers, with arrows pointing one way: [`irl`] → [`ocp`] → [`cost`] → [`dynamics`].
//! - [`dynamics`]: URDF-loaded rigid-body models, their algorithms with exact derivatives, and the
//!   discrete dynamics `x⁺ = f(x, u)` ([`Dynamics`]).
//! - [`cost`]: per-knot cost features ([`Feature`], typetag plugins) and time-windowed weights.
//! - [`ocp`]: the direct optimal control problem and its solvers ([`OcpSolver`]).
//! - [`irl`]: learning cost weights from demonstrations ([`IrlAlgorithm`]).
//! - [`cli`]: the `moirl` command itself, callable from a user's own binary
//!   ([`cli::main`]) so that features and other plugins linked into it work in every command.

// Index loops mirror the maths (sums over joints and knots) and stay as they are.
#![allow(clippy::needless_range_loop)]

// The command-line tool (`cli`) names the library `moirl::…`, as a user's binary would.
extern crate self as moirl;

pub mod cli;
pub mod cost;
pub mod data;
pub mod dynamics;
pub mod error;
pub mod intent;
pub mod irl;
pub mod ocp;
pub mod output;
pub mod plot;
pub mod report;
pub mod study;

pub use cost::Feature;
pub use dynamics::Dynamics;
pub use irl::IrlAlgorithm;
pub use ocp::OcpSolver;
