//! # dockcal
//!
//! Calibration and compensation of the attitude errors of a small-satellite
//! docking test rig (Zhang, Sun, Lai, Dai: *Dynamics and Attitude Error
//! Analysis for Dock Test System of Small Satellite*).
//!
//! The layers run one way, each using only those below it:
//!
//! 1. the rig, at the bottom: [`model`] (the kinematics: exact chain, the
//!    paper's closed form, Jacobians, rotations, units), [`rig`] (joint boxes,
//!    constants, measurements, kinematic errors), [`grid`] (bilinear grids),
//!    [`names`] (named enums), [`text`] (line:col positions in text and JSON)
//!    and [`settings`] (what a setting may be, its check and its error),
//!    with [`terms`] (the term library: instrument and target mounting, joint
//!    scale, the measured chain) and [`chain`] (any rotary joint chain described
//!    rather than coded: attitudes and pointing directions, their Jacobians, the
//!    aliases found from the chain, TPOINT's terms) between `model` and `rig`;
//! 2. the stages, each with its own settings type: [`calibrate`] (the fit of
//!    δ₁, δ₂, Δψ, Δθ, Δφ to rig logs, with uncertainties), [`compensate`]
//!    (Clarabel minimax offsets, the controller's table, verification),
//!    [`analysis`] (the paper's worst-case attitude error analysis),
//!    [`plan`] (optimal experimental design of the poses to measure),
//!    [`dynamics`] (the capture simulation of the paper's Sections 2–3) and
//!    [`simulate`] (synthetic logs of known truth), and [`drift`] (the drift
//!    test between two calibrations of one rig);
//! 3. [`io`], which only converts between files and the types above
//!    (calibration.json and verify.json with their provenance, tables,
//!    sidecars, logs), and `plot` (SVG figures, feature `plot`);
//! 4. [`pipeline`], the main job as one typed sequence (calibrate →
//!    compensate → verify → [`pipeline::RunArtifacts`], with the run's
//!    provenance), over the stages and `io`'s types but reading and writing no
//!    file; `record` (the rig's record in SQLite, feature `record`), over `io`'s
//!    types and [`drift`]; and `report` (the run's HTML report, feature `plot`), which renders
//!    the typed results `io` reads back;
//! 5. the `dockcal` binary (feature `cli`), which parses arguments and formats.
//!
//! `tests/it/layers.rs` checks the imports against this order.
//!
//! Radians inside; degrees and arc-seconds only at the edges.
#![warn(missing_docs)]
// Numeric code indexes matrices and per-axis arrays by the same index.
#![allow(clippy::needless_range_loop)]

pub mod names;
pub mod settings;
pub mod text;

pub mod chain;
pub mod grid;
pub mod model;
pub mod rig;
pub mod terms;

pub mod analysis;
pub mod calibrate;
pub mod certificate;
pub mod compensate;
pub mod drift;
pub mod dynamics;
pub mod plan;
pub mod simulate;

pub mod io;
#[cfg(feature = "plot")]
pub mod plot;

pub mod pipeline;
#[cfg(feature = "record")]
pub mod record;
#[cfg(feature = "plot")]
pub mod report;

#[cfg(feature = "cli")]
#[doc(hidden)]
pub use clap as __clap;

pub use model::{Attitude, JointAngles, ModelKind, RigParams};
