//! Anthropometric planar human arm: a subject's sex, body mass and segment lengths → a 2-DOF
//! shoulder–elbow URDF (and [`Model`]) of the same kind as the reference `arm2dof.urdf`.
//!
//! Segment inertial parameters come from Dumas, Chèze & Verriest (2007), "Adjustments to
//! McConville et al. and Young et al. body segment inertial parameters", J. Biomech.
//! 40:543–553 (values as tabulated in the public kineticstoolkit project,
//! `data/anthropometrics/dumas_2007.csv`); see [`DUMAS_2007_MALE`] and [`DUMAS_2007_FEMALE`].
//!
//! Model (sagittal plane, SI units):
//! - body 1, the upper arm (shoulder→elbow, length `L1`); body 2, the forearm and the hand to the
//!   3rd fingertip merged into one rigid body (elbow→fingertip, length `L2 = forearm + hand`);
//! - both joints rotate about −y (q > 0 is flexion, the hand moves towards +x); at q = 0 the arm
//!   hangs along −z; fingertip `x = L1 sin q1 + L2 sin(q1+q2)`, `z = −L1 cos q1 − L2 cos(q1+q2)`;
//! - per segment `s` of length `L` and body mass `M`: mass `m = (mass %)·M`, CoM on the segment
//!   line at `c = |y %|·L` from the proximal joint (only the longitudinal component of the
//!   tabulated CoM is used), flexion radius of gyration about the CoM `k = (r_zz %)·L`, so the
//!   flexion inertia about the CoM is `I = m k²`, and the long-axis inertia `J = m (r_yy %·L)²`.
//!
//! Only `I` (URDF `iyy`) enters the planar dynamics; `ixx = iyy` and `izz = J` (the long axis is
//! the URDF z axis) are there to keep the inertia tensor physically valid.

use super::model::Model;
use super::urdf::parse_urdf;
use crate::error::UrdfError;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use thiserror::Error;

/// Bibliographic source of the segment table, as written into the generated URDF.
pub const DUMAS_2007_CITATION: &str = "Dumas R, Cheze L, Verriest J-P (2007). Adjustments to \
McConville et al. and Young et al. body segment inertial parameters. J. Biomech. 40:543-553 \
(values as tabulated in kineticstoolkit, data/anthropometrics/dumas_2007.csv)";

/// Plausible body mass range (kg).
pub const BODY_MASS_RANGE: (f64, f64) = (20.0, 250.0);

/// Plausible range of one segment length (m).
pub const SEGMENT_LENGTH_RANGE: (f64, f64) = (0.05, 0.8);

/// The subject's sex, which selects the rows of the Dumas et al. (2007) table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sex {
    /// Male rows of the table.
    Male,
    /// Female rows of the table.
    Female,
}

impl Sex {
    /// The Dumas et al. (2007) arm rows for this sex.
    pub fn dumas_2007(self) -> &'static DumasArmTable {
        match self {
            Sex::Male => &DUMAS_2007_MALE,
            Sex::Female => &DUMAS_2007_FEMALE,
        }
    }
}

impl std::fmt::Display for Sex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Sex::Male => "male",
            Sex::Female => "female",
        })
    }
}

/// One row of the Dumas et al. (2007) segment table.
///
/// Segment frame: origin at the proximal joint, y along the segment (negative = towards the
/// distal end), x anterior, z lateral (medio-lateral, the flexion axis). Percentages scale the
/// subject's body mass (mass) or segment length (CoM, radii of gyration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DumasSegment {
    /// The table's reference segment length (m); documentation only — the subject's own
    /// length scales the percentages.
    pub reference_length: f64,
    /// Segment mass in % of body mass.
    pub mass_percent: f64,
    /// CoM position (x, y, z) in % of segment length, in the segment frame.
    pub com_percent: [f64; 3],
    /// Radii of gyration about the CoM (r_xx, r_yy, r_zz) in % of segment length.
    pub gyration_percent: [f64; 3],
}

impl DumasSegment {
    /// Mass fraction of body mass, `mass % / 100` (dimensionless).
    pub fn mass_fraction(&self) -> f64 {
        self.mass_percent / 100.0
    }

    /// Distance of the CoM from the proximal joint along the segment line, as a fraction of the
    /// segment length: `|y %| / 100` (the x and z offsets are dropped in the planar model).
    pub fn com_fraction(&self) -> f64 {
        self.com_percent[1].abs() / 100.0
    }

