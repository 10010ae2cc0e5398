//! A rig log's rows: one [`Measurement`] each, held compactly in [`LogRows`]
//! (consecutive line numbers and absent sigmas take no storage).

use crate::model::{Attitude, JointAngles};

/// One row of a rig log (radians inside).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// 1-based line in the log (0 for rows not read from a file).
    pub line: usize,
    /// The commanded joint angles.
    pub cmd: JointAngles,
    /// The measured attitude.
    pub att: Attitude,
    /// Standard deviations of the measured (γ, α, β) (rad), when the log gives them.
    pub sigma: Option<[f64; 3]>,
}

/// The rows of a log, stored compactly for logs of millions of rows: the
/// poses (48 bytes a row), the line numbers (nothing while they run on one by
/// one, as in a log without comments between rows; else 4 bytes a row, 8 past
/// `u32::MAX`) and the sigmas (nothing without them, 24 bytes a row with
/// them), against 88 bytes for a [`Measurement`]. Rows go in and come out as
/// [`Measurement`]s, unchanged.
///
/// ```
/// use dockcal::rig::{LogRows, Measurement};
/// use dockcal::model::{Attitude, JointAngles};
/// let m = |line, sigma| Measurement { line, cmd: JointAngles::from_deg(1.0, 2.0, 3.0), att: Attitude::new(0.1, 0.2, 0.3), sigma };
/// let v = vec![m(5, None), m(6, None), m(9, None)];
/// let rows = LogRows::from(&v[..]);
/// assert_eq!((rows.len(), rows.get(2)), (3, v[2]));
/// assert_eq!(rows.to_vec(), v);
/// assert!(!rows.has_sigmas());
/// ```
#[derive(Debug, Clone, Default)]
pub struct LogRows {
    poses: Vec<(JointAngles, Attitude)>,
    lines: Lines,
    sigma: Sigmas,
}

/// The line numbers of [`LogRows`].
#[derive(Debug, Clone)]
enum Lines {
    /// Row `i` is on line `first + i`.
    Consecutive {
        first: usize,
    },
    Narrow(Vec<u32>),
    Wide(Vec<usize>),
}

impl Default for Lines {
    fn default() -> Self {
        Lines::Consecutive { first: 0 }
    }
}

/// The sigmas of [`LogRows`].
#[derive(Debug, Clone, Default)]
enum Sigmas {
    /// No row has sigmas.
    #[default]
    None,
    /// Every row has sigmas.
    All(Vec<[f64; 3]>),
    /// Some rows have them (a calibration refuses such rows; they are kept as given).
    Mixed(Vec<Option<[f64; 3]>>),
}

impl LogRows {
    /// No rows.
    pub fn new() -> Self {
        Self::default()
    }

    /// The bytes a row takes, with or without sigmas, when its lines run on one by one.
    ///
    /// ```
    /// assert_eq!(dockcal::rig::LogRows::row_bytes(false), 48);
    /// ```
    pub const fn row_bytes(sigmas: bool) -> usize {
        std::mem::size_of::<(JointAngles, Attitude)>()
            + if sigmas {
                std::mem::size_of::<[f64; 3]>()
            } else {
                0
            }
    }

    /// Room for `additional` more rows' poses, or the allocator's error.
    ///
    /// ```
    /// let mut r = dockcal::rig::LogRows::new();
    /// assert!(r.try_reserve(1000).is_ok());
    /// assert!(r.try_reserve(usize::MAX / 2).is_err());
    /// ```
    pub fn try_reserve(
        &mut self,
        additional: usize,
    ) -> Result<(), std::collections::TryReserveError> {
        self.poses.try_reserve(additional)
    }

    /// Adds a row at the end.
    ///
    /// ```
    /// use dockcal::rig::{LogRows, Measurement};
    /// let mut r = LogRows::new();
    /// let m = Measurement { line: 7, cmd: Default::default(), att: Default::default(), sigma: Some([1e-6; 3]) };
    /// r.push(m);
    /// assert_eq!(r.get(0), m);
    /// ```
    pub fn push(&mut self, m: Measurement) {
        let n = self.poses.len();
        self.push_line(n, m.line);
        self.push_sigma(n, m.sigma);
        self.poses.push((m.cmd, m.att));
    }

    fn push_line(&mut self, n: usize, line: usize) {
        match &mut self.lines {
            Lines::Consecutive { first } => {
                if n == 0 {
                    *first = line;
                } else if first.checked_add(n) != Some(line) {
                    let first = *first;
                    let mut v: Vec<usize> = (0..n).map(|i| first + i).collect();
                    v.push(line);
                    self.lines = Self::narrowed(v);
                }
            }
            Lines::Narrow(v) => match u32::try_from(line) {
                Ok(l) => v.push(l),
                Err(_) => {
                    let mut w: Vec<usize> = v.iter().map(|&l| l as usize).collect();
                    w.push(line);
                    self.lines = Lines::Wide(w);
                }
            },
            Lines::Wide(v) => v.push(line),
        }
    }

