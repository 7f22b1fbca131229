//! What makes a simulated dataset as hard as real data: the presets of `moirl simulate`
//! ([`Preset`]), the mismatch between the arm that makes a subject's reaches and the one the
//! manifest's anthropometrics give ([`ModelMismatch`], [`TrueArm`]), and the smooth
//! natural-cubic-spline drift of a joint-angle sensor ([`natural_cubic_spline`]).

use super::{config_error, default_profile, DriftModel, SimulationConfig, TRUTH_DIR};
use crate::data::error::DataError;
use crate::dynamics::human_arm::{
    human_arm_parameters, human_arm_urdf_of_parameters, ArmAnthropometrics, HumanArmParameters,
};
use serde::{Deserialize, Serialize};

/// Largest relative σ of a [`ModelMismatch`] factor: with the ±`truncation` σ draws of the
/// subjects (≤ 3 by default) every factor `1 + σ z` stays ≥ 0.25.
pub const MAX_MISMATCH_SIGMA: f64 = 0.25;

/// A named starting configuration of `moirl simulate` (`--preset`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// [`SimulationConfig::default`]: the learner's own model (no mismatch, ε = 0.01), a
    /// 10-window profile with per-subject and per-trial factors, sinusoidal drift, 0.2 s rests.
    /// Kept as it was so that `moirl demo` and the tests built on it do not change.
    #[default]
    Default,
    /// [`SimulationConfig::realistic`]: as hard as data made by another optimal-control stack
    /// (the conditions of `shared/devset`): model mismatch, ε = 1e-4, an 8-window profile with
    /// per-trial factors only, spline drift, 0.3 s rests with quieter noise.
    Realistic,
}

impl Preset {
    /// Every preset's name, as `--preset` takes it.
    pub const NAMES: [&'static str; 2] = ["default", "realistic"];

    /// The preset of `name` (`default` or `realistic`); the error lists the known names.
    pub fn from_name(name: &str) -> Result<Self, DataError> {
        match name {
            "default" => Ok(Preset::Default),
            "realistic" => Ok(Preset::Realistic),
            _ => Err(config_error(
                "preset",
                format!(
                    "unknown preset '{name}' (known: {})",
                    Preset::NAMES.join(", ")
                ),
            )),
        }
    }

    /// The preset's configuration.
    pub fn config(self) -> SimulationConfig {
        match self {
            Preset::Default => SimulationConfig::default(),
            Preset::Realistic => SimulationConfig::realistic(),
        }
    }
}

impl SimulationConfig {
    /// The `realistic` preset: [`SimulationConfig::default`] with
    /// - `mismatch` lengths σ = 0.03, masses σ = 0.06, radii of gyration σ = 0.05 (the true arm
    ///   of every subject differs from the manifest's; the devset's arms differ by ×1.03/×0.97 in
    ///   length, ×1.08/×0.94 in mass, and in their radii);
    /// - `energy_epsilon` = 1e-4 (the learner's default is 1e-2);
    /// - `n_windows` = 8 (profile [`default_profile`]`(8)`), `subject_weight_sigma` = 0 and
    ///   `trial_weight_sigma` = 0.15: every trial's weights are `W_0[s, i] · exp(0.15 z_si)`, so
    ///   `truth/profile.json` is the oracle schedule of every subject;
    /// - `rest_before` = `rest_after` = 0.3 s;
    /// - joint noise: white 0.3° during the movement and 0.05° during the rests, plus a natural
    ///   cubic spline through `N(0, 1°)` knots every ≈ 0.2 s per joint ([`DriftModel::Spline`]):
    ///   the drift moves at up to ≈ 0.1 rad/s, so the pipeline's onset and offset fall where the
    ///   recorded speed crosses its threshold, not at the true ends of the reach;
    /// - `marker_drift`: the same drift moves the markers (the arm at `q + δ(t)`, plus the
    ///   1 mm white marker noise), so the marker recordings are as hard as the joint ones.
    pub fn realistic() -> Self {
        let mut c = SimulationConfig {
            n_windows: 8,
            subject_weight_sigma: 0.0,
            trial_weight_sigma: 0.15,
            energy_epsilon: 1e-4,
            rest_before: 0.3,
            rest_after: 0.3,
            mismatch: ModelMismatch {
                length_sigma: 0.03,
                mass_sigma: 0.06,
                gyration_sigma: 0.05,
            },
            ..SimulationConfig::default()
        };
        c.noise.drift = DriftModel::Spline;
        c.noise.joint_drift_deg = 1.0;
        c.noise.drift_knot_spacing_s = 0.2;
        c.noise.rest_white_deg = Some(0.05);
        c.noise.marker_drift = true;
        debug_assert_eq!(c.profile_schedule(), default_profile(8));
        c
    }
}

/// How the arm that makes a subject's reaches (the "true" arm) differs from the one the
/// manifest's anthropometrics give (through Dumas et al. 2007). Every factor is `f = 1 + σ z`
/// with `z ~ N(0, 1)` truncated at ± [`AnthropometricDistribution::truncation`]
/// (super::AnthropometricDistribution) σ, drawn per subject from its own seeded stream:
/// - the three segment lengths (upper arm, forearm, hand): `L'_s = f_s L_s`;
/// - the two bodies' masses (upper arm, forearm + hand), from Dumas on the true lengths and the
///   manifest's body mass: `m'_b = f_b m_b`;
/// - their radii of gyration about the CoM: `k'_b = g_b k_b`, so `I'_b = m'_b k'_b²` (the
///   long-axis `J` is scaled alike, which keeps `J ≤ I`); the CoM positions stay Dumas'.
///
/// All σ = 0 (the default) means no mismatch: the manifest's arm makes the reaches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelMismatch {
    /// Relative σ of each segment length. Default 0 (realistic preset 0.03).
    pub length_sigma: f64,
    /// Relative σ of each body's mass. Default 0 (realistic preset 0.06).
    pub mass_sigma: f64,
    /// Relative σ of each body's radius of gyration (inertia `∝ k²`). Default 0 (realistic
    /// preset 0.05).
    pub gyration_sigma: f64,
}

