//! Settings and their validation, once for every stage and every file: what a
//! value may be ([`Allowed`]), the check of a value against it ([`check`]),
//! the error of a refused value ([`SettingError`]) and the trait every
//! settings type implements ([`Validate`]).
//!
//! A [`SettingError`] says where the setting lives (its `section` and `key`: the
//! table and key of a problem file, or the stage's settings), the value as given
//! and what is allowed, so a reader can point at the key's line and column
//! from the error itself. Bottom layer: it depends on nothing else in the crate.
//!
//! ```
//! use dockcal::settings::{check, Allowed, SettingError, Validate};
//! struct Pump { rate: f64, stages: usize }
//! impl Validate for Pump {
//!     fn validate(&self) -> Result<(), SettingError> {
//!         check("pump", "rate", self.rate, Allowed::Positive)?;
//!         check("pump", "stages", self.stages, Allowed::Closed(1.0, 8.0))
//!     }
//! }
//! let e = Pump { rate: 2.0, stages: 9 }.validate().unwrap_err();
//! assert_eq!((e.section, e.key.as_str()), ("pump", "stages"));
//! assert_eq!(e.to_string(), "pump.stages = 9 must be within [1, 8]");
//! ```

use std::fmt;

/// How many values a list holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Length {
    /// Exactly this many.
    Exactly(usize),
    /// This many or more.
    AtLeast(usize),
}

impl Length {
    fn admits(self, n: usize) -> bool {
        match self {
            Length::Exactly(k) => n == k,
            Length::AtLeast(k) => n >= k,
        }
    }
}

impl fmt::Display for Length {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (word, k) = match self {
            Length::Exactly(k) => ("", k),
            Length::AtLeast(k) => ("at least ", k),
        };
        let s = if *k == 1 { "" } else { "s" };
        write!(f, "{word}{k} value{s}")
    }
}

/// What a setting's value may be. Every number must be finite as well.
///
/// ```
/// use dockcal::settings::{Allowed, Length};
/// assert_eq!(Allowed::OpenClosed(0.0, 3600.0).to_string(), "within (0, 3600]");
/// assert_eq!(Allowed::Closed(1e-13, 1e-3).to_string(), "within [1e-13, 0.001]");
/// let each = &Allowed::Closed(-5.0, 5.0);
/// assert_eq!(
///     Allowed::List(Length::Exactly(3), each).to_string(),
///     "a list of 3 values, each within [-5, 5]"
/// );
/// assert!(Allowed::List(Length::Exactly(3), each).admits(&[0.5, 0.5, 0.0].into()));
/// assert!(!Allowed::List(Length::Exactly(3), each).admits(&[0.5, 0.5, 0.0, 1.0].into()));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Allowed {
    /// An integer of at least this (a count).
    AtLeast(u64),
    /// Any finite number.
    Finite,
    /// A finite number above zero.
    Positive,
    /// A finite number above this.
    Above(f64),
    /// A number in `[lo, hi]`.
    Closed(f64, f64),
    /// A number in `(lo, hi)`.
    Open(f64, f64),
    /// A number in `(lo, hi]`.
    OpenClosed(f64, f64),
    /// A number in `[lo, hi)`.
    ClosedOpen(f64, f64),
    /// One of these names.
    OneOf(&'static [&'static str]),
    /// A list of numbers of this length, each allowed by the inner description.
    List(Length, &'static Allowed),
    /// An interval `[lo, hi]` with lo < hi, each end allowed by the inner description.
    Interval(&'static Allowed),
    /// An interval `[lo, hi]` containing `[a, b]`.
    Containing(f64, f64),
}

impl Allowed {
    /// Whether `value` is allowed.
    ///
    /// ```
    /// use dockcal::settings::Allowed;
    /// assert!(Allowed::Open(0.0, 1.0).admits(&0.5.into()));
    /// assert!(!Allowed::Open(0.0, 1.0).admits(&1.0.into()));
    /// assert!(!Allowed::Positive.admits(&f64::INFINITY.into()));
    /// assert!(Allowed::AtLeast(2).admits(&2usize.into()));
    /// assert!(Allowed::OneOf(&["rig", "instrument"]).admits(&"rig".into()));
    /// ```
    pub fn admits(&self, value: &Value) -> bool {
        match (self, value) {
            (Allowed::OneOf(names), Value::Text(t)) => names.contains(&t.as_str()),
            (Allowed::List(len, each), Value::List(v)) => {
                len.admits(v.len()) && v.iter().all(|x| each.admits_number(*x))
            }
            (Allowed::Interval(each), Value::List(v)) => {
                matches!(v[..], [lo, hi] if lo < hi && each.admits_number(lo) && each.admits_number(hi))
            }
            (Allowed::Containing(a, b), Value::List(v)) => {
                matches!(v[..], [lo, hi] if lo.is_finite() && hi.is_finite() && lo <= *a && hi >= *b)
            }
            (Allowed::AtLeast(n), Value::Integer(i)) => *i >= i128::from(*n),
            (Allowed::AtLeast(n), Value::Number(x)) => x.fract() == 0.0 && *x >= *n as f64,
            (_, Value::Integer(i)) => self.admits_number(*i as f64),
            (_, Value::Number(x)) => self.admits_number(*x),
            _ => false,
        }
    }

    /// Whether a number is allowed (false for descriptions of names and lists).
    fn admits_number(&self, x: f64) -> bool {
        x.is_finite()
            && match *self {
                Allowed::AtLeast(n) => x.fract() == 0.0 && x >= n as f64,
                Allowed::Finite => true,
                Allowed::Positive => x > 0.0,
                Allowed::Above(a) => x > a,
                Allowed::Closed(a, b) => a <= x && x <= b,
                Allowed::Open(a, b) => a < x && x < b,
                Allowed::OpenClosed(a, b) => a < x && x <= b,
                Allowed::ClosedOpen(a, b) => a <= x && x < b,
                Allowed::OneOf(_)
                | Allowed::List(..)
                | Allowed::Interval(_)
                | Allowed::Containing(..) => false,
            }
    }
}

impl fmt::Display for Allowed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Allowed::AtLeast(k) => write!(f, "at least {k}"),
            Allowed::Finite => f.write_str("a finite number"),
            Allowed::Positive => f.write_str("positive and finite"),
            Allowed::Above(a) => write!(f, "above {}", num(a)),
            Allowed::Closed(a, b) => write!(f, "within [{}, {}]", num(a), num(b)),
            Allowed::Open(a, b) => write!(f, "within ({}, {})", num(a), num(b)),
            Allowed::OpenClosed(a, b) => write!(f, "within ({}, {}]", num(a), num(b)),
            Allowed::ClosedOpen(a, b) => write!(f, "within [{}, {})", num(a), num(b)),
            Allowed::OneOf(names) => write!(f, "one of {}", names.join(", ")),
            Allowed::List(len, each) => write!(f, "a list of {len}, each {each}"),
            Allowed::Interval(each) => {
                write!(f, "an interval [lo, hi] with lo < hi, each {each}")
            }
            Allowed::Containing(a, b) => write!(
                f,
                "an interval [lo, hi] containing [{}, {}]",
                num(a),
                num(b)
            ),
        }
    }
}

