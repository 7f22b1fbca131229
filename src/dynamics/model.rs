//! The rigid-body model of a fixed-base kinematic tree (Crocoddyl/Pinocchio's "model" half of the
//! model/data split): immutable after construction, shared between threads.
//!
//! Layout (as Featherstone's algorithms want): one movable joint per body, stored parents-first in
//! depth-first order, so the subtree of joint `j` is the contiguous range `j..subtree_end[j]`.
//! Joint `j` moves body `j`; the body frame *is* the joint frame (URDF convention: a child link's
//! frame is its joint's frame). Every coordinate is one scalar: `nq = nv = number of movable joints`
//! (a continuous joint is a revolute joint without position limits).
//!
//! Conventions: SI units, angles in rad, gravity in world coordinates (default (0, 0, −9.81) m/s²).
//! The world frame is the root link's frame.

use super::spatial::{SpatialInertia, Transform};
use crate::error::ModelError;
use nalgebra::Vector3;

/// The kind of a movable joint and its unit axis in the joint (= child body) frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointKind {
    /// Rotation by `q` (rad) about `axis`, right-hand rule. Position limits may be infinite
    /// (a URDF `continuous` joint).
    Revolute {
        /// Unit rotation axis in the joint frame.
        axis: Vector3<f64>,
    },
    /// Translation by `q` (m) along `axis`.
    Prismatic {
        /// Unit translation axis in the joint frame.
        axis: Vector3<f64>,
    },
}

impl JointKind {
    /// The unit axis of the joint in its own frame.
    pub fn axis(&self) -> &Vector3<f64> {
        match self {
            JointKind::Revolute { axis } | JointKind::Prismatic { axis } => axis,
        }
    }
}

/// Position, velocity and effort limits of one coordinate (infinite when unbounded).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower position limit (rad or m); `-∞` when unbounded.
    pub lower: f64,
    /// Upper position limit (rad or m); `+∞` when unbounded.
    pub upper: f64,
    /// Speed limit |v| ≤ velocity (rad/s or m/s); `+∞` when unbounded.
    pub velocity: f64,
    /// Effort limit |τ| ≤ effort (N·m or N); `+∞` when unbounded.
    pub effort: f64,
}

impl JointLimits {
    /// No limits at all.
    pub fn unbounded() -> Self {
        Self {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            velocity: f64::INFINITY,
            effort: f64::INFINITY,
        }
    }
}

/// One movable joint and the body it moves.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// The URDF joint name.
    pub name: String,
    /// Revolute or prismatic, with its axis.
    pub kind: JointKind,
    /// The parent body (`None`: the fixed base / world).
    pub parent: Option<usize>,
    /// Pose of the joint frame in the parent body frame at `q = 0` (`λM_j(0)`).
    pub placement: Transform<f64>,
    /// Inertia of the moved body in the joint frame, fixed children merged in.
    pub inertia: SpatialInertia<f64>,
    /// Limits of the joint's coordinate.
    pub limits: JointLimits,
}

/// A named frame rigidly attached to a body (every URDF link is one).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Name (the URDF link name).
    pub name: String,
    /// The body it is attached to (`None`: the fixed base).
    pub parent: Option<usize>,
    /// Pose of the frame in its body's frame.
    pub placement: Transform<f64>,
}

/// A validated fixed-base kinematic tree with its inertias, limits and frames.
#[derive(Clone, Debug)]
pub struct Model {
    /// The robot's name.
    pub name: String,
    /// Movable joints, parents first in depth-first order.
    pub joints: Vec<Joint>,
    /// Named frames (one per URDF link).
    pub frames: Vec<Frame>,
    /// Gravity in world coordinates (m/s²).
    pub gravity: Vector3<f64>,
    /// `subtree_end[j]`: the subtree of joint `j` is the index range `j..subtree_end[j]`.
    pub subtree_end: Vec<usize>,
    /// Non-fatal remarks made while building the model (e.g. 0/0 limits read as unbounded).
    pub warnings: Vec<String>,
}

