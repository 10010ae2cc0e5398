//! The per-row residuals of a fit kept compactly ([`Residuals`]): the residual
//! pass's own normalised residuals, leverages and outlier flags (37 bytes a row,
//! moved out of the pass, not copied), turned into [`ResidualRow`]s one at a time
//! with the log's rows, so that a 10-million-row log's residual file and plot are
//! streamed instead of held (a `Vec<ResidualRow>` is 112 bytes a row).

use super::outliers::{RowStats, Studentizer};
use super::passes::Context;
use super::report::ResidualRow;
use super::Loss;
use crate::model::rad_to_arcsec;
use crate::rig::LogRows;

/// A fit's residuals, row by row, without the rows themselves: give it the log's
/// rows ([`Residuals::row`]) to read one. Kept in
/// [`super::CalibrationReport::residual_stats`] when
/// [`super::CalibrationSettings::keep_residual_stats`] asks for them.
#[derive(Debug, Clone, PartialEq)]
pub struct Residuals {
    u: Vec<[f64; 3]>,
    h: Vec<[f32; 3]>,
    flags: Vec<u8>,
    studentizer: Studentizer,
    loss: Loss,
    /// The loss' tuning times its per-axis scale (normalised units).
    cutoff: [f64; 3],
    axis_weight: [f64; 3],
}

impl Residuals {
    /// Takes the residual pass's statistics and flags (moved).
    pub(super) fn new(
        ctx: &Context<'_>,
        stats: RowStats,
        flags: Vec<u8>,
        st: &Studentizer,
    ) -> Self {
        let tuning = ctx.loss.tuning();
        Self {
            u: stats.u,
            h: stats.h,
            flags,
            studentizer: st.clone(),
            loss: ctx.loss,
            cutoff: ctx.scale.map(|s| tuning * s),
            axis_weight: ctx.axis_weight,
        }
    }

    /// The number of rows.
    ///
    /// ```
    /// # use dockcal::calibrate::{calibrate, CalibrationSettings};
    /// # use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// # use dockcal::rig::{LogRows, Measurement};
    /// # let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    /// # let rows: LogRows = (0..36).map(|i| {
    /// #     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
    /// #     let mut att = ModelKind::Exact.attitude(&truth, &cmd);
    /// #     att.yaw += 1e-6 * ((i * 7 % 5) as f64 - 2.0);
    /// #     Measurement { line: i + 2, cmd, att, sigma: None }
    /// # }).collect();
    /// let s = CalibrationSettings { keep_residual_stats: true, ..Default::default() };
    /// let rep = calibrate(&rows, &s).unwrap();
    /// assert_eq!(rep.residual_stats.as_ref().unwrap().len(), rows.len());
    /// ```
    pub fn len(&self) -> usize {
        self.u.len()
    }