/// A number as a person writes it: plain for ordinary sizes, else in exponent form.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A setting's value as it was given.
///
/// ```
/// use dockcal::settings::Value;
/// assert_eq!(Value::from(1e308).to_string(), "1e308");
/// assert_eq!(Value::from(usize::MAX).to_string(), "18446744073709551615");
/// assert_eq!(Value::from([1.0, 0.5]).to_string(), "[1, 0.5]");
/// assert_eq!(Value::from("cube").to_string(), "\"cube\"");
/// ```
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A number.
    Number(f64),
    /// An integer (a count).
    Integer(i128),
    /// A list of numbers.
    List(Vec<f64>),
    /// A name.
    Text(String),
}

/// The most characters of a name a message echoes.
const ECHO_CHARS: usize = 80;

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Number(x) => f.write_str(&num(*x)),
            Value::Integer(i) => write!(f, "{i}"),
            Value::List(v) => {
                let items: Vec<String> = v.iter().map(|x| num(*x)).collect();
                write!(f, "[{}]", items.join(", "))
            }
            Value::Text(t) if t.chars().count() > ECHO_CHARS => {
                let head: String = t.chars().take(ECHO_CHARS).collect();
                write!(f, "\"{head}…\"")
            }
            Value::Text(t) => write!(f, "\"{t}\""),
        }
    }
}

impl From<f64> for Value {
    fn from(x: f64) -> Self {
        Value::Number(x)
    }
}

macro_rules! integer_value {
    ($($t:ty),+) => {$(
        impl From<$t> for Value {
            fn from(i: $t) -> Self {
                Value::Integer(i as i128)
            }
        }
    )+};
}
integer_value!(u32, u64, usize, i64);

impl<const N: usize> From<[f64; N]> for Value {
    fn from(v: [f64; N]) -> Self {
        Value::List(v.to_vec())
    }
}

impl From<&[f64]> for Value {
    fn from(v: &[f64]) -> Self {
        Value::List(v.to_vec())
    }
}