impl Model {
    /// Builds a model from joints listed parents-first in depth-first order; checks the ordering,
    /// the axes (unit length), the inertias (mass ≥ 0, PSD, triangle inequality) and finiteness.
    pub fn new(
        name: impl Into<String>,
        joints: Vec<Joint>,
        frames: Vec<Frame>,
        gravity: Vector3<f64>,
    ) -> Result<Self, ModelError> {
        for (j, joint) in joints.iter().enumerate() {
            if let Some(p) = joint.parent {
                if p >= j {
                    return Err(ModelError::invalid(
                        &joint.name,
                        "parent",
                        format!("parent index {p} does not precede joint index {j}"),
                    ));
                }
            }
            let axis = joint.kind.axis();
            if !axis.iter().all(|x| x.is_finite()) || (axis.norm() - 1.0).abs() > 1e-9 {
                return Err(ModelError::invalid(
                    &joint.name,
                    "axis",
                    "axis must be a unit vector",
                ));
            }
            check_transform(&joint.name, "origin", &joint.placement)?;
            check_inertia(&joint.name, &joint.inertia)?;
        }
        for frame in &frames {
            if frame.parent.is_some_and(|p| p >= joints.len()) {
                return Err(ModelError::invalid(&frame.name, "parent", "no such body"));
            }
            check_transform(&frame.name, "origin", &frame.placement)?;
        }
        if !gravity.iter().all(|g| g.is_finite()) {
            return Err(ModelError::invalid(
                &name.into(),
                "gravity",
                "gravity must be finite",
            ));
        }
        let n = joints.len();
        let mut subtree_end: Vec<usize> = (1..=n).collect();
        for j in (0..n).rev() {
            if let Some(p) = joints[j].parent {
                subtree_end[p] = subtree_end[p].max(subtree_end[j]);
            }
        }
        // Depth-first order means every subtree is contiguous: everything in j..subtree_end[j]
        // must descend from j.
        for j in 0..n {
            for k in j + 1..subtree_end[j] {
                let mut ancestor = joints[k].parent;
                while let Some(a) = ancestor.filter(|&a| a > j) {
                    ancestor = joints[a].parent;
                }
                if ancestor != Some(j) {
                    return Err(ModelError::invalid(
                        &joints[k].name,
                        "parent",
                        "joints are not in depth-first order",
                    ));
                }
            }
        }
        Ok(Self {
            name: name.into(),
            joints,
            frames,
            gravity,
            subtree_end,
            warnings: Vec::new(),
        })
    }

    /// The same body with every length multiplied by `k` about the root joint and the masses
    /// kept: the placements of the non-root joints and of the frames attached to bodies ×k, the
    /// centres of mass ×k, the rotational inertias about them ×k² (the inertia of a segment of
    /// fixed mass and radius-of-gyration ratio, as Dumas et al. 2007 build it, scales with its
    /// length squared). The root joints keep their placement in the world, so for revolute
    /// joints every body-fixed point `p(q)` becomes `s + k (p(q) − s)` with `s` the root joint's
    /// origin. Errors for `k` not finite and > 0 and for a prismatic joint (its coordinate is a
    /// length the scaling would not reach). A [`super::Data`] holds its model's joint
    /// placements: make one for the scaled model.
    pub fn scaled(&self, k: f64) -> Result<Model, ModelError> {
        if !(k.is_finite() && k > 0.0) {
            return Err(ModelError::invalid(
                &self.name,
                "scale",
                format!("{k} is not a finite length factor > 0"),
            ));
        }
        if let Some(j) = self
            .joints
            .iter()
            .find(|j| matches!(j.kind, JointKind::Prismatic { .. }))
        {
            return Err(ModelError::invalid(
                &j.name,
                "type",
                "a prismatic joint: the model cannot be scaled uniformly",
            ));
        }
        let mut scaled = self.clone();
        for joint in &mut scaled.joints {
            if joint.parent.is_some() {
                joint.placement.translation *= k;
            }
            joint.inertia.com *= k;
            joint.inertia.inertia_com *= k * k;
        }
        for frame in &mut scaled.frames {
            if frame.parent.is_some() {
                frame.placement.translation *= k;
            }
        }
        Ok(scaled)
    }

