//! The rig a compensation corrects ([`ErrorModel`]: the paper's five, the model they
//! are evaluated with, the joints' scale errors and the instrument's mounting) and its
//! attitude error against the ideal rig.

use super::settings::CompensationSettings;
use super::table::CompensationTable;
use super::CompensateError;
use crate::model::{Attitude, JointAngles, ModelKind, RigParams};
use crate::terms::{PreparedChain, Term, TermValues};

pub use crate::rig::{MAX_JOINT_SCALE, MAX_MOUNT};

/// The calibrated rig whose error a table corrects: the paper's five `params` evaluated
/// with `model`, the joints' scale errors `joint_scale` [k_ψ, k_θ, k_φ] (plain ratios:
/// the actual joint is c + Δ + k·c) and the instrument's mounting `mount`
/// [mount_x, mount_y] (rad; a rig error under `reference = "instrument"`, zero otherwise).
///
/// With a zero mount the rig is `model` evaluated at c·(1 + k); with a mount it is the
/// term library's exact measured chain M · (the rig's chain), M = Rx(mount_x)·Ry(mount_y),
/// without the target's mounting, whatever `model`.
///
/// ```
/// use dockcal::compensate::ErrorModel;
/// use dockcal::model::{ModelKind, RigParams};
/// let rig = ErrorModel::new(RigParams::ideal(), ModelKind::Exact).with_joint_scale([0.0, 2e-4, 0.0]);
/// assert_eq!((rig.joint_scale[1], rig.mount), (2e-4, [0.0; 2]));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorModel {
    /// The paper's five (rad).
    pub params: RigParams,
    /// The model the five are evaluated with (without a mount).
    pub model: ModelKind,
    /// The joints' scale errors [k_ψ, k_θ, k_φ] (plain ratios).
    pub joint_scale: [f64; 3],
    /// The instrument's mounting [mount_x, mount_y] (rad).
    pub mount: [f64; 2],
}

impl ErrorModel {
    /// The rig of the paper's five `params` under `model`, without scale errors or mount.
    ///
    /// ```
    /// use dockcal::compensate::ErrorModel;
    /// use dockcal::model::{ModelKind, RigParams};
    /// let rig = ErrorModel::new(RigParams::ideal(), ModelKind::Closed);
    /// assert_eq!((rig.joint_scale, rig.mount), ([0.0; 3], [0.0; 2]));
    /// ```
    pub fn new(params: RigParams, model: ModelKind) -> Self {
        Self {
            params,
            model,
            joint_scale: [0.0; 3],
            mount: [0.0; 2],
        }
    }

    /// The rig a compensation with the settings `s` corrects: the paper's five `params`
    /// under `model`, with the settings' joint scale errors and mount.
    ///
    /// ```
    /// use dockcal::compensate::{CompensationSettings, ErrorModel};
    /// use dockcal::model::{ModelKind, RigParams};
    /// let s = CompensationSettings { mount: [1e-4, 0.0], ..Default::default() };
    /// let rig = ErrorModel::from_settings(&RigParams::ideal(), ModelKind::Exact, &s);
    /// assert_eq!(rig.mount, [1e-4, 0.0]);
    /// ```
    pub fn from_settings(params: &RigParams, model: ModelKind, s: &CompensationSettings) -> Self {
        Self::new(*params, model)
            .with_joint_scale(s.joint_scale)
            .with_mount(s.mount)
    }

    /// The same rig with the joints' scale errors `k` (plain ratios).
    ///
    /// ```
    /// use dockcal::compensate::ErrorModel;
    /// use dockcal::model::{ModelKind, RigParams};
    /// let rig = ErrorModel::new(RigParams::ideal(), ModelKind::Exact).with_joint_scale([1e-4; 3]);
    /// assert_eq!(rig.joint_scale, [1e-4; 3]);
    /// ```
    pub fn with_joint_scale(self, k: [f64; 3]) -> Self {
        Self {
            joint_scale: k,
            ..self
        }
    }

    /// The same rig seen through the instrument's mounting `mount` (rad).
    ///
    /// ```
    /// use dockcal::compensate::ErrorModel;
    /// use dockcal::model::{ModelKind, RigParams};
    /// let rig = ErrorModel::new(RigParams::ideal(), ModelKind::Exact).with_mount([1e-4, 0.0]);
    /// assert_eq!(rig.mount, [1e-4, 0.0]);
    /// ```
    pub fn with_mount(self, mount: [f64; 2]) -> Self {
        Self { mount, ..self }
    }

