//! The compensate side's prepared chain: the rig of an [`ErrorModel`] evaluated at
//! commanded joints, with its Jacobian, for the linearisation and the Newton baseline.
//!
//! Its surface is two methods ([`Chain::attitude`], [`Chain::attitude_jacobian`]) over
//! the commanded joints, so that the prepared term chain underneath can change without
//! touching the callers.

use super::error_model::{scale_joints, ErrorModel};
use crate::model::{Attitude, JointAngles};
use crate::terms::PreparedTerms;
use nalgebra::{Matrix3, Vector3};

/// The rig a compensation corrects, evaluated at commanded joints: the paper's model at
/// c·(1 + k) with the joints' scale errors k or, with the instrument's mounting, the
/// term library's prepared measured chain.
pub(crate) struct Chain {
    rig: ErrorModel,
    mounted: Option<PreparedTerms>,
}

impl Chain {
    /// The chain of `rig`, prepared once.
    pub(crate) fn new(rig: &ErrorModel) -> Self {
        Self {
            rig: *rig,
            mounted: (rig.mount != [0.0; 2]).then(|| PreparedTerms::new(&rig.term_values())),
        }
    }

    /// The attitude at the command `c`.
    pub(crate) fn attitude(&self, c: &JointAngles) -> Attitude {
        match &self.mounted {
            None => self
                .rig
                .model
                .attitude(&self.rig.params, &scale_joints(c, &self.rig.joint_scale)),
            Some(p) => p.attitude(c),
        }
    }

    /// The attitude and ∂(γ, α, β)/∂(commanded ψ, θ, φ) at the command `c`.
    pub(crate) fn attitude_jacobian(&self, c: &JointAngles) -> (Attitude, Matrix3<f64>) {
        let k = self.rig.joint_scale;
        let d = Matrix3::from_diagonal(&Vector3::new(1.0 + k[0], 1.0 + k[1], 1.0 + k[2]));
        match &self.mounted {
            None => {
                let (att, jac) = self
                    .rig
                    .model
                    .attitude_jacobian(&self.rig.params, &scale_joints(c, &k));
                // The chain rule through c·(1 + k).
                (att, jac.joints * d)
            }
            Some(p) => {
                let (att, j) = p.attitude_jacobian(c);
                // Columns of the joint zero errors are ∂/∂(actual joint); actual = c + Δ + k·c.
                (att, j.fixed_columns::<3>(2).into_owned() * d)
            }
        }
    }
}
