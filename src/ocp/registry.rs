//! Solvers by name, for command lines and configuration files.

use super::ddp::{DdpSettings, DdpSolver};
use super::sqp::{SqpSettings, SqpSolver};
use super::OcpSolver;
use serde::{Deserialize, Serialize};

/// Names accepted by [`solver_by_name`].
pub const SOLVER_NAMES: [&str; 2] = ["ddp", "sqp"];

/// The solver called `name` (`ddp` or `sqp`) with default settings; the error lists the names.
pub fn solver_by_name(name: &str) -> Result<Box<dyn OcpSolver>, String> {
    match name {
        "ddp" => Ok(Box::new(DdpSolver::default())),
        "sqp" => Ok(Box::new(SqpSolver::default())),
        other => Err(format!(
            "unknown solver '{other}' (known: {})",
            SOLVER_NAMES.join(", ")
        )),
    }
}

/// A solver and its settings, as a study file's `[solver]` table gives them (`name = "ddp"`
/// and any [`DdpSettings`] field, or `name = "sqp"` and any [`SqpSettings`] field) and as a
/// run records them (JSON `{"name": "ddp", "max_iterations": 200, …}`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "snake_case")]
pub enum SolverChoice {
    /// Constrained DDP.
    Ddp(DdpSettings),
    /// SQP with Clarabel QPs.
    Sqp(SqpSettings),
}

impl SolverChoice {
    /// The solver called `name` with its default settings; the error lists the names.
    pub fn named(name: &str) -> Result<Self, String> {
        match name {
            "ddp" => Ok(Self::Ddp(DdpSettings::default())),
            "sqp" => Ok(Self::Sqp(SqpSettings::default())),
            other => Err(format!(
                "unknown solver '{other}' (known: {})",
                SOLVER_NAMES.join(", ")
            )),
        }
    }

    /// `ddp` or `sqp`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Ddp(_) => "ddp",
            Self::Sqp(_) => "sqp",
        }
    }

    /// True when the settings are the solver's defaults.
    pub fn is_default(&self) -> bool {
        match self {
            Self::Ddp(s) => *s == DdpSettings::default(),
            Self::Sqp(s) => *s == SqpSettings::default(),
        }
    }

    /// Checks the settings ([`DdpSettings::validate`], [`SqpSettings::validate`]): `(field,
    /// reason)` on failure.
    pub fn validate(&self) -> Result<(), (String, String)> {
        match self {
            Self::Ddp(s) => s.validate(),
            Self::Sqp(s) => s.validate(),
        }
    }

    /// The solver with these settings.
    pub fn solver(&self) -> Box<dyn OcpSolver> {
        match self {
            Self::Ddp(s) => Box::new(DdpSolver::new(s.clone())),
            Self::Sqp(s) => Box::new(SqpSolver::new(s.clone())),
        }
    }

    /// Reads a `[solver]` table: `name`, then every other key as a field of that solver's
    /// settings (the rest at their defaults), each checked on its own so that the error names
    /// it, then all together ([`SolverChoice::validate`]). The error is `(key, reason)`.
    pub fn from_table(table: &toml::Table) -> Result<Self, (String, String)> {
        let name = match table.get("name") {
            Some(toml::Value::String(n)) => n.clone(),
            Some(other) => {
                return Err((
                    "name".into(),
                    format!("{other} is not a solver name (ddp, sqp)"),
                ))
            }
            None => return Err(("name".into(), "missing: ddp or sqp".into())),
        };
        let base = Self::named(&name).map_err(|r| ("name".to_string(), r))?;
        let settings: toml::Table = table
            .iter()
            .filter(|(k, _)| k.as_str() != "name")
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        fn read<T: serde::de::DeserializeOwned>(t: toml::Table) -> Result<T, String> {
            toml::Value::Table(t)
                .try_into()
                .map_err(|e: toml::de::Error| e.message().trim().to_string())
        }
        for (k, v) in &settings {
            let one: toml::Table = [(k.clone(), v.clone())].into_iter().collect();
            let checked = match base {
                Self::Ddp(_) => read::<DdpSettings>(one).map(|_| ()),
                Self::Sqp(_) => read::<SqpSettings>(one).map(|_| ()),
            };
            checked.map_err(|r| (k.clone(), format!("{r} (a setting of the {name} solver)")))?;
        }
        let choice = match base {
            Self::Ddp(_) => Self::Ddp(read(settings).map_err(|r| ("name".to_string(), r))?),
            Self::Sqp(_) => Self::Sqp(read(settings).map_err(|r| ("name".to_string(), r))?),
        };
        choice.validate()?;
        Ok(choice)
    }
}