    /// The term values of the rig: the paper's five, the joints' scale errors and the
    /// instrument's mounting (no target mounting).
    ///
    /// ```
    /// use dockcal::compensate::ErrorModel;
    /// use dockcal::model::{ModelKind, RigParams};
    /// use dockcal::terms::Term;
    /// let rig = ErrorModel::new(RigParams::ideal(), ModelKind::Exact).with_mount([1e-4, 2e-4]);
    /// assert_eq!(rig.term_values().get(Term::MountY), 2e-4);
    /// ```
    pub fn term_values(&self) -> TermValues {
        let mut v = TermValues::from_rig(&self.params);
        v.set(Term::MountX, self.mount[0]);
        v.set(Term::MountY, self.mount[1]);
        for (t, x) in [Term::ScalePsi, Term::ScaleTheta, Term::ScalePhi]
            .into_iter()
            .zip(&self.joint_scale)
        {
            v.set(t, *x);
        }
        v
    }

    /// The rig's chain at commanded joints, prepared once: [`ErrorModel::model`] at
    /// c·(1 + k) without a mount, the exact measured chain with one.
    pub(crate) fn chain(&self) -> PreparedChain {
        PreparedChain::new(self.model, &self.term_values())
    }

    /// Refuses a rig a compensation cannot use ([`crate::rig::check_plausible`], the rule
    /// `calibrate` applies too): parameters not finite or beyond
    /// ±[`crate::rig::MAX_PARAM_ARCSEC`], scale errors not finite or beyond
    /// [`MAX_JOINT_SCALE`], mount terms not finite or beyond [`MAX_MOUNT`].
    ///
    /// ```
    /// use dockcal::compensate::{CompensateError, ErrorModel};
    /// use dockcal::model::{ModelKind, RigParams};
    /// use dockcal::rig::Implausible;
    /// let rig = ErrorModel::new(RigParams::ideal(), ModelKind::Exact);
    /// assert!(rig.check().is_ok());
    /// assert!(matches!(rig.with_mount([0.1, 0.0]).check(), Err(CompensateError::Unusable(Implausible::Mount { .. }))));
    /// ```
    pub fn check(&self) -> Result<(), CompensateError> {
        crate::rig::check_plausible(&self.params, &self.joint_scale, &self.mount)
            .map_err(CompensateError::Unusable)
    }
}

/// The error of the rig `rig` commanded at `cmd` against the ideal rig at `desired`,
/// [γ, α, β] (rad).
///
/// ```
/// use dockcal::compensate::{attitude_error, ErrorModel};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::terms::{measured_attitude, TermValues};
/// let d = JointAngles::from_deg(3.0, 4.0, 5.0);
/// // A pure ψ bias is undone by commanding ψ − bias.
/// let p = RigParams::from_arcsec(0.0, 0.0, 10.0, 0.0, 0.0);
/// let c = JointAngles::new(d.psi - p.bias_psi, d.theta, d.phi);
/// let rig = ErrorModel::new(p, ModelKind::Exact);
/// assert!(attitude_error(&rig, &c, &d).iter().all(|e| e.abs() < 1e-15));
/// // With scale errors the rig is the paper's commanded at c·(1 + k), as the term library's chain.
/// let rig = ErrorModel::new(RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0), ModelKind::Exact)
///     .with_joint_scale([0.0, 200e-6, 0.0]);
/// let ideal = measured_attitude(&TermValues::default(), &d);
/// let want = measured_attitude(&rig.term_values(), &c).minus(&ideal);
/// let got = attitude_error(&rig, &c, &d);
/// assert!((0..3).all(|a| (got[a] - want[a]).abs() < 1e-14));
/// // Rx(mount_x) on the left of Rz(φ)·…: at small angles roll gets mount_x·cos φ.
/// let rig = ErrorModel::new(RigParams::ideal(), ModelKind::Exact).with_mount([1e-4, 0.0]);
/// let e = attitude_error(&rig, &d, &d);
/// assert!((e[1] - 1e-4 * 5f64.to_radians().cos()).abs() < 1e-7, "{e:?}");
/// ```
pub fn attitude_error(rig: &ErrorModel, cmd: &JointAngles, desired: &JointAngles) -> [f64; 3] {
    let ideal = ModelKind::Exact.attitude(&RigParams::ideal(), desired);
    rig_attitude(rig, cmd).minus(&ideal)
}

/// The attitude of the rig `rig` commanded at `cmd` (its joint scale errors and mount
/// applied): [`attitude_error`] before the ideal attitude is subtracted.
pub(crate) fn rig_attitude(rig: &ErrorModel, cmd: &JointAngles) -> Attitude {
    if rig.mount == [0.0; 2] {
        return rig
            .model
            .attitude(&rig.params, &scale_joints(cmd, &rig.joint_scale));
    }
    crate::terms::measured_attitude(&rig.term_values(), cmd)
}