impl From<Vec<f64>> for Value {
    fn from(v: Vec<f64>) -> Self {
        Value::List(v)
    }
}

impl From<&str> for Value {
    fn from(t: &str) -> Self {
        Value::Text(t.to_string())
    }
}

/// A setting refused: where it lives, its value, what is allowed and, optionally, why.
///
/// ```
/// use dockcal::settings::{check_because, Allowed};
/// let e = check_because("capture", "rtol", -1.0, Allowed::Closed(1e-13, 1e-3), "the integrator's reach")
///     .unwrap_err();
/// assert_eq!(e.allowed, Allowed::Closed(1e-13, 1e-3));
/// assert_eq!(e.to_string(), "capture.rtol = -1 must be within [1e-13, 0.001] (the integrator's reach)");
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct SettingError {
    /// Where the setting lives: a problem file's table (`compensation`, `contact.hertz`)
    /// or the stage's settings (`calibration`).
    pub section: &'static str,
    /// The setting's key in its section (`grid_spacing_deg`, `lm.step_tol`).
    pub key: String,
    /// The value as given.
    pub value: Value,
    /// What the value may be.
    pub allowed: Allowed,
    /// Why the range is what it is, or what the value means.
    pub reason: Option<&'static str>,
}

impl fmt::Display for SettingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.section.is_empty() {
            write!(f, "{}.", self.section)?;
        }
        write!(f, "{} = {} must be {}", self.key, self.value, self.allowed)?;
        if let Some(r) = &self.reason {
            write!(f, " ({r})")?;
        }
        Ok(())
    }
}

/// Checks a setting's value against what it may be.
///
/// ```
/// use dockcal::settings::{check, Allowed};
/// assert!(check("plan", "tolerance", 1e-4, Allowed::OpenClosed(0.0, 1.0)).is_ok());
/// let e = check("plan", "tolerance", 0.0, Allowed::OpenClosed(0.0, 1.0)).unwrap_err();
/// assert_eq!(e.to_string(), "plan.tolerance = 0 must be within (0, 1]");
/// ```
pub fn check(
    section: &'static str,
    key: &str,
    value: impl Into<Value>,
    allowed: Allowed,
) -> Result<(), SettingError> {
    let value = value.into();
    if allowed.admits(&value) {
        return Ok(());
    }
    Err(SettingError {
        section,
        key: key.to_string(),
        value,
        allowed,
        reason: None,
    })
}

/// [`check`], with the reason the range is what it is.
///
/// ```
/// use dockcal::settings::{check_because, Allowed};
/// let e = check_because("compensation", "max_iterations", 0usize, Allowed::Closed(1.0, 1000.0), "each iteration is a solve");
/// assert_eq!(e.unwrap_err().reason, Some("each iteration is a solve"));
/// ```
pub fn check_because(
    section: &'static str,
    key: &str,
    value: impl Into<Value>,
    allowed: Allowed,
    reason: &'static str,
) -> Result<(), SettingError> {
    check(section, key, value, allowed).map_err(|mut e| {
        e.reason = Some(reason);
        e
    })
}

/// A settings type: one validation, returning the first setting refused.
pub trait Validate {
    /// Checks every setting.
    ///
    /// ```
    /// use dockcal::settings::Validate;
    /// assert!(dockcal::plan::PlanSettings::default().validate().is_ok());
    /// ```
    fn validate(&self) -> Result<(), SettingError>;
}

