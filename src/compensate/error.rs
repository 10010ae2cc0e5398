//! What can stop a compensation, or make a table or its sidecar unusable.

use super::lp::{SolveStage, SolveStatus};
use super::table;
use crate::model::Joint;

/// What can stop a compensation, or make a table or its sidecar unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CompensateError {
    /// A setting outside its allowed range (section `compensation`).
    #[error(transparent)]
    Setting(#[from] crate::settings::SettingError),
    /// A program or verification beyond [`super::limits`], refused before any work.
    #[error("{what}: {count} is above the limit of {limit}; {hint}")]
    TooLarge {
        /// What was counted.
        what: String,
        /// How many it would be.
        count: f64,
        /// The most allowed.
        limit: usize,
        /// What to change.
        hint: String,
    },
    /// A rig the shared plausibility rule refuses ([`crate::rig::check_plausible`]):
    /// parameters, scale errors or mount not finite or beyond their limits.
    #[error("compensation settings: {0}")]
    Unusable(#[from] crate::rig::Implausible),
    /// The joint range and the offset limit leave no room at a node, found before any solve.
    #[error("infeasible constraints (joint range and offset limit): at node {} deg the {joint} offset must lie in [{lo_deg:.6}, {hi_deg:.6}] deg", table::node_text(node_deg, phi_deg))]
    Infeasible {
        /// The node (ψ, θ) (deg).
        node_deg: [f64; 2],
        /// The node's φ (deg), for a 3-D table.
        phi_deg: Option<f64>,
        /// The joint.
        joint: Joint,
        /// The offset's lower bound there (deg).
        lo_deg: f64,
        /// Its upper bound, below the lower one (deg).
        hi_deg: f64,
    },
    /// Clarabel did not solve a program.
    #[error("Clarabel failed in the {}: status {status}; {family}", stage.describe())]
    Solver {
        /// Which stage.
        stage: SolveStage,
        /// Clarabel's status.
        status: SolveStatus,
        /// The constraints at fault, where known.
        family: String,
    },
    /// A table that makes an axis worse than no table beyond the promise somewhere in the
    /// envelope (found between the evaluation points), still after the repair rounds
    /// that add such points to the programs; `allow_worse` accepts it.
    #[error("the table makes {axis} worse than no table by {by_arcsec:.4}\" (more than 0.01\") at psi {:.4}, theta {:.4}, phi {:.4} deg, between the evaluation points, after {rounds} repair rounds; allow_worse (--allow-worse) accepts it", at_deg[0], at_deg[1], at_deg[2])]
    MadeWorse {
        /// The axis.
        axis: crate::model::Axis,
        /// By how much (arcsec).
        by_arcsec: f64,
        /// Where, desired (ψ, θ, φ) (deg).
        at_deg: [f64; 3],
        /// The repair rounds run.
        rounds: usize,
    },
    /// Clarabel refused to set a program up.
    #[error("Clarabel failed in the {}: {message}", stage.describe())]
    SolverSetup {
        /// Which stage.
        stage: SolveStage,
        /// Clarabel's complaint.
        message: String,
    },
    /// A table whose offsets do not match its nodes.
    #[error("{offsets} offsets for {nodes} nodes")]
    TableSize {
        /// Offsets given.
        offsets: usize,
        /// Nodes of the grid.
        nodes: usize,
    },
    /// A table with an offset that is not finite.
    #[error("offset at node {node} is not finite")]
    OffsetNotFinite {
        /// The node's index.
        node: usize,
    },
    /// An offset beyond the offset limit.
    #[error("the {joint} offset {offset_deg:.6} deg at node {} deg exceeds the offset limit {limit_deg:.6} deg", table::node_text(node_deg, phi_deg))]
    OffsetLimit {
        /// The |offset| (deg).
        offset_deg: f64,
        /// The limit (deg).
        limit_deg: f64,
        /// The node's index (x-major).
        node: usize,
        /// The node (ψ, θ) (deg).
        node_deg: [f64; 2],
        /// The node's φ (deg), for a 3-D table.
        phi_deg: Option<f64>,
        /// The joint.
        joint: Joint,
    },
    /// Neighbouring offsets further apart than the smoothness limit.
    #[error(
        "the {joint} offsets at nodes {} and {} deg differ by {step_deg:.6} deg, beyond the smoothness limit {limit_deg:.6} deg", table::node_text(node_deg, phi_deg), table::node_text(neighbour_deg, neighbour_phi_deg)
    )]
    Smoothness {
        /// The neighbour difference (deg).
        step_deg: f64,
        /// The limit (deg).
        limit_deg: f64,
        /// The node's index (x-major).
        node: usize,
        /// The node (ψ, θ) (deg).
        node_deg: [f64; 2],
        /// Its neighbour (ψ, θ) (deg).
        neighbour_deg: [f64; 2],
        /// The node's φ (deg), for a 3-D table.
        phi_deg: Option<f64>,
        /// The neighbour's φ (deg), for a 3-D table.
        neighbour_phi_deg: Option<f64>,
        /// The joint.
        joint: Joint,
    },
    /// A sidecar whose grid is not the table's.
    #[error("the sidecar's grid does not match the table")]
    SidecarGrid,
    /// A φ table that is not one: fewer than 2 nodes, nodes not increasing, or a value
    /// that is not finite.
    #[error("the phi table {message}")]
    PhiTable {
        /// What is wrong.
        message: String,
    },
    /// A node's command outside the joint range.
    #[error("the command {command_deg:.6} deg at node {} deg leaves the {joint} joint range [{}, {}] deg", table::node_text(node_deg, phi_deg), range_deg[0], range_deg[1])]
    JointRange {
        /// The joint.
        joint: Joint,
        /// The command (deg).
        command_deg: f64,
        /// The node's index (x-major).
        node: usize,
        /// The node (ψ, θ) (deg).
        node_deg: [f64; 2],
        /// The node's φ (deg), for a 3-D table.
        phi_deg: Option<f64>,
        /// The joint range (deg).
        range_deg: [f64; 2],
    },
}

impl CompensateError {
    /// The sidecar key a table-against-sidecar error is about (`limits` for the others).
    ///
    /// ```
    /// use dockcal::compensate::CompensateError;
    /// assert_eq!(CompensateError::SidecarGrid.sidecar_key(), "grid");
    /// ```
    pub fn sidecar_key(&self) -> &'static str {
        match self {
            CompensateError::SidecarGrid => "grid",
            CompensateError::PhiTable { .. } => "phi_table",
            CompensateError::OffsetLimit { .. } => "limits.offset_limit_deg",
            CompensateError::Smoothness { .. } => "limits.smoothness_limit_deg",
            CompensateError::JointRange { joint, .. } => match joint {
                Joint::Psi => "limits.joint_range_psi_deg",
                Joint::Theta => "limits.joint_range_theta_deg",
                Joint::Phi => "limits.joint_range_phi_deg",
            },
            _ => "limits",
        }
    }

    /// The node (index, x-major) a table error is about, where it is about one.
    ///
    /// ```
    /// use dockcal::compensate::CompensateError;
    /// assert_eq!(CompensateError::SidecarGrid.node(), None);
    /// ```
    pub fn node(&self) -> Option<usize> {
        match self {
            CompensateError::OffsetLimit { node, .. }
            | CompensateError::Smoothness { node, .. }
            | CompensateError::JointRange { node, .. }
            | CompensateError::OffsetNotFinite { node } => Some(*node),
            _ => None,
        }
    }
}