    /// Whether there are no rows.
    ///
    /// ```
    /// # use dockcal::calibrate::{calibrate, CalibrationSettings};
    /// # use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// # use dockcal::rig::{LogRows, Measurement};
    /// # let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    /// # let rows: LogRows = (0..36).map(|i| {
    /// #     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
    /// #     let mut att = ModelKind::Exact.attitude(&truth, &cmd);
    /// #     att.yaw += 1e-6 * ((i * 7 % 5) as f64 - 2.0);
    /// #     Measurement { line: i + 2, cmd, att, sigma: None }
    /// # }).collect();
    /// # let s = CalibrationSettings { keep_residual_stats: true, ..Default::default() };
    /// assert!(!calibrate(&rows, &s).unwrap().residual_stats.unwrap().is_empty());
    /// ```
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }

    /// Row `i`'s [`ResidualRow`], `rows` the log's rows the fit was made on (the same
    /// row [`super::CalibrationSettings::keep_residuals`] keeps, bit for bit).
    ///
    /// ```
    /// # use dockcal::calibrate::{calibrate, CalibrationSettings};
    /// # use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// # use dockcal::rig::{LogRows, Measurement};
    /// # let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    /// # let rows: LogRows = (0..36).map(|i| {
    /// #     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
    /// #     let mut att = ModelKind::Exact.attitude(&truth, &cmd);
    /// #     att.yaw += 1e-6 * ((i * 7 % 5) as f64 - 2.0);
    /// #     Measurement { line: i + 2, cmd, att, sigma: None }
    /// # }).collect();
    /// let s = CalibrationSettings { keep_residuals: true, keep_residual_stats: true, ..Default::default() };
    /// let rep = calibrate(&rows, &s).unwrap();
    /// let kept = rep.residual_stats.as_ref().unwrap();
    /// assert!((0..rows.len()).all(|i| kept.row(i, &rows) == rep.residuals[i]));
    /// ```
    pub fn row(&self, i: usize, rows: &LogRows) -> ResidualRow {
        let (u, h, f) = (self.u[i], self.h[i], self.flags[i]);
        let row = rows.get(i);
        let sw = super::problem::sqrt_weights(&self.axis_weight, &row);
        let out: [bool; 3] = std::array::from_fn(|ax| f & (1 << ax) != 0);
        let st = &self.studentizer;
        ResidualRow {
            line: row.line,
            cmd: row.cmd,
            residual_arcsec: std::array::from_fn(|ax| rad_to_arcsec(u[ax] / sw[ax])),
            studentized: std::array::from_fn(|ax| st.t(ax, u[ax], h[ax] as f64, out[ax])),
            weight: std::array::from_fn(|ax| self.loss.rho_weight(u[ax], self.cutoff[ax]).1),
            outlier: out,
        }
    }

    /// Row `i`'s outlier flags per axis (yaw, roll, pitch), without making its row.
    ///
    /// ```
    /// # use dockcal::calibrate::{calibrate, CalibrationSettings};
    /// # use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// # use dockcal::rig::{LogRows, Measurement};
    /// # let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    /// # let rows: LogRows = (0..36).map(|i| {
    /// #     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
    /// #     let mut att = ModelKind::Exact.attitude(&truth, &cmd);
    /// #     att.yaw += 1e-6 * ((i * 7 % 5) as f64 - 2.0);
    /// #     Measurement { line: i + 2, cmd, att, sigma: None }
    /// # }).collect();
    /// let s = CalibrationSettings { keep_residual_stats: true, ..Default::default() };
    /// let kept = calibrate(&rows, &s).unwrap().residual_stats.unwrap();
    /// assert_eq!(kept.outlier(3), kept.row(3, &rows).outlier);
    /// ```
    pub fn outlier(&self, i: usize) -> [bool; 3] {
        std::array::from_fn(|ax| self.flags[i] & (1 << ax) != 0)
    }

    /// Every row's [`ResidualRow`], in order, made as it is read.
    ///
    /// ```
    /// # use dockcal::calibrate::{calibrate, CalibrationSettings};
    /// # use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// # use dockcal::rig::{LogRows, Measurement};
    /// # let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    /// # let rows: LogRows = (0..36).map(|i| {
    /// #     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
    /// #     let mut att = ModelKind::Exact.attitude(&truth, &cmd);
    /// #     att.yaw += 1e-6 * ((i * 7 % 5) as f64 - 2.0);
    /// #     Measurement { line: i + 2, cmd, att, sigma: None }
    /// # }).collect();
    /// let s = CalibrationSettings { keep_residual_stats: true, ..Default::default() };
    /// let rep = calibrate(&rows, &s).unwrap();
    /// assert_eq!(rep.residual_stats.unwrap().iter(&rows).count(), rows.len());
    /// ```
    pub fn iter<'a>(&'a self, rows: &'a LogRows) -> impl Iterator<Item = ResidualRow> + 'a {
        (0..self.len()).map(move |i| self.row(i, rows))
    }
}