impl ModelMismatch {
    /// Whether any σ is positive (then every subject has a [`TrueArm`] and its URDF).
    pub fn is_active(&self) -> bool {
        self.length_sigma > 0.0 || self.mass_sigma > 0.0 || self.gyration_sigma > 0.0
    }

    /// Every σ finite in `[0, MAX_MISMATCH_SIGMA]`; errors name the field (`mismatch.…`).
    pub fn validate(&self) -> Result<(), DataError> {
        for (field, v) in [
            ("mismatch.length_sigma", self.length_sigma),
            ("mismatch.mass_sigma", self.mass_sigma),
            ("mismatch.gyration_sigma", self.gyration_sigma),
        ] {
            if !(v.is_finite() && (0.0..=MAX_MISMATCH_SIGMA).contains(&v)) {
                return Err(config_error(
                    field,
                    format!("{v} must be a relative σ in [0, {MAX_MISMATCH_SIGMA}]"),
                ));
            }
        }
        Ok(())
    }

    /// Draws the factors from `z`, a source of standard normal draws already truncated
    /// (lengths, then masses, then radii of gyration; 7 draws whatever the σs).
    pub fn draw(&self, mut z: impl FnMut() -> f64) -> MismatchFactors {
        let mut f = |sigma: f64| 1.0 + sigma * z();
        let lengths = [
            f(self.length_sigma),
            f(self.length_sigma),
            f(self.length_sigma),
        ];
        let masses = [f(self.mass_sigma), f(self.mass_sigma)];
        let gyration = [f(self.gyration_sigma), f(self.gyration_sigma)];
        MismatchFactors {
            lengths,
            masses,
            gyration,
        }
    }
}

/// The multiplicative factors of one subject's true arm over the manifest's (see
/// [`ModelMismatch`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MismatchFactors {
    /// `[upper arm, forearm, hand]` length factors.
    pub lengths: [f64; 3],
    /// `[upper arm, forearm + hand]` mass factors.
    pub masses: [f64; 2],
    /// `[upper arm, forearm + hand]` radius-of-gyration factors.
    pub gyration: [f64; 2],
}

/// The arm that made a subject's reaches (`truth/index.json`, `subjects[].true_arm`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrueArm {
    /// The factors over the manifest's arm.
    pub factors: MismatchFactors,
    /// True segment lengths `[upper arm, forearm, hand]` (m).
    pub lengths: [f64; 3],
    /// True body masses `[upper arm, forearm + hand]` (kg).
    pub masses: [f64; 2],
    /// True CoM distances from the proximal joint `[upper arm, forearm + hand]` (m).
    pub com: [f64; 2],
    /// True flexion inertias about the CoM `[I1, I2]` (kg·m²).
    pub inertias: [f64; 2],
    /// Its URDF, relative to the dataset folder (`truth/robots/<subject>.urdf`).
    pub urdf: String,
}

