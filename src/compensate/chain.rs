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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compensate::attitude_error;
    use crate::model::{ModelKind, RigParams};

    /// The chain's attitude is the error model's (through the prepared chain with a
    /// mount), and its Jacobian matches central finite differences of that attitude.
    #[test]
    fn the_mounted_chain_and_its_jacobian_match_the_error_model() {
        let params = RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0);
        let rig = ErrorModel::new(params, ModelKind::Exact)
            .with_joint_scale([3e-3, -4e-3, 5e-3])
            .with_mount([2e-4, -1e-4]);
        let chain = Chain::new(&rig);
        let ideal = JointAngles::default();
        let c = JointAngles::new(0.07, 0.12, 0.15);
        let ideal_att = ModelKind::Exact.attitude(&RigParams::ideal(), &ideal);
        let err = |c: &JointAngles| chain.attitude(c).minus(&ideal_att);
        let want = attitude_error(&rig, &c, &ideal);
        assert!((0..3).all(|a| (err(&c)[a] - want[a]).abs() < 1e-15));
        let (_, jac) = chain.attitude_jacobian(&c);
        let h = 1e-6;
        for j in 0..3 {
            let (mut p, mut m) = ([c.psi, c.theta, c.phi], [c.psi, c.theta, c.phi]);
            p[j] += h;
            m[j] -= h;
            let ep = err(&JointAngles::new(p[0], p[1], p[2]));
            let em = err(&JointAngles::new(m[0], m[1], m[2]));
            for a in 0..3 {
                let fd = (ep[a] - em[a]) / (2.0 * h);
                assert!(
                    (jac[(a, j)] - fd).abs() < 1e-7,
                    "d{a}/d{j}: {} vs {fd}",
                    jac[(a, j)]
                );
            }
        }
    }
}
