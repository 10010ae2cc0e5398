//! Compensation: the setpoint offsets that minimise the worst-case attitude
//! error over the operating envelope, within what the joints can do.
//!
//! For a desired setpoint s the controller commands c = s + u(s), with u
//! interpolated bilinearly from a table of node offsets (see [`table`]). The
//! error at s is attitude(c; calibrated rig) − attitude(s; ideal rig).
//!
//! The offsets come from sequential convex programming with Clarabel: the
//! error is linearised around the current offsets with the model's joint
//! Jacobian at evaluation points denser than the nodes, and
//!
//! 1. the worst case is minimised (`axis`: the weighted worst per-axis error,
//!    an LP; `angle`: the worst rotation angle between actual and desired
//!    attitude, an SOCP) within the joint range, the offset limit, the
//!    smoothness limit and a trust region; the step is accepted when the exact
//!    model agrees it helps, and the model is linearised again until the worst
//!    case changes by less than the tolerance;
//! 2. holding that worst case, the mean of the per-point bounds is minimised,
//!    so that the interior is as good as it can be.
//!
//! Every Clarabel solve's status is checked; a failure is a
//! [`CompensateError::Solver`] naming the stage and the constraints at fault.
//!
//! ```
//! use dockcal::compensate::{compensate, CompensationSettings};
//! use dockcal::io::Problem;
//! use dockcal::model::RigParams;
//! let problem = Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
//! let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
//! let s = CompensationSettings { grid_spacing_deg: 2.5, ..Default::default() };
//! let r = compensate(&rig, dockcal::ModelKind::Exact, &problem.rig, &s).unwrap();
//! assert!(r.worst_after_arcsec < r.worst_before_arcsec / 10.0);
//! ```

mod baseline;
mod bounds;
mod confidence;
mod context;
mod error;
mod error_model;
mod lp;
mod scp;
mod settings;
mod solve;
pub mod table;
pub mod verify;
pub mod worst;

pub use settings::{check_verification_size, limits, CompensationSettings, Objective};

pub use baseline::{baseline, newton_baseline, Baseline};
pub use bounds::NO_WORSE_ARCSEC;
pub(crate) use context::refine_1d;
pub use context::{evaluate_table, refine};
pub use error::CompensateError;
pub use error_model::{
    attitude_error, joint_scale, predicted_node_errors, rotation_angle, ErrorModel,
    MAX_JOINT_SCALE, MAX_MOUNT,
};
pub use lp::{SolveStage, SolveStatus};
pub use scp::SolveRecord;
pub use solve::{compensate, compensate_observed, Compensation};
pub use table::{CompensationTable, PhiTable, TableLimits};
pub use verify::{verify, AxisStats, Verification, VerifySettings};