    /// Flexion (medio-lateral, r_zz) radius of gyration about the CoM as a fraction of the
    /// segment length, `r_zz % / 100`.
    pub fn flexion_gyration_fraction(&self) -> f64 {
        self.gyration_percent[2] / 100.0
    }

    /// Long-axis (r_yy) radius of gyration about the CoM as a fraction of the segment length,
    /// `r_yy % / 100`.
    pub fn long_axis_gyration_fraction(&self) -> f64 {
        self.gyration_percent[1] / 100.0
    }
}

/// The three arm rows of the Dumas et al. (2007) table for one sex.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DumasArmTable {
    /// Upper arm (shoulder→elbow).
    pub upper_arm: DumasSegment,
    /// Forearm (elbow→wrist).
    pub forearm: DumasSegment,
    /// Hand (wrist→3rd fingertip).
    pub hand: DumasSegment,
}

/// Dumas, Chèze & Verriest (2007), J. Biomech. 40:543–553, male rows: upper arm, forearm, hand
/// (wrist→3rd fingertip). Mass in % of body mass; CoM and radii of gyration in % of segment
/// length (see [`DumasSegment`] for the frame).
pub const DUMAS_2007_MALE: DumasArmTable = DumasArmTable {
    upper_arm: DumasSegment {
        reference_length: 0.271,
        mass_percent: 2.4,
        com_percent: [1.7, -45.2, -2.6],
        gyration_percent: [31.0, 14.0, 32.0],
    },
    forearm: DumasSegment {
        reference_length: 0.253,
        mass_percent: 1.7,
        com_percent: [1.0, -41.7, 1.4],
        gyration_percent: [28.0, 11.0, 27.0],
    },
    hand: DumasSegment {
        reference_length: 0.189,
        mass_percent: 0.6,
        com_percent: [3.5, -35.7, 3.2],
        gyration_percent: [26.0, 16.0, 24.0],
    },
};

/// Dumas, Chèze & Verriest (2007), J. Biomech. 40:543–553, female rows: upper arm, forearm, hand
/// (wrist→3rd fingertip). Mass in % of body mass; CoM and radii of gyration in % of segment
/// length (see [`DumasSegment`] for the frame).
pub const DUMAS_2007_FEMALE: DumasArmTable = DumasArmTable {
    upper_arm: DumasSegment {
        reference_length: 0.243,
        mass_percent: 2.2,
        com_percent: [-7.3, -45.4, -2.8],
        gyration_percent: [33.0, 17.0, 33.0],
    },
    forearm: DumasSegment {
        reference_length: 0.247,
        mass_percent: 1.3,
        com_percent: [2.1, -41.1, 1.9],
        gyration_percent: [26.0, 14.0, 25.0],
    },
    hand: DumasSegment {
        reference_length: 0.167,
        mass_percent: 0.5,
        com_percent: [3.3, -32.7, 2.1],
        gyration_percent: [27.0, 18.0, 25.0],
    },
};

/// A subject's arm: sex, body mass (kg) and segment lengths (m).
///
/// Serialised as `{ sex = "male" | "female", body_mass, upper_arm, forearm, hand }`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmAnthropometrics {
    /// Selects the male or female rows of the table.
    pub sex: Sex,
    /// Body mass (kg), plausible range 20–250.
    pub body_mass: f64,
    /// Upper-arm length, shoulder→elbow joint centres (m), plausible range 0.05–0.8.
    pub upper_arm: f64,
    /// Forearm length, elbow→wrist joint centres (m), plausible range 0.05–0.8.
    pub forearm: f64,
    /// Hand length, wrist→3rd fingertip (m), plausible range 0.05–0.8.
    pub hand: f64,
}

