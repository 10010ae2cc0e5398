//! # dockcal
//!
//! Calibration and compensation of the attitude errors of a small-satellite
//! docking test rig (Zhang, Sun, Lai, Dai: *Dynamics and Attitude Error
//! Analysis for Dock Test System of Small Satellite*).
//!
//! The pipeline, one module per stage:
//!
//! - [`model`]: the rig's kinematics, exact chain and the paper's closed form, with Jacobians;
//! - [`io`]: problem files, paper tables, atomic output;
//! - [`calibrate`]: the fit of δ₁, δ₂, Δψ, Δθ, Δφ to rig logs, with uncertainties;
//! - [`compensate`]: Clarabel minimax offsets, the controller's table, verification;
//! - [`analysis`]: the paper's worst-case attitude error analysis (Section 4);
//! - [`dynamics`]: the capture simulation of the paper's Sections 2–3;
//! - [`simulate`]: synthetic logs of known truth.
//!
//! Radians inside; degrees and arc-seconds only at the edges.
#![warn(missing_docs)]
// Numeric code indexes matrices and per-axis arrays by the same index.
#![allow(clippy::needless_range_loop)]

pub mod analysis;
pub mod calibrate;
pub mod compensate;
pub mod dynamics;
pub mod grid;
pub mod io;
pub mod model;
pub mod plot;
pub mod simulate;

pub use model::{Attitude, JointAngles, ModelKind, RigParams};