    /// Lines as `u32` when they all fit.
    fn narrowed(v: Vec<usize>) -> Lines {
        match v
            .iter()
            .map(|&l| u32::try_from(l))
            .collect::<Result<Vec<u32>, _>>()
        {
            Ok(n) => Lines::Narrow(n),
            Err(_) => Lines::Wide(v),
        }
    }

    fn push_sigma(&mut self, n: usize, sigma: Option<[f64; 3]>) {
        match (&mut self.sigma, sigma) {
            (Sigmas::None, None) => {}
            (Sigmas::None, Some(s)) if n == 0 => self.sigma = Sigmas::All(vec![s]),
            (Sigmas::None, s) => {
                let mut v = vec![None; n];
                v.push(s);
                self.sigma = Sigmas::Mixed(v);
            }
            (Sigmas::All(v), Some(s)) => v.push(s),
            (Sigmas::All(v), None) => {
                let mut w: Vec<Option<[f64; 3]>> = v.iter().copied().map(Some).collect();
                w.push(None);
                self.sigma = Sigmas::Mixed(w);
            }
            (Sigmas::Mixed(v), s) => v.push(s),
        }
    }

    /// The number of rows.
    ///
    /// ```
    /// assert_eq!(dockcal::rig::LogRows::new().len(), 0);
    /// ```
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no rows.
    ///
    /// ```
    /// assert!(dockcal::rig::LogRows::new().is_empty());
    /// ```
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Row `i` (panics past the end, as indexing a slice does).
    ///
    /// ```
    /// use dockcal::rig::{LogRows, Measurement};
    /// let m = Measurement { line: 3, cmd: Default::default(), att: Default::default(), sigma: None };
    /// assert_eq!(LogRows::from(&[m][..]).get(0).line, 3);
    /// ```
    #[inline]
    pub fn get(&self, i: usize) -> Measurement {
        let (cmd, att) = self.poses[i];
        Measurement {
            line: self.line(i),
            cmd,
            att,
            sigma: self.sigma(i),
        }
    }