impl TrueArm {
    /// The true arm of `manifest` under `factors` for subject `id`: its record and its
    /// per-body parameters (see [`ModelMismatch`]).
    pub fn build(
        id: &str,
        manifest: &ArmAnthropometrics,
        factors: MismatchFactors,
    ) -> Result<(TrueArm, HumanArmParameters), DataError> {
        let lengths = [
            manifest.upper_arm * factors.lengths[0],
            manifest.forearm * factors.lengths[1],
            manifest.hand * factors.lengths[2],
        ];
        let arm = ArmAnthropometrics {
            upper_arm: lengths[0],
            forearm: lengths[1],
            hand: lengths[2],
            ..*manifest
        };
        let mut p = human_arm_parameters(&arm)
            .map_err(|e| config_error("mismatch", format!("subject {id}: {e}")))?;
        for (b, body) in [&mut p.upper_arm, &mut p.forearm_hand]
            .into_iter()
            .enumerate()
        {
            let scale = factors.masses[b] * factors.gyration[b].powi(2);
            body.mass *= factors.masses[b];
            body.inertia *= scale;
            body.inertia_long_axis *= scale;
        }
        let truth = TrueArm {
            factors,
            lengths,
            masses: [p.upper_arm.mass, p.forearm_hand.mass],
            com: [p.upper_arm.com, p.forearm_hand.com],
            inertias: [p.upper_arm.inertia, p.forearm_hand.inertia],
            urdf: format!("{TRUTH_DIR}/robots/{id}.urdf"),
        };
        Ok((truth, p))
    }

    /// The URDF text of the true arm `p` of subject `id`.
    pub fn urdf_text(id: &str, p: &HumanArmParameters) -> String {
        human_arm_urdf_of_parameters(
            p,
            &format!(
                "Subject {id}, TRUE arm of moirl simulate (model mismatch): lengths, masses and \
                 radii of gyration are the manifest's Dumas values times the factors of \
                 truth/index.json. Segment parameters:"
            ),
        )
    }
}

/// The natural cubic spline through the knots `(t_j, y_j)` (`t` strictly increasing, at least
/// two knots; second derivative 0 at both ends), evaluated at every `x` (clamped to the knot
/// range). Solved by the tridiagonal (Thomas) algorithm for the knots' second derivatives.
pub fn natural_cubic_spline(t: &[f64], y: &[f64], x: &[f64]) -> Vec<f64> {
    let n = t.len();
    assert!(n >= 2 && y.len() == n, "a spline needs ≥ 2 knots");
    let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    // Second derivatives m_0 = m_{n−1} = 0; interior rows
    // h_{j−1} m_{j−1} + 2 (h_{j−1} + h_j) m_j + h_j m_{j+1} = 6 (Δ_j − Δ_{j−1}).
    let mut m = vec![0.0; n];
    if n > 2 {
        let k = n - 2;
        let mut diag = vec![0.0; k];
        let mut rhs = vec![0.0; k];
        for i in 0..k {
            let j = i + 1;
            diag[i] = 2.0 * (h[j - 1] + h[j]);
            rhs[i] = 6.0 * ((y[j + 1] - y[j]) / h[j] - (y[j] - y[j - 1]) / h[j - 1]);
        }
        for i in 1..k {
            let w = h[i] / diag[i - 1];
            diag[i] -= w * h[i];
            rhs[i] -= w * rhs[i - 1];
        }
        m[k] = rhs[k - 1] / diag[k - 1];
        for i in (0..k - 1).rev() {
            m[i + 1] = (rhs[i] - h[i + 1] * m[i + 2]) / diag[i];
        }
    }
    x.iter()
        .map(|&xi| {
            let xi = xi.clamp(t[0], t[n - 1]);
            let j = match t.partition_point(|&tj| tj <= xi) {
                0 => 0,
                p => (p - 1).min(n - 2),
            };
            let (a, b) = (t[j + 1] - xi, xi - t[j]);
            let hj = h[j];
            (m[j] * a.powi(3) + m[j + 1] * b.powi(3)) / (6.0 * hj)
                + (y[j] / hj - m[j] * hj / 6.0) * a
                + (y[j + 1] / hj - m[j + 1] * hj / 6.0) * b
        })
        .collect()
}