/// The predicted error [γ, α, β] (rad) of the rig `rig` at each node of `table`,
/// commanded through the table: a (ψ, θ) table's nodes at φ = `phi`, a 3-D table's
/// at their own φ.
///
/// ```
/// use dockcal::compensate::{predicted_node_errors, CompensationTable, ErrorModel};
/// use dockcal::model::{ModelKind, RigParams};
/// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
/// // A 10″ ψ bias undone by a −10″ ψ offset everywhere.
/// let p = RigParams::from_arcsec(0.0, 0.0, 10.0, 0.0, 0.0);
/// let t = CompensationTable::new(g.clone(), vec![[-p.bias_psi, 0.0, 0.0]; 4]).unwrap();
/// let e = predicted_node_errors(&t, &ErrorModel::new(p, ModelKind::Exact), 0.0);
/// assert!(e.iter().flatten().all(|x| x.abs() < 1e-15));
/// // A 100 ppm ψ scale error at ψ = 0.1 rad is about 10 µrad of yaw there (÷ cos θ).
/// let ideal = ErrorModel::new(RigParams::ideal(), ModelKind::Exact);
/// let e = predicted_node_errors(&CompensationTable::zero(g.clone()), &ideal.with_joint_scale([1e-4, 0.0, 0.0]), 0.0);
/// assert!(e[0].iter().all(|x| x.abs() < 1e-15));
/// assert!((e[3][0] - 1e-5 / 0.1f64.cos()).abs() < 1e-7, "{:?}", e[3]);
/// // Roll mount_x·cos φ: at the φ = 0 node 1e-4, at the φ = 0.1 node 1e-4·cos 0.1 (to first order).
/// let t = CompensationTable::new_3d(g, vec![0.0, 0.1], vec![[0.0; 3]; 8]).unwrap();
/// let e = predicted_node_errors(&t, &ideal.with_mount([1e-4, 0.0]), 0.0);
/// assert_eq!(e.len(), 8);
/// assert!((e[0][1] - 1e-4).abs() < 1e-8 && (e[1][1] - 1e-4 * 0.1f64.cos()).abs() < 1e-7, "{e:?}");
/// ```
pub fn predicted_node_errors(
    table: &CompensationTable,
    rig: &ErrorModel,
    phi: f64,
) -> Vec<[f64; 3]> {
    table
        .nodes()
        .into_iter()
        .map(|(p, t, f)| {
            let d = JointAngles::new(p, t, f.unwrap_or(phi));
            attitude_error(rig, &table.command(&d), &d)
        })
        .collect()
}

/// The joints' scale errors [k_ψ, k_θ, k_φ] (plain ratios) of a calibration's
/// parameters, zero for a term it lacks: what
/// [`super::CompensationSettings::joint_scale`] and [`super::VerifySettings::joint_scale`] take.
///
/// ```
/// use dockcal::rig::{ParamEstimate, Parameters, TermEstimate};
/// use dockcal::terms::Term;
/// let mut p = Parameters::from_fn(|_| ParamEstimate { value_arcsec: 0.0, std_arcsec: None, fixed: false });
/// p.set_extra(Term::ScaleTheta, Some(TermEstimate { value: 200.0, std: None, fixed: false }));
/// assert_eq!(dockcal::compensate::joint_scale(&p), [0.0, 2e-4, 0.0]);
/// ```
pub fn joint_scale(p: &crate::rig::Parameters) -> [f64; 3] {
    p.joint_scale()
}

/// The command c·(1 + k): what the paper's model must be evaluated at for a rig
/// whose joints have the scale errors `k`.
pub(crate) fn scale_joints(c: &JointAngles, k: &[f64; 3]) -> JointAngles {
    JointAngles::new(
        c.psi * (1.0 + k[0]),
        c.theta * (1.0 + k[1]),
        c.phi * (1.0 + k[2]),
    )
}

/// The rotation angle (rad) between two attitudes, accurate for small angles.
///
/// ```
/// use dockcal::model::Attitude;
/// let a = dockcal::compensate::rotation_angle(&Attitude::new(0.0, 0.0, 1e-9), &Attitude::default());
/// assert!((a - 1e-9).abs() < 1e-15);
/// ```
pub fn rotation_angle(a: &Attitude, b: &Attitude) -> f64 {
    crate::model::rotation_distance(&a.rotation(), &b.rotation())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rig's prepared chain's attitude is the error model's (through the prepared chain with a
    /// mount), and its Jacobian matches central finite differences of that attitude.
    #[test]
    fn the_mounted_chain_and_its_jacobian_match_the_error_model() {
        let params = RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0);
        let rig = ErrorModel::new(params, ModelKind::Exact)
            .with_joint_scale([3e-3, -4e-3, 5e-3])
            .with_mount([2e-4, -1e-4]);
        let chain = rig.chain();
        let ideal = JointAngles::default();
        let c = JointAngles::new(0.07, 0.12, 0.15);
        let ideal_att = ModelKind::Exact.attitude(&RigParams::ideal(), &ideal);
        let err = |c: &JointAngles| chain.attitude(c).minus(&ideal_att);
        let want = attitude_error(&rig, &c, &ideal);
        assert!((0..3).all(|a| (err(&c)[a] - want[a]).abs() < 1e-15));
        let (_, jac) = chain.joint_jacobian(&c);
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