    /// The rows in order.
    ///
    /// ```
    /// use dockcal::rig::{LogRows, Measurement};
    /// let m = Measurement { line: 3, cmd: Default::default(), att: Default::default(), sigma: None };
    /// let r = LogRows::from(&[m, Measurement { line: 8, ..m }][..]);
    /// assert_eq!(r.iter().map(|m| m.line).collect::<Vec<_>>(), vec![3, 8]);
    /// ```
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Measurement> + '_ {
        (0..self.len()).map(|i| self.get(i))
    }

    /// The rows with each pose (commanded angles, measured attitude) mapped by
    /// `f`, in parallel; lines and sigmas kept. An error when the memory for the
    /// new rows cannot be had.
    ///
    /// ```
    /// use dockcal::model::{Attitude, JointAngles};
    /// use dockcal::rig::{LogRows, Measurement};
    /// let m = Measurement { line: 3, cmd: JointAngles::from_deg(1.0, 2.0, 3.0), att: Attitude::new(0.1, 0.2, 0.3), sigma: None };
    /// let r = LogRows::from(&[m][..]);
    /// let shifted = r.map_poses(|c, a| (*c, Attitude::new(a.yaw + 1.0, a.roll, a.pitch))).unwrap();
    /// assert_eq!(shifted.get(0).line, 3);
    /// assert!((shifted.get(0).att.yaw - 1.1).abs() < 1e-15);
    /// ```
    pub fn map_poses(
        &self,
        f: impl Fn(&JointAngles, &Attitude) -> (JointAngles, Attitude) + Sync,
    ) -> Result<LogRows, std::collections::TryReserveError> {
        use rayon::prelude::*;
        let mut poses = Vec::new();
        poses.try_reserve_exact(self.poses.len())?;
        self.poses
            .par_iter()
            .map(|(c, a)| f(c, a))
            .collect_into_vec(&mut poses);
        Ok(LogRows {
            poses,
            lines: self.lines.clone(),
            sigma: self.sigma.clone(),
        })
    }

    /// How many rows give sigmas.
    ///
    /// ```
    /// assert_eq!(dockcal::rig::LogRows::new().with_sigmas(), 0);
    /// ```
    pub fn with_sigmas(&self) -> usize {
        match &self.sigma {
            Sigmas::None => 0,
            Sigmas::All(v) => v.len(),
            Sigmas::Mixed(v) => v.iter().filter(|s| s.is_some()).count(),
        }
    }

    /// Whether the first row gives sigmas (as a log's rows all do or all do not).
    ///
    /// ```
    /// assert!(!dockcal::rig::LogRows::new().has_sigmas());
    /// ```
    pub fn has_sigmas(&self) -> bool {
        !self.is_empty() && self.get(0).sigma.is_some()
    }

    /// Row `i`'s commanded joints (panics past the end).
    ///
    /// ```
    /// use dockcal::model::JointAngles;
    /// use dockcal::rig::{LogRows, Measurement};
    /// let cmd = JointAngles::from_deg(1.0, 2.0, 3.0);
    /// let m = Measurement { line: 3, cmd, att: Default::default(), sigma: None };
    /// assert_eq!(LogRows::from(&[m][..]).cmd(0), cmd);
    /// ```
    #[inline]
    pub fn cmd(&self, i: usize) -> JointAngles {
        self.poses[i].0
    }

    /// Moves `other`'s rows to the end of these, as pushing them one by one
    /// would: the poses (and sigmas, when both give them) by one copy, and the
    /// lines by one too when `other`'s run on from these.
    ///
    /// ```
    /// use dockcal::rig::{LogRows, Measurement};
    /// let m = |line| Measurement { line, cmd: Default::default(), att: Default::default(), sigma: None };
    /// let mut a = LogRows::from(&[m(2), m(3)][..]);
    /// a.append(LogRows::from(&[m(4), m(9)][..]));
    /// assert_eq!(a, LogRows::from(&[m(2), m(3), m(4), m(9)][..]));
    /// ```
    pub fn append(&mut self, other: LogRows) {
        self.extend_rows(&other);
    }

    /// [`LogRows::append`], leaving `other` empty with its memory kept, so that
    /// a reader that parses block after block into it allocates its rows once.
    ///
    /// ```
    /// use dockcal::rig::{LogRows, Measurement};
    /// let m = |line| Measurement { line, cmd: Default::default(), att: Default::default(), sigma: None };
    /// let (mut a, mut b) = (LogRows::from(&[m(2)][..]), LogRows::from(&[m(3), m(7)][..]));
    /// a.append_from(&mut b);
    /// assert_eq!((a, b.is_empty()), (LogRows::from(&[m(2), m(3), m(7)][..]), true));
    /// b.push(m(9));
    /// assert_eq!(b, LogRows::from(&[m(9)][..]));
    /// ```
    pub fn append_from(&mut self, other: &mut LogRows) {
        self.extend_rows(other);
        other.clear();
    }

    /// No rows, the poses' memory kept.
    ///
    /// ```
    /// use dockcal::rig::{LogRows, Measurement};
    /// let m = Measurement { line: 4, cmd: Default::default(), att: Default::default(), sigma: Some([1e-6; 3]) };
    /// let mut r = LogRows::from(&[m][..]);
    /// r.clear();
    /// assert!(r.is_empty() && !r.has_sigmas());
    /// ```
    pub fn clear(&mut self) {
        self.poses.clear();
        self.lines = Lines::default();
        self.sigma = Sigmas::None;
    }

    /// Appends a copy of `other`'s rows.
    fn extend_rows(&mut self, other: &LogRows) {
        let n = self.len();
        let runs_on = match (&self.lines, &other.lines) {
            (Lines::Consecutive { first }, Lines::Consecutive { first: next }) => {
                n == 0 || first.checked_add(n) == Some(*next)
            }
            _ => false,
        };
        if runs_on {
            if let (0, Lines::Consecutive { first }) = (n, &other.lines) {
                self.lines = Lines::Consecutive { first: *first };
            }
        } else {
            for i in 0..other.len() {
                self.push_line(n + i, other.line(i));
            }
        }
        match (&mut self.sigma, &other.sigma) {
            (Sigmas::None, Sigmas::None) => {}
            (Sigmas::All(v), Sigmas::All(w)) => v.extend_from_slice(w),
            (Sigmas::None, Sigmas::All(w)) if n == 0 => self.sigma = Sigmas::All(w.clone()),
            _ => {
                for i in 0..other.len() {
                    self.push_sigma(n + i, other.sigma(i));
                }
            }
        }
        self.poses.extend_from_slice(&other.poses);
    }

    /// Row `i`'s line.
    #[inline]
    fn line(&self, i: usize) -> usize {
        match &self.lines {
            Lines::Consecutive { first } => first + i,
            Lines::Narrow(v) => v[i] as usize,
            Lines::Wide(v) => v[i],
        }
    }

    /// Row `i`'s sigmas.
    #[inline]
    fn sigma(&self, i: usize) -> Option<[f64; 3]> {
        match &self.sigma {
            Sigmas::None => None,
            Sigmas::All(v) => Some(v[i]),
            Sigmas::Mixed(v) => v[i],
        }
    }

    /// The rows as [`Measurement`]s.
    ///
    /// ```
    /// assert!(dockcal::rig::LogRows::new().to_vec().is_empty());
    /// ```
    pub fn to_vec(&self) -> Vec<Measurement> {
        self.iter().collect()
    }
}