    /// Number of configuration coordinates (= number of movable joints).
    pub fn nq(&self) -> usize {
        self.joints.len()
    }

    /// Number of velocity coordinates (= `nq`).
    pub fn nv(&self) -> usize {
        self.joints.len()
    }

    /// Joint names in coordinate order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Index of the named frame, or an error listing the known frames.
    pub fn frame_id(&self, name: &str) -> Result<usize, ModelError> {
        self.frames
            .iter()
            .position(|f| f.name == name)
            .ok_or_else(|| ModelError::UnknownFrame {
                name: name.to_string(),
                known: self
                    .frames
                    .iter()
                    .map(|f| f.name.clone())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Lower position limits (−∞ where unbounded).
    pub fn lower_position_limit(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.limits.lower).collect()
    }

    /// Upper position limits (+∞ where unbounded).
    pub fn upper_position_limit(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.limits.upper).collect()
    }

    /// Velocity limits (+∞ where unbounded).
    pub fn velocity_limit(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.limits.velocity).collect()
    }

    /// Effort limits (+∞ where unbounded).
    pub fn effort_limit(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.limits.effort).collect()
    }

    /// True when joint `k` is `j` or one of its ancestors (`k ⪯ j`).
    #[inline]
    pub fn is_ancestor_or_self(&self, k: usize, j: usize) -> bool {
        k <= j && j < self.subtree_end[k]
    }

    /// Checks that a vector has `nv` entries, all finite; `what` names it in the error.
    pub fn check_vector(&self, what: &str, x: &[f64]) -> Result<(), ModelError> {
        if x.len() != self.nv() {
            return Err(ModelError::Dimension {
                what: what.to_string(),
                expected: self.nv(),
                got: x.len(),
            });
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite {
                what: what.to_string(),
                index: i,
            });
        }
        Ok(())
    }
}

fn check_transform(name: &str, field: &str, t: &Transform<f64>) -> Result<(), ModelError> {
    if t.rotation
        .iter()
        .chain(t.translation.iter())
        .all(|x| x.is_finite())
    {
        Ok(())
    } else {
        Err(ModelError::invalid(
            name,
            field,
            "contains a NaN or infinite value",
        ))
    }
}

/// Checks mass ≥ 0 and that the rotational inertia is symmetric PSD and satisfies the triangle
/// inequality of principal moments (I₁ + I₂ ≥ I₃ for every permutation), up to a relative 1e-9.
pub fn check_inertia(name: &str, inertia: &SpatialInertia<f64>) -> Result<(), ModelError> {
    let all_finite = inertia.mass.is_finite()
        && inertia.com.iter().all(|x| x.is_finite())
        && inertia.inertia_com.iter().all(|x| x.is_finite());
    if !all_finite {
        return Err(ModelError::invalid(
            name,
            "inertial",
            "contains a NaN or infinite value",
        ));
    }
    if inertia.mass < 0.0 {
        return Err(ModelError::invalid(
            name,
            "inertial/mass",
            format!("mass {} kg is negative", inertia.mass),
        ));
    }
    let i = &inertia.inertia_com;
    let scale = i.abs().max().max(1e-300);
    if (i - i.transpose()).abs().max() > 1e-9 * scale {
        return Err(ModelError::invalid(
            name,
            "inertial/inertia",
            "inertia is not symmetric",
        ));
    }
    let eig = i.symmetric_eigenvalues();
    let tol = 1e-9 * scale;
    if eig.iter().any(|&e| e < -tol) {
        return Err(ModelError::invalid(
            name,
            "inertial/inertia",
            format!(
                "inertia is not positive semi-definite (principal moments {:.6e}, {:.6e}, {:.6e})",
                eig[0], eig[1], eig[2]
            ),
        ));
    }
    for k in 0..3 {
        if eig[(k + 1) % 3] + eig[(k + 2) % 3] < eig[k] - tol {
            return Err(ModelError::invalid(
                name,
                "inertial/inertia",
                format!(
                    "principal moments {:.6e}, {:.6e}, {:.6e} violate the triangle inequality",
                    eig[0], eig[1], eig[2]
                ),
            ));
        }
    }
    Ok(())
}