/// Deserializes a list of exactly `N` numbers, refusing any other length (serde's
/// arrays would drop extra values of some formats silently); for
/// `#[serde(deserialize_with = "crate::settings::exact_list")]`.
///
/// ```
/// #[derive(serde::Deserialize)]
/// struct S { #[serde(deserialize_with = "dockcal::settings::exact_list")] w: [f64; 3] }
/// assert!(toml::from_str::<S>("w = [1.0, 2.0, 3.0]").is_ok());
/// let e = toml::from_str::<S>("w = [1.0, 2.0, 3.0, 4.0]").err().unwrap();
/// assert!(e.message().contains("invalid length 4, expected a list of 3 values"), "{e}");
/// ```
pub fn exact_list<'de, D, const N: usize>(d: D) -> Result<[f64; N], D::Error>
where
    D: serde::Deserializer<'de>,
{
    let v = <Vec<f64> as serde::Deserialize>::deserialize(d)?;
    let n = v.len();
    v.try_into().map_err(|_| {
        serde::de::Error::invalid_length(n, &format!("a list of {}", Length::Exactly(N)).as_str())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_description_admits_its_edges_as_written() {
        use Allowed::*;
        let cases: &[(Allowed, f64, bool)] = &[
            (Closed(1.0, 3.0), 1.0, true),
            (Closed(1.0, 3.0), 3.0, true),
            (Closed(1.0, 3.0), 3.0 + 1e-12, false),
            (Open(0.0, 1.0), 0.0, false),
            (Open(0.0, 1.0), 1e-300, true),
            (OpenClosed(0.0, 3600.0), 3600.0, true),
            (OpenClosed(0.0, 3600.0), 0.0, false),
            (ClosedOpen(0.0, 0.5), 0.0, true),
            (ClosedOpen(0.0, 0.5), 0.5, false),
            (Above(1.0), 1.0, false),
            (Above(1.0), 1.0 + 1e-12, true),
            (Positive, 0.0, false),
            (Positive, f64::MIN_POSITIVE, true),
            (Finite, f64::NAN, false),
            (Finite, -1e300, true),
            (AtLeast(2), 2.0, true),
            (AtLeast(2), 2.5, false),
            (AtLeast(2), 1.0, false),
        ];
        for (a, x, ok) in cases {
            assert_eq!(a.admits(&Value::Number(*x)), *ok, "{a} {x}");
        }
        for a in [Closed(f64::NEG_INFINITY, f64::INFINITY), Finite, Positive] {
            assert!(!a.admits(&f64::INFINITY.into()) && !a.admits(&f64::NAN.into()));
        }
        assert!(AtLeast(1).admits(&Value::Integer(1)) && !AtLeast(1).admits(&Value::Integer(0)));
        assert!(Closed(2.0, 16.0).admits(&16usize.into()));
        assert!(!Closed(2.0, 16.0).admits(&usize::MAX.into()));
        // A number is not a name, nor a list.
        assert!(!OneOf(&["a"]).admits(&1.0.into()) && !Positive.admits(&vec![1.0].into()));
    }

    #[test]
    fn lists_and_intervals_check_length_order_and_every_value() {
        use Allowed::*;
        let noise = List(Length::Exactly(3), &OpenClosed(0.0, 3600.0));
        assert!(noise.admits(&[1.0, 2.0, 3.0].into()));
        assert!(!noise.admits(&[1.0, 2.0].into()));
        assert!(!noise.admits(&[1.0, 2.0, 3.0, 4.0].into()));
        assert!(!noise.admits(&[1.0, 0.0, 3.0].into()));
        let groups = List(Length::AtLeast(1), &Open(-90.0, 90.0));
        assert!(!groups.admits(&Vec::<f64>::new().into()));
        assert!(groups.admits(&[-89.0].into()));
        let iv = Interval(&Open(-90.0, 90.0));
        assert!(iv.admits(&[0.0, 10.0].into()));
        assert!(!iv.admits(&[10.0, 0.0].into()) && !iv.admits(&[0.0, 90.0].into()));
        assert!(!iv.admits(&[0.0, 1.0, 2.0].into()));
        let c = Containing(0.0, 10.0);
        assert!(c.admits(&[-0.5, 10.0].into()) && !c.admits(&[0.5, 10.5].into()));
        assert!(!c.admits(&[f64::NEG_INFINITY, 10.0].into()));
        assert_eq!(
            groups.to_string(),
            "a list of at least 1 value, each within (-90, 90)"
        );
        assert_eq!(c.to_string(), "an interval [lo, hi] containing [0, 10]");
    }

    #[test]
    fn numbers_print_plain_or_in_exponent_form() {
        for (x, s) in [
            (0.0, "0"),
            (-0.5, "-0.5"),
            (1e-4, "0.0001"),
            (9.5e-5, "9.5e-5"),
            (999999.0, "999999"),
            (1e6, "1e6"),
            (f64::NAN, "NaN"),
            (f64::INFINITY, "inf"),
        ] {
            assert_eq!(Value::from(x).to_string(), s);
        }
        let long = "x".repeat(200);
        assert_eq!(
            Value::from(long.as_str()).to_string().chars().count(),
            ECHO_CHARS + 3
        );
    }

    #[test]
    fn an_error_is_small_enough_to_return_by_value() {
        // Clippy's `result_large_err` bound: every stage returns it, or wraps it.
        assert!(std::mem::size_of::<SettingError>() < 128);
    }

    #[test]
    fn an_error_without_a_section_names_the_key_alone() {
        let mut e = check("s", "k", 0.0, Allowed::Positive).unwrap_err();
        e.section = "";
        assert_eq!(e.to_string(), "k = 0 must be positive and finite");
    }
}