impl PartialEq for LogRows {
    fn eq(&self, o: &Self) -> bool {
        self.len() == o.len() && self.iter().zip(o.iter()).all(|(a, b)| a == b)
    }
}

impl From<&[Measurement]> for LogRows {
    fn from(rows: &[Measurement]) -> Self {
        rows.iter().copied().collect()
    }
}

impl FromIterator<Measurement> for LogRows {
    fn from_iter<I: IntoIterator<Item = Measurement>>(it: I) -> Self {
        let it = it.into_iter();
        let mut r = LogRows::new();
        r.poses.reserve(it.size_hint().0);
        for m in it {
            r.push(m);
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A row whose fields come from `k`, at `line`, with or without sigmas.
    fn row(k: u64, line: usize, sigma: bool) -> Measurement {
        let x = k as f64 * 1e-3;
        Measurement {
            line,
            cmd: JointAngles::new(x, -x, 2.0 * x),
            att: Attitude::new(x + 1e-7, x - 1e-7, -x),
            sigma: sigma.then_some([x + 1e-6, x + 2e-6, x + 3e-6]),
        }
    }

    proptest! {
        /// Whatever the lines (runs, gaps, past u32) and the sigmas (none, all, some),
        /// the rows come back as they went in.
        #[test]
        fn log_rows_give_back_what_was_pushed(
            steps in prop::collection::vec((0usize..4, any::<bool>()), 0..200),
            start in prop::sample::select(vec![0usize, 1, 7, u32::MAX as usize - 50, usize::MAX - 300]),
            sigma_mode in 0u8..3,
        ) {
            let mut line = start;
            let mut want = Vec::new();
            for (k, (gap, s)) in steps.iter().enumerate() {
                line = line.saturating_add(if *gap == 3 { 40 } else { *gap });
                let sigma = match sigma_mode { 0 => false, 1 => true, _ => *s };
                want.push(row(k as u64, line, sigma));
                line = line.saturating_add(1);
            }
            let rows = LogRows::from(&want[..]);
            prop_assert_eq!(rows.len(), want.len());
            prop_assert_eq!(rows.to_vec(), want.clone());
            prop_assert_eq!(rows.with_sigmas(), want.iter().filter(|m| m.sigma.is_some()).count());
            prop_assert_eq!(rows.has_sigmas(), want.first().is_some_and(|m| m.sigma.is_some()));
            let pushed: LogRows = want.iter().copied().collect();
            prop_assert_eq!(&pushed, &rows);
        }

        /// Appending the rows in pieces (cut anywhere) gives the rows pushed one by
        /// one: the same rows, and the same storage (consecutive lines stay so).
        #[test]
        fn appending_pieces_is_pushing_the_rows(
            steps in prop::collection::vec((0usize..3, any::<bool>()), 0..120),
            cuts in prop::collection::vec(0usize..120, 0..6),
            start in prop::sample::select(vec![0usize, 5, u32::MAX as usize - 30]),
            sigma_mode in 0u8..3,
        ) {
            let mut line = start;
            let mut want = Vec::new();
            for (k, (gap, s)) in steps.iter().enumerate() {
                line += if *gap == 2 { 9 } else { 0 };
                let sigma = match sigma_mode { 0 => false, 1 => true, _ => *s };
                want.push(row(k as u64, line, sigma));
                line += 1;
            }
            let mut cuts: Vec<usize> = cuts.into_iter().map(|c| c.min(want.len())).collect();
            cuts.push(0);
            cuts.push(want.len());
            cuts.sort_unstable();
            let mut rows = LogRows::new();
            for w in cuts.windows(2) {
                rows.append(LogRows::from(&want[w[0]..w[1]]));
            }
            prop_assert_eq!(rows.to_vec(), want.clone());
            let pushed = LogRows::from(&want[..]);
            prop_assert_eq!(
                std::mem::discriminant(&rows.lines),
                std::mem::discriminant(&pushed.lines)
            );
            prop_assert_eq!(
                std::mem::discriminant(&rows.sigma),
                std::mem::discriminant(&pushed.sigma)
            );
        }
    }

    #[test]
    fn consecutive_lines_take_no_storage() {
        let rows: LogRows = (0..1000).map(|k| row(k, 3 + k as usize, false)).collect();
        assert!(matches!(rows.lines, Lines::Consecutive { first: 3 }));
        assert!(matches!(rows.sigma, Sigmas::None));
        assert_eq!(rows.get(999).line, 1002);
        assert_eq!(LogRows::row_bytes(true), 72);
    }
}