/// An implausible or malformed [`ArmAnthropometrics`] field, or a generated URDF that does not
/// load.
#[derive(Debug, Error)]
pub enum HumanArmError {
    /// A field is not finite, not positive, or out of its plausible range.
    #[error("arm anthropometrics: field '{field}' = {value}: {reason}")]
    Invalid {
        /// The offending field (`body_mass`, `upper_arm`, `forearm` or `hand`).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong.
        reason: String,
    },
    /// The subject has no anthropometrics (a dataset loaded for a URDF model).
    #[error("subject '{subject}' has no anthropometrics (sex, body_mass, segment lengths): the human-arm model cannot be built")]
    Missing {
        /// The subject's id.
        subject: String,
    },
    /// The generated URDF was rejected by the URDF loader (a bug, not a user error).
    #[error("generated human-arm URDF: {0}")]
    Urdf(#[from] UrdfError),
}

impl ArmAnthropometrics {
    /// Checks every field: finite and positive; body mass in 20–250 kg; each segment length in
    /// 0.05–0.8 m. A length that reads as millimetres (or centimetres) once divided by 1000 (or
    /// 100) gets an error saying so.
    pub fn validate(&self) -> Result<(), HumanArmError> {
        check_positive("body_mass", self.body_mass)?;
        let (lo, hi) = BODY_MASS_RANGE;
        if !(lo..=hi).contains(&self.body_mass) {
            let hint = if (lo..=hi).contains(&(self.body_mass / 1000.0)) {
                format!(
                    "; it looks like grams (body mass is in kg: did you mean {} kg?)",
                    self.body_mass / 1000.0
                )
            } else {
                String::new()
            };
            return Err(invalid(
                "body_mass",
                self.body_mass,
                format!("body mass must lie in {lo}–{hi} kg{hint}"),
            ));
        }
        for (field, value) in [
            ("upper_arm", self.upper_arm),
            ("forearm", self.forearm),
            ("hand", self.hand),
        ] {
            check_positive(field, value)?;
            let (lo, hi) = SEGMENT_LENGTH_RANGE;
            if !(lo..=hi).contains(&value) {
                let hint = if value > hi && (lo..=hi).contains(&(value / 1000.0)) {
                    format!(
                        "; it looks like millimetres (lengths are in metres: did you mean {} m?)",
                        value / 1000.0
                    )
                } else if value > hi && (lo..=hi).contains(&(value / 100.0)) {
                    format!(
                        "; it looks like centimetres (lengths are in metres: did you mean {} m?)",
                        value / 100.0
                    )
                } else {
                    String::new()
                };
                return Err(invalid(
                    field,
                    value,
                    format!("segment length must lie in {lo}–{hi} m{hint}"),
                ));
            }
        }
        Ok(())
    }
}

fn invalid(field: &'static str, value: f64, reason: impl Into<String>) -> HumanArmError {
    HumanArmError::Invalid {
        field,
        value,
        reason: reason.into(),
    }
}

fn check_positive(field: &'static str, value: f64) -> Result<(), HumanArmError> {
    if !value.is_finite() {
        Err(invalid(field, value, "must be a finite number"))
    } else if value <= 0.0 {
        Err(invalid(field, value, "must be positive"))
    } else {
        Ok(())
    }
}

/// Inertial parameters of one rigid body of the planar arm, in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentParameters {
    /// Length from the proximal joint to the distal end (m).
    pub length: f64,
    /// Mass `m` (kg).
    pub mass: f64,
    /// Distance `c` of the CoM from the proximal joint along the segment line (m).
    pub com: f64,
    /// Flexion-axis moment of inertia about the CoM, `I` (kg·m²); the URDF `ixx = iyy`.
    pub inertia: f64,
    /// Long-axis moment of inertia about the CoM, `J` (kg·m²); the URDF `izz`.
    pub inertia_long_axis: f64,
}

impl SegmentParameters {
    /// Flexion radius of gyration about the CoM, `k = √(I/m)` (m).
    pub fn radius_of_gyration(&self) -> f64 {
        (self.inertia / self.mass).sqrt()
    }

    /// Flexion moment of inertia about the proximal joint, `I + m c²` (kg·m²).
    pub fn inertia_about_joint(&self) -> f64 {
        self.inertia + self.mass * self.com * self.com
    }
}

/// The two rigid bodies of the planar arm, derived from [`ArmAnthropometrics`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HumanArmParameters {
    /// The validated input.
    pub anthropometrics: ArmAnthropometrics,
    /// Body 1: the upper arm, `L1 = upper_arm`.
    pub upper_arm: SegmentParameters,
    /// Body 2: forearm and hand merged, `L2 = forearm + hand`.
    pub forearm_hand: SegmentParameters,
}

impl HumanArmParameters {
    /// Total arm mass `m1 + m2` (kg).
    pub fn total_mass(&self) -> f64 {
        self.upper_arm.mass + self.forearm_hand.mass
    }
}

