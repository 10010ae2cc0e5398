//! Dormand–Prince 5(4): an explicit Runge–Kutta pair with adaptive steps,
//! error control, and location of events (sign changes of event functions)
//! to a time tolerance.

/// Why an integration failed: both are numerical failures (the problem is too stiff
/// for the tolerances, or the right-hand side is not finite).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum OdeError {
    /// More than `max_steps` steps (accepted plus rejected) were taken.
    #[error("the integrator took more than {max_steps} steps (t = {t} s)")]
    TooManySteps {
        /// The limit, [`OdeSettings::max_steps`].
        max_steps: usize,
        /// Where the integration stood (s).
        t: f64,
    },
    /// The step size fell below 1e-14 s without meeting the tolerances.
    #[error("the step size underflowed at t = {t} s")]
    StepUnderflow {
        /// Where the integration stood (s).
        t: f64,
    },
}

/// Settings of the integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdeSettings {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: f64,
    /// First step (s).
    pub h0: f64,
    /// Largest step (s).
    pub h_max: f64,
    /// Events are located to this time (s).
    pub event_tol: f64,
    /// Steps at most.
    pub max_steps: usize,
}

impl Default for OdeSettings {
    fn default() -> Self {
        Self {
            rtol: 1e-9,
            atol: 1e-12,
            h0: 1e-4,
            h_max: 0.05,
            event_tol: 1e-9,
            max_steps: 2_000_000,
        }
    }
}

const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
const B5: [f64; 7] = [
    35.0 / 384.0,
    0.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
    0.0,
];
const B4: [f64; 7] = [
    5179.0 / 57600.0,
    0.0,
    7571.0 / 16695.0,
    393.0 / 640.0,
    -92097.0 / 339200.0,
    187.0 / 2100.0,
    1.0 / 40.0,
];

/// One trial step of size `h` from (t, y): the 5th-order solution and the error estimate.
fn step<const N: usize>(
    f: &mut impl FnMut(f64, &[f64; N]) -> [f64; N],
    t: f64,
    y: &[f64; N],
    h: f64,
) -> ([f64; N], [f64; N]) {
    let mut k = [[0.0; N]; 7];
    for s in 0..7 {
        let mut ys = *y;
        for (j, kj) in k.iter().enumerate().take(s) {
            let a = A[s][j];
            if a != 0.0 {
                for i in 0..N {
                    ys[i] += h * a * kj[i];
                }
            }
        }
        k[s] = f(t + C[s] * h, &ys);
    }
    let mut y5 = *y;
    let mut err = [0.0; N];
    for i in 0..N {
        let (mut s5, mut s4) = (0.0, 0.0);
        for s in 0..7 {
            s5 += B5[s] * k[s][i];
            s4 += B4[s] * k[s][i];
        }
        y5[i] += h * s5;
        err[i] = h * (s5 - s4);
    }
    (y5, err)
}

fn err_norm<const N: usize>(y: &[f64; N], y1: &[f64; N], e: &[f64; N], o: &OdeSettings) -> f64 {
    (0..N)
        .map(|i| (e[i] / (o.atol + o.rtol * y[i].abs().max(y1[i].abs()))).abs())
        .fold(0.0, f64::max)
}

/// What stopped an integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stop {
    /// Reached the end time.
    End,
    /// The observer asked to stop.
    Observer,
}

/// Integration statistics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OdeStats {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Events located.
    pub events: usize,
}

/// Integrates `y' = f(t, y)` from `t0` to `t1`.
///
/// `events(t, y)` returns event-function values; when one changes sign within a
/// step, the step is cut so that it ends at the event (to `event_tol`). After
/// every accepted step `observe(t, y, hit_event)` is called; returning `false` stops.
///
/// ```
/// use dockcal::dynamics::ode::{integrate, OdeSettings};
/// // y' = −y, y(0) = 1: y(1) = 1/e; the event y = 0.5 is hit at ln 2.
/// let mut hit = 0.0;
/// let (t, y, _, _) = integrate(
///     |_, y: &[f64; 1]| [-y[0]], [1.0], 0.0, 1.0, &OdeSettings { rtol: 1e-11, atol: 1e-14, ..Default::default() },
///     |_, y| vec![y[0] - 0.5],
///     |t, _, ev| { if ev { hit = t; } true },
/// ).unwrap();
/// assert!((y[0] - (-1f64).exp()).abs() < 1e-10 && t == 1.0);
/// assert!((hit - 2f64.ln()).abs() < 1e-8);
/// ```
pub fn integrate<const N: usize>(
    mut f: impl FnMut(f64, &[f64; N]) -> [f64; N],
    y0: [f64; N],
    t0: f64,
    t1: f64,
    o: &OdeSettings,
    mut events: impl FnMut(f64, &[f64; N]) -> Vec<f64>,
    mut observe: impl FnMut(f64, &[f64; N], bool) -> bool,
) -> Result<(f64, [f64; N], Stop, OdeStats), OdeError> {
    let (mut t, mut y) = (t0, y0);
    let mut h = o.h0.min(t1 - t0);
    let mut g = events(t, &y);
    let mut stats = OdeStats::default();
    while t < t1 {
        if stats.accepted + stats.rejected > o.max_steps {
            return Err(OdeError::TooManySteps {
                max_steps: o.max_steps,
                t,
            });
        }
        h = h.min(t1 - t).min(o.h_max);
        let (y1, e) = step(&mut f, t, &y, h);
        let en = err_norm(&y, &y1, &e, o);
        if !en.is_finite() || en > 1.0 {
            stats.rejected += 1;
            h *= if en.is_finite() {
                (0.9 * en.powf(-0.2)).max(0.2)
            } else {
                0.1
            };
            if h < 1e-14 {
                return Err(OdeError::StepUnderflow { t });
            }
            continue;
        }
        // Event: a sign change inside the step. Shrink the step onto the first one (bisection on h).
        let g1 = events(t + h, &y1);
        let crossed =
            |ga: &[f64], gb: &[f64]| ga.iter().zip(gb).any(|(a, b)| (*a < 0.0) != (*b < 0.0));
        let (mut tn, mut yn, mut gn, mut hit) = (t + h, y1, g1, false);
        if crossed(&g, &gn) && h > o.event_tol {
            let (mut lo, mut hi) = (0.0, h);
            let mut best = (t + h, y1, gn.clone());
            while hi - lo > o.event_tol {
                let mid = 0.5 * (lo + hi);
                let (ym, _) = step(&mut f, t, &y, mid);
                let gm = events(t + mid, &ym);
                if crossed(&g, &gm) {
                    hi = mid;
                    best = (t + mid, ym, gm);
                } else {
                    lo = mid;
                }
            }
            (tn, yn, gn) = best;
            hit = true;
            stats.events += 1;
        }
        let used = tn - t;
        t = tn;
        y = yn;
        g = gn;
        stats.accepted += 1;
        if !observe(t, &y, hit) {
            return Ok((t, y, Stop::Observer, stats));
        }
        let fac = if en > 0.0 {
            (0.9 * en.powf(-0.2)).clamp(0.2, 5.0)
        } else {
            5.0
        };
        h = if hit { used.max(o.h0) } else { h * fac };
    }
    Ok((t, y, Stop::End, stats))
}