/// Validates `a` and computes the per-body parameters from the Dumas et al. (2007) rows of
/// `a.sex` (body mass `M`, lengths `L_u, L_f, L_h` in m):
///
/// - upper arm: `m1 = p_u M`, `c1 = |y_u| L_u`, `I1 = m1 (r_zz,u L_u)²`, `J1 = m1 (r_yy,u L_u)²`;
/// - forearm `m_f = p_f M`, `c_f = |y_f| L_f`; hand `m_h = p_h M`, `c_h = L_f + |y_h| L_h` (both
///   from the elbow);
/// - merged forearm+hand: `L2 = L_f + L_h`, `m2 = m_f + m_h`, `c2 = (m_f c_f + m_h c_h)/m2`,
///   `I2 = m_f((r_zz,f L_f)² + (c_f − c2)²) + m_h((r_zz,h L_h)² + (c_h − c2)²)` (parallel-axis
///   theorem to the merged CoM), `J2 = m_f (r_yy,f L_f)² + m_h (r_yy,h L_h)²` (both CoMs lie on
///   the long axis).
///
/// Masses in kg, distances in m, inertias in kg·m². Since `r_yy ≤ r_zz` in every row, `J ≤ I`,
/// so `(I, I, J)` satisfies the triangle inequality.
pub fn human_arm_parameters(a: &ArmAnthropometrics) -> Result<HumanArmParameters, HumanArmError> {
    a.validate()?;
    let table = a.sex.dumas_2007();
    let m = a.body_mass;

    let u = &table.upper_arm;
    let m1 = u.mass_fraction() * m;
    let upper_arm = SegmentParameters {
        length: a.upper_arm,
        mass: m1,
        com: u.com_fraction() * a.upper_arm,
        inertia: m1 * (u.flexion_gyration_fraction() * a.upper_arm).powi(2),
        inertia_long_axis: m1 * (u.long_axis_gyration_fraction() * a.upper_arm).powi(2),
    };

    let (f, h) = (&table.forearm, &table.hand);
    let (mf, mh) = (f.mass_fraction() * m, h.mass_fraction() * m);
    let cf = f.com_fraction() * a.forearm;
    let ch = a.forearm + h.com_fraction() * a.hand;
    let kf = f.flexion_gyration_fraction() * a.forearm;
    let kh = h.flexion_gyration_fraction() * a.hand;
    let m2 = mf + mh;
    let c2 = (mf * cf + mh * ch) / m2;
    let forearm_hand = SegmentParameters {
        length: a.forearm + a.hand,
        mass: m2,
        com: c2,
        inertia: mf * (kf * kf + (cf - c2).powi(2)) + mh * (kh * kh + (ch - c2).powi(2)),
        inertia_long_axis: mf * (f.long_axis_gyration_fraction() * a.forearm).powi(2)
            + mh * (h.long_axis_gyration_fraction() * a.hand).powi(2),
    };

    Ok(HumanArmParameters {
        anthropometrics: *a,
        upper_arm,
        forearm_hand,
    })
}

/// The planar 2-DOF arm of `a` as URDF text, in the layout of the reference `arm2dof.urdf`.
///
/// Links `shoulder_base` (root), `upper_arm`, `forearm`, `wrist`, `hand`; revolute joints
/// `shoulder` (shoulder_base→upper_arm, at the origin) and `elbow` (upper_arm→forearm, at
/// z = −L1), both about (0, −1, 0), limits shoulder −1.57…3.14 rad, elbow 0…2.6 rad, 10 rad/s,
/// 80 N·m; fixed frames `wrist` at z = −forearm and `hand` (fingertip) at z = −(forearm + hand)
/// on the forearm link. Each body's inertial origin is at z = −c (its CoM), with
/// `ixx = iyy = I`, `izz = J` about the CoM (see [`human_arm_parameters`]). A comment block at
/// the top states the subject, the derived parameters and the source. Numbers are written with
/// round-trip precision.
pub fn human_arm_urdf(a: &ArmAnthropometrics) -> Result<String, HumanArmError> {
    let p = human_arm_parameters(a)?;
    Ok(human_arm_urdf_of_parameters(
        &p,
        "Segment parameters (mass = % body mass, CoM = |y%| length, k = r_zz% length):",
    ))
}

/// The planar 2-DOF arm of the per-body parameters `p` as URDF text, in the layout of
/// [`human_arm_urdf`] (which calls it with `p = human_arm_parameters(a)`): use it for an arm
/// whose masses or inertias differ from the Dumas et al. (2007) values, e.g. the "true" arm of
/// a simulated subject. The lengths are `p.anthropometrics`' (the wrist frame at
/// `z = −forearm`), the bodies' `length` fields give `L1` and `L2`; `note` replaces the line
/// that introduces the segment parameters in the header comment (it must not contain `-->`).
/// SI units throughout.
pub fn human_arm_urdf_of_parameters(p: &HumanArmParameters, note: &str) -> String {
    let a = &p.anthropometrics;
    let (u, fh) = (&p.upper_arm, &p.forearm_hand);
    let mut s = String::new();
    // `write!` into a String cannot fail.
    let _ = write!(
        s,
        r#"<?xml version="1.0"?>
<!--
  Planar 2-DOF human arm (sagittal plane), generated by moirl::dynamics::human_arm.
  Subject: {sex}, body mass {mass} kg; upper arm {l1} m (shoulder->elbow),
           forearm {lf} m (elbow->wrist), hand {lh} m (wrist->3rd fingertip).
  Source: {source}.
  Frame convention (base = shoulder):
    - both joints rotate about -y, so q > 0 is flexion (hand moves towards +x);
    - at q = 0 the arm hangs straight down along -z;
    - gravity is pinocchio's default (0, 0, -9.81): it acts inside the plane x-z.
  Hand (fingertip) position:
    x = L1 sin(q1) + L2 sin(q1 + q2)
    z = -L1 cos(q1) - L2 cos(q1 + q2)
  {note}
    upper arm   : L1 = {l1:.4} m, m1 = {m1:.4} kg, CoM at {c1:.4} m,
                  I1 = m1 k1^2 = {i1:.6} kg m^2 (about CoM, flexion axis)
    forearm+hand: L2 = {l2:.4} m (elbow->fingertip), m2 = {m2:.4} kg, CoM at {c2:.4} m,
                  I2 = {i2:.6} kg m^2 (about the merged CoM, parallel-axis theorem)
    wrist marker at {lf:.4} m from the elbow (frame "wrist"); end effector "hand" at the fingertip.
  Only the inertia about the joint axis (iyy) matters for the planar dynamics; ixx = iyy and
  izz (long axis, m (r_yy% length)^2) are only there to keep the inertia physically valid.
-->
<robot name="human_arm">
  <link name="shoulder_base"/>

  <joint name="shoulder" type="revolute">
    <parent link="shoulder_base"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.57" upper="3.14" velocity="10.0" effort="80.0"/>
  </joint>

  <link name="upper_arm">
    <inertial>
      <origin xyz="0 0 {nc1}" rpy="0 0 0"/>
      <mass value="{m1}"/>
      <inertia ixx="{i1}" ixy="0" ixz="0" iyy="{i1}" iyz="0" izz="{j1}"/>
    </inertial>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0 0 {nl1}" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="2.6" velocity="10.0" effort="80.0"/>
  </joint>

  <link name="forearm">
    <inertial>
      <origin xyz="0 0 {nc2}" rpy="0 0 0"/>
      <mass value="{m2}"/>
      <inertia ixx="{i2}" ixy="0" ixz="0" iyy="{i2}" iyz="0" izz="{j2}"/>
    </inertial>
  </link>

  <joint name="wrist_fixed" type="fixed">
    <parent link="forearm"/>
    <child link="wrist"/>
    <origin xyz="0 0 {nlf}" rpy="0 0 0"/>
  </joint>
  <link name="wrist"/>

  <joint name="hand_fixed" type="fixed">
    <parent link="forearm"/>
    <child link="hand"/>
    <origin xyz="0 0 {nl2}" rpy="0 0 0"/>
  </joint>
  <link name="hand"/>
</robot>
"#,
        sex = a.sex,
        mass = a.body_mass,
        l1 = a.upper_arm,
        lf = a.forearm,
        lh = a.hand,
        source = DUMAS_2007_CITATION,
        l2 = fh.length,
        m1 = u.mass,
        c1 = u.com,
        i1 = u.inertia,
        j1 = u.inertia_long_axis,
        m2 = fh.mass,
        c2 = fh.com,
        i2 = fh.inertia,
        j2 = fh.inertia_long_axis,
        nc1 = -u.com,
        nl1 = -u.length,
        nc2 = -fh.com,
        nlf = -a.forearm,
        nl2 = -fh.length,
    );
    s
}

/// The planar 2-DOF arm of `a` as a [`Model`]: [`human_arm_urdf`] parsed by
/// [`parse_urdf`](crate::dynamics::parse_urdf). Joints `[shoulder, elbow]` (rad); frames
/// `shoulder_base`, `upper_arm`, `forearm`, `wrist`, `hand`; gravity (0, 0, −9.81) m/s².
pub fn human_arm_model(a: &ArmAnthropometrics) -> Result<Model, HumanArmError> {
    let urdf = human_arm_urdf(a)?;
    let label = format!(
        "<human_arm {}, {} kg, {}/{}/{} m>",
        a.sex, a.body_mass, a.upper_arm, a.forearm, a.hand
    );
    Ok(parse_urdf(&urdf, &label)?)
}
