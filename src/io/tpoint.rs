//! TPOINT pointing-observation files (the `.dat` "INDAT" format) read into typed values.
//!
//! A file is, in order: caption lines (free text, or `!` comments), option lines
//! (`:EQUAT` or `:ALTAZ` for the mount, `:NODA`, `:ALLSKY`), one site line
//! (latitude `±d m s`, date `yyyy mm dd`, then optionally temperature °C,
//! pressure hPa, height m, relative humidity 0–1, wavelength µm, lapse rate K/m),
//! then one observation per line:
//!
//! ```text
//! catalogue RA h m s   catalogue Dec ±d m s   telescope RA h m s   telescope Dec ±d m s   sidereal time h m.m
//! ```
//!
//! On an `:ALTAZ` mount the telescope's pair is read as its azimuth and elevation
//! (`d m s` each): a layout no real file here confirms. A German equatorial mount's flipped side ("pier west", through the pole) is
//! written with a telescope Dec beyond ±90° and its RA 12 h from the sky's: see
//! [`Observation::observed`]. The conventions are those of `celestial-pointing`
//! 0.1.1-alpha.2's parser, against which `tests/data/tpoint/peer-parse.json` checks
//! this reader observation by observation (`tests/data/tpoint/SOURCE.md`).
//!
//! Stricter than that parser: a mount option is required, unknown options, extra
//! fields and out-of-range values are refused rather than guessed at.
//!
//! Everything inside is in radians. A malformed file is refused with its line, the
//! column of the field and what was expected.

use std::f64::consts::{PI, TAU};
use std::path::{Path, PathBuf};

/// What went wrong reading a TPOINT file.
#[derive(Debug, thiserror::Error)]
pub enum TpointError {
    /// The file could not be read, or is not UTF-8 text.
    #[error(transparent)]
    Read(#[from] super::IoError),
    /// A line has fewer fields than its kind needs.
    #[error(
        "{path}:{line}: truncated {what}: {found} fields where {expected} are needed ({layout})"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// Which kind of line.
        what: &'static str,
        /// Fields found.
        found: usize,
        /// Fields needed.
        expected: usize,
        /// The fields expected, in order.
        layout: &'static str,
    },
    /// A line has more fields than its kind allows.
    #[error(
        "{path}:{line}:{column}: unexpected field `{text}` after the {expected} fields of a {what}"
    )]
    ExtraField {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column of the first extra field.
        column: usize,
        /// Which kind of line.
        what: &'static str,
        /// The most fields it may have.
        expected: usize,
        /// The extra field.
        text: String,
    },
    /// An option line names no option this reader knows (the mount type among them).
    #[error("{path}:{line}:1: unknown option or mount type `{text}` (expected :EQUAT or :ALTAZ for the mount, or :NODA, :ALLSKY)")]
    UnknownOption {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The line as written.
        text: String,
    },
    /// The header declares no mount type, or two different ones.
    #[error("{path}:{line}: {message}")]
    MountType {
        /// The file.
        path: PathBuf,
        /// 1-based line (the site line, or the second mount option).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A field is not a number.
    #[error("{path}:{line}:{column}: {field}: `{text}` is not a number")]
    NotANumber {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column of the field.
        column: usize,
        /// The field's name.
        field: &'static str,
        /// The field as written.
        text: String,
    },
    /// A field is a number outside its range.
    #[error("{path}:{line}:{column}: {field}: {text} is out of range (expected {expected})")]
    OutOfRange {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column of the field.
        column: usize,
        /// The field's name.
        field: &'static str,
        /// The field as written.
        text: String,
        /// The range expected.
        expected: &'static str,
    },
    /// The file has no site line, or no observation after it.
    #[error("{path}:{line}: {message}")]
    Missing {
        /// The file.
        path: PathBuf,
        /// 1-based line (the last line of the file).
        line: usize,
        /// What is missing.
        message: &'static str,
    },
}

/// The kind of mount, from the header's `:EQUAT` or `:ALTAZ`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MountKind {
    /// Hour-angle and declination axes (`:EQUAT`; German or fork).
    Equatorial,
    /// Azimuth and elevation axes (`:ALTAZ`).
    Altaz,
}

/// The side of the pier of a German equatorial mount, as the file encodes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PierSide {
    /// Telescope Dec within ±90° (`celestial-pointing`'s `PierSide::East`, sign +1).
    East,
    /// Telescope Dec beyond ±90°: the flipped, through-the-pole side
    /// (`celestial-pointing`'s `PierSide::West`, sign −1).
    West,
}

/// The header's other options (`:NODA`, `:ALLSKY`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TpointOption {
    /// `:NODA`.
    NoDa,
    /// `:ALLSKY`.
    AllSky,
}

/// The site line: latitude, date, and the meteorological data where given.
#[derive(Debug, Clone, PartialEq)]
pub struct Site {
    /// Geodetic latitude (rad).
    pub latitude: f64,
    /// Year, month, day of the observations.
    pub date: (i32, u32, u32),
    /// Temperature (°C).
    pub temperature_c: Option<f64>,
    /// Pressure (hPa).
    pub pressure_hpa: Option<f64>,
    /// Height above sea level (m).
    pub elevation_m: Option<f64>,
    /// Relative humidity (0–1).
    pub humidity: Option<f64>,
    /// Effective wavelength (µm).
    pub wavelength_um: Option<f64>,
    /// Tropospheric lapse rate (K/m).
    pub lapse_rate_k_per_m: Option<f64>,
}

/// Where the telescope's encoders said it pointed, as written in the file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MountPosition {
    /// An equatorial mount: RA in [0, 2π) and Dec in [−π, π] (rad); beyond ±π/2 is the
    /// flipped pier side.
    Equatorial {
        /// Telescope RA (rad).
        ra: f64,
        /// Telescope Dec as written (rad), possibly beyond ±π/2.
        dec: f64,
    },
    /// An altazimuth mount: azimuth in [0, 2π) and elevation in [−π/2, π/2] (rad).
    Altaz {
        /// Telescope azimuth (rad).
        az: f64,
        /// Telescope elevation (rad).
        el: f64,
    },
}

/// One observation: a star's catalogue place, where the telescope said it pointed,
/// and the sidereal time.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// 1-based line in the file.
    pub line: usize,
    /// Catalogue RA (rad, [0, 2π)).
    pub catalogue_ra: f64,
    /// Catalogue Dec (rad, [−π/2, π/2]).
    pub catalogue_dec: f64,
    /// The telescope's position as written.
    pub telescope: MountPosition,
    /// Local sidereal time (rad, [0, 2π)).
    pub sidereal_time: f64,
}

impl Observation {
    /// The pier side of an equatorial observation (`None` on an altazimuth mount).
    ///
    /// ```
    /// use dockcal::io::tpoint::{parse_tpoint, PierSide};
    /// let text = ":EQUAT\n+39 00 26 2024 7 14\n01 00 00 +10 00 00 01 00 10 +10 00 05 02 00.0\n";
    /// let f = parse_tpoint(std::path::Path::new("t.dat"), text).unwrap();
    /// assert_eq!(f.observations[0].pier_side(), Some(PierSide::East));
    /// ```
    pub fn pier_side(&self) -> Option<PierSide> {
        match self.telescope {
            MountPosition::Equatorial { dec, .. } if dec.abs() > PI / 2.0 => Some(PierSide::West),
            MountPosition::Equatorial { .. } => Some(PierSide::East),
            MountPosition::Altaz { .. } => None,
        }
    }

    /// The observed sky place (RA, Dec) of an equatorial observation, rad: on the
    /// flipped side Dec = sign·(π − |Dec|) and RA + π, wrapped to [0, 2π).
    ///
    /// ```
    /// use dockcal::io::tpoint::{parse_tpoint, PierSide};
    /// let text = ":EQUAT\n+39 00 26 2024 7 14\n21 43 18.446 +72 29 08.368 09 28 59.9527 +109 20 06.469 16 23.130\n";
    /// let f = parse_tpoint(std::path::Path::new("t.dat"), text).unwrap();
    /// let o = &f.observations[0];
    /// assert_eq!(o.pier_side(), Some(PierSide::West));
    /// let (ra, dec) = o.observed().unwrap();
    /// let dec_deg = 180.0 - (109.0 + 20.0 / 60.0 + 6.469 / 3600.0);
    /// assert!((dec.to_degrees() - dec_deg).abs() < 1e-12);
    /// assert!((ra.to_degrees() / 15.0 - (21.0 + 28.0 / 60.0 + 59.9527 / 3600.0)).abs() < 1e-12);
    /// ```
    pub fn observed(&self) -> Option<(f64, f64)> {
        match self.telescope {
            MountPosition::Equatorial { ra, dec } if dec.abs() > PI / 2.0 => {
                Some(((ra + PI).rem_euclid(TAU), dec.signum() * (PI - dec.abs())))
            }
            MountPosition::Equatorial { ra, dec } => Some((ra, dec)),
            MountPosition::Altaz { .. } => None,
        }
    }

    /// The catalogue hour angle, sidereal time − RA, wrapped to [−π, π) (rad).
    ///
    /// ```
    /// use dockcal::io::tpoint::parse_tpoint;
    /// let text = ":EQUAT\n+39 00 26 2024 7 14\n23 00 00 +10 00 00 23 00 10 +10 00 05 01 00.0\n";
    /// let f = parse_tpoint(std::path::Path::new("t.dat"), text).unwrap();
    /// // 1 h − 23 h = −22 h, wrapped to +2 h.
    /// assert!((f.observations[0].catalogue_ha().to_degrees() - 30.0).abs() < 1e-12);
    /// ```
    pub fn catalogue_ha(&self) -> f64 {
        wrap_pi(self.sidereal_time - self.catalogue_ra)
    }
}

/// `x` wrapped to [−π, π).
fn wrap_pi(x: f64) -> f64 {
    (x + PI).rem_euclid(TAU) - PI
}

/// A TPOINT file: its caption, mount kind, options, site and observations.
#[derive(Debug, Clone, PartialEq)]
pub struct TpointFile {
    /// Caption and `!` comment lines before the site line, as written.
    pub header: Vec<String>,
    /// The mount kind.
    pub mount: MountKind,
    /// The other options, in order.
    pub options: Vec<TpointOption>,
    /// The site line.
    pub site: Site,
    /// The observations, in file order (at least one).
    pub observations: Vec<Observation>,
}

/// Reads a TPOINT file ([`parse_tpoint`] of its text).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("m.dat");
/// std::fs::write(&p, "Mount\n:EQUAT\n+39 00 26 2024 7 14\n01 00 00 +10 00 00 01 00 10 +10 00 05 02 00.0\n").unwrap();
/// let f = dockcal::io::tpoint::read_tpoint(&p).unwrap();
/// assert_eq!(f.observations.len(), 1);
/// ```
pub fn read_tpoint(path: &Path) -> Result<TpointFile, TpointError> {
    let text = super::read_text(path)?;
    parse_tpoint(path, &text)
}

/// A line split into fields, each with its 1-based column.
struct Fields<'a> {
    path: &'a Path,
    line: usize,
    items: Vec<(usize, &'a str)>,
}

fn split_fields<'a>(path: &'a Path, line: usize, text: &'a str) -> Fields<'a> {
    let mut items = Vec::new();
    let mut start = None;
    for (col, (i, c)) in text.char_indices().enumerate() {
        match (c.is_whitespace(), start) {
            (false, None) => start = Some((col + 1, i)),
            (true, Some((c0, i0))) => {
                items.push((c0, &text[i0..i]));
                start = None;
            }
            _ => {}
        }
    }
    if let Some((c0, i0)) = start {
        items.push((c0, &text[i0..]));
    }
    Fields { path, line, items }
}

/// How a number must look and where it must lie.
struct Spec {
    name: &'static str,
    lo: f64,
    hi: f64,
    hi_open: bool,
    expected: &'static str,
}

const fn spec(name: &'static str, lo: f64, hi: f64, hi_open: bool, expected: &'static str) -> Spec {
    Spec {
        name,
        lo,
        hi,
        hi_open,
        expected,
    }
}

impl Fields<'_> {
    fn need(
        &self,
        what: &'static str,
        min: usize,
        max: usize,
        layout: &'static str,
    ) -> Result<(), TpointError> {
        if self.items.len() < min {
            return Err(TpointError::Truncated {
                path: self.path.to_path_buf(),
                line: self.line,
                what,
                found: self.items.len(),
                expected: min,
                layout,
            });
        }
        if let Some(&(column, text)) = self.items.get(max) {
            return Err(TpointError::ExtraField {
                path: self.path.to_path_buf(),
                line: self.line,
                column,
                what,
                expected: max,
                text: super::echo(text),
            });
        }
        Ok(())
    }

    /// Field `i` as a finite number within `s`'s range.
    fn number(&self, i: usize, s: &Spec) -> Result<f64, TpointError> {
        let (column, text) = self.items[i];
        let v = match text.parse::<f64>() {
            Ok(v) if v.is_finite() => v,
            _ => {
                return Err(TpointError::NotANumber {
                    path: self.path.to_path_buf(),
                    line: self.line,
                    column,
                    field: s.name,
                    text: super::echo(text),
                });
            }
        };
        let above = if s.hi_open { v >= s.hi } else { v > s.hi };
        if v < s.lo || above {
            return Err(self.out_of_range(i, s.name, s.expected));
        }
        Ok(v)
    }

    fn out_of_range(&self, i: usize, field: &'static str, expected: &'static str) -> TpointError {
        let (column, text) = self.items[i];
        TpointError::OutOfRange {
            path: self.path.to_path_buf(),
            line: self.line,
            column,
            field,
            text: super::echo(text),
            expected,
        }
    }

    /// Fields `i..i+3` as `±d m s` (or `h m s`): the whole value in the unit of
    /// the first field, its sign from the first field (so `-00 30 00` is negative),
    /// refused beyond `max`.
    fn sexagesimal(
        &self,
        i: usize,
        first: &Spec,
        max: f64,
        max_open: bool,
    ) -> Result<f64, TpointError> {
        let d = self.number(i, first)?;
        let m = self.number(i + 1, &spec("minutes", 0.0, 60.0, true, "0 to < 60"))?;
        let s = self.number(i + 2, &spec("seconds", 0.0, 60.0, true, "0 to < 60"))?;
        let negative = self.items[i].1.starts_with('-');
        let v = d.abs() + m / 60.0 + s / 3600.0;
        if v > max || (max_open && v >= max) {
            return Err(self.out_of_range(i, first.name, first.expected));
        }
        Ok(if negative { -v } else { v })
    }
}

const OBS_LAYOUT: &str = "catalogue RA h m s, catalogue Dec d m s, telescope RA h m s (Az d m s), telescope Dec d m s (El d m s), sidereal time h m";
const SITE_LAYOUT: &str =
    "latitude d m s, year month day, then optionally T P height humidity wavelength lapse rate";

const RA_H: Spec = spec("RA hours", 0.0, 24.0, true, "0 to < 24 h");
const CAT_DEC: Spec = spec("catalogue Dec degrees", -90.0, 90.0, false, "-90 to 90 deg");
const TEL_DEC: Spec = spec(
    "telescope Dec degrees",
    -180.0,
    180.0,
    false,
    "-180 to 180 deg (beyond 90: the flipped pier side)",
);
const AZ: Spec = spec("azimuth degrees", 0.0, 360.0, true, "0 to < 360 deg");
const EL: Spec = spec("elevation degrees", -90.0, 90.0, false, "-90 to 90 deg");
const LST_H: Spec = spec("sidereal time hours", 0.0, 24.0, true, "0 to < 24 h");
const LST_M: Spec = spec("sidereal time minutes", 0.0, 60.0, true, "0 to < 60");

fn hours(h: f64) -> f64 {
    (h * 15.0).to_radians()
}

fn parse_observation(f: &Fields<'_>, mount: MountKind) -> Result<Observation, TpointError> {
    f.need("observation line", 14, 14, OBS_LAYOUT)?;
    let catalogue_ra = hours(f.sexagesimal(0, &RA_H, 24.0, true)?);
    let catalogue_dec = f.sexagesimal(3, &CAT_DEC, 90.0, false)?.to_radians();
    let telescope = match mount {
        MountKind::Equatorial => MountPosition::Equatorial {
            ra: hours(f.sexagesimal(6, &RA_H, 24.0, true)?),
            dec: f.sexagesimal(9, &TEL_DEC, 180.0, false)?.to_radians(),
        },
        MountKind::Altaz => MountPosition::Altaz {
            az: f.sexagesimal(6, &AZ, 360.0, true)?.to_radians(),
            el: f.sexagesimal(9, &EL, 90.0, false)?.to_radians(),
        },
    };
    let h = f.number(12, &LST_H)?;
    let m = f.number(13, &LST_M)?;
    Ok(Observation {
        line: f.line,
        catalogue_ra,
        catalogue_dec,
        telescope,
        sidereal_time: hours(h + m / 60.0),
    })
}

fn parse_site(f: &Fields<'_>) -> Result<Site, TpointError> {
    f.need("site line", 6, 12, SITE_LAYOUT)?;
    let lat = f.sexagesimal(
        0,
        &spec("latitude degrees", -90.0, 90.0, false, "-90 to 90 deg"),
        90.0,
        false,
    )?;
    let year = f.number(
        3,
        &spec("year", 1000.0, 9999.0, false, "a year 1000 to 9999"),
    )?;
    let month = f.number(4, &spec("month", 1.0, 12.0, false, "1 to 12"))?;
    let day = f.number(5, &spec("day", 1.0, 31.0, false, "1 to 31"))?;
    for (i, v, name) in [(3, year, "year"), (4, month, "month"), (5, day, "day")] {
        if v.fract() != 0.0 {
            return Err(f.out_of_range(i, name, "a whole number"));
        }
    }
    let optional = |i: usize, s: Spec| -> Result<Option<f64>, TpointError> {
        if i < f.items.len() {
            f.number(i, &s).map(Some)
        } else {
            Ok(None)
        }
    };
    Ok(Site {
        latitude: lat.to_radians(),
        date: (year as i32, month as u32, day as u32),
        temperature_c: optional(
            6,
            spec("temperature", -100.0, 100.0, false, "-100 to 100 C"),
        )?,
        pressure_hpa: optional(7, spec("pressure", 0.0, 1200.0, false, "0 to 1200 hPa"))?,
        elevation_m: optional(8, spec("height", -500.0, 10000.0, false, "-500 to 10000 m"))?,
        humidity: optional(9, spec("humidity", 0.0, 1.0, false, "0 to 1"))?,
        wavelength_um: optional(10, spec("wavelength", 0.0, 1e6, false, "> 0 um"))?,
        lapse_rate_k_per_m: optional(11, spec("lapse rate", 0.0, 0.1, false, "0 to 0.1 K/m"))?,
    })
}

/// What the header has gathered so far.
#[derive(Default)]
struct Header {
    lines: Vec<String>,
    mount: Option<(MountKind, usize)>,
    options: Vec<TpointOption>,
}

impl Header {
    fn option(&mut self, path: &Path, line: usize, text: &str) -> Result<(), TpointError> {
        let word = text.trim_start_matches(':').trim().to_ascii_uppercase();
        let mount = match word.as_str() {
            "EQUAT" => MountKind::Equatorial,
            "ALTAZ" => MountKind::Altaz,
            "NODA" | "ALLSKY" => {
                let o = if word == "NODA" {
                    TpointOption::NoDa
                } else {
                    TpointOption::AllSky
                };
                self.options.push(o);
                return Ok(());
            }
            _ => {
                return Err(TpointError::UnknownOption {
                    path: path.to_path_buf(),
                    line,
                    text: super::echo(text),
                });
            }
        };
        match self.mount {
            Some((m, first)) if m != mount => Err(TpointError::MountType {
                path: path.to_path_buf(),
                line,
                message: format!("a second mount type contradicts line {first}'s"),
            }),
            _ => {
                self.mount = Some((mount, line));
                Ok(())
            }
        }
    }
}

/// Parses the text of a TPOINT file (`path` names it in errors).
///
/// ```
/// use dockcal::io::tpoint::{parse_tpoint, MountKind};
/// let p = std::path::Path::new("m.dat");
/// let t = "Mount\n:NODA\n:EQUAT\n+39 00 26 2024 7 14 29.2 987 231.65 0.94 0.55 0.0065\n\
///          01 00 00 +10 00 00 01 00 10 +10 00 05 02 00.0\n";
/// let f = parse_tpoint(p, t).unwrap();
/// assert_eq!(f.mount, MountKind::Equatorial);
/// assert_eq!(f.site.pressure_hpa, Some(987.0));
/// let e = parse_tpoint(p, ":EQUAT\n+39 00 26 2024 7 14\n01 00 00 +10 00 00 01 00 10\n").unwrap_err();
/// assert!(e.to_string().starts_with("m.dat:3: truncated observation line: 9 fields where 14"));
/// ```
pub fn parse_tpoint(path: &Path, text: &str) -> Result<TpointFile, TpointError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut header = Header::default();
    let mut site: Option<(Site, MountKind)> = None;
    let mut observations = Vec::new();
    let mut last = 0;
    for (k, raw) in text.split('\n').enumerate() {
        let line = k + 1;
        let body = raw.strip_suffix('\r').unwrap_or(raw);
        let trimmed = body.trim();
        if trimmed.is_empty() {
            continue;
        }
        last = line;
        if let Some((_, mount)) = &site {
            let f = split_fields(path, line, body);
            observations.push(parse_observation(&f, *mount)?);
        } else if trimmed.starts_with(':') {
            header.option(path, line, trimmed)?;
        } else if trimmed.starts_with(['+', '-'])
            || trimmed.starts_with(|c: char| c.is_ascii_digit())
        {
            let s = parse_site(&split_fields(path, line, body))?;
            let Some((mount, _)) = header.mount else {
                return Err(TpointError::MountType {
                    path: path.to_path_buf(),
                    line,
                    message: "no mount type before the site line (expected :EQUAT or :ALTAZ)"
                        .into(),
                });
            };
            site = Some((s, mount));
        } else {
            header.lines.push(trimmed.to_string());
        }
    }
    let Some((site, mount)) = site else {
        return Err(TpointError::Missing {
            path: path.to_path_buf(),
            line: last.max(1),
            message: "no site line (expected `±d m s yyyy mm dd ...` after the header)",
        });
    };
    if observations.is_empty() {
        return Err(TpointError::Missing {
            path: path.to_path_buf(),
            line: last.max(1),
            message: "no observation after the site line",
        });
    }
    Ok(TpointFile {
        header: header.lines,
        mount,
        options: header.options,
        site,
        observations,
    })
}

impl TpointFile {
    /// The observations as rows of a German equatorial mount's pointing log
    /// ([`crate::chain::Chain::german_equatorial`]): commanded = the encoders' joint
    /// angles (HA = sidereal time − telescope RA wrapped to [−π, π), Dec = the telescope
    /// Dec as written, continuous through the pole), measured = the true place (HA =
    /// sidereal time − catalogue RA, catalogue Dec). An `:ALTAZ` file is refused: the
    /// layout of its observation lines is not verified on any real file.
    ///
    /// ```
    /// use dockcal::io::tpoint::parse_tpoint;
    /// let text = ":EQUAT\n+39 00 26 2024 7 14\n21 43 18.446 +72 29 08.368 09 28 59.9527 +109 20 06.469 16 23.130\n";
    /// let f = parse_tpoint(std::path::Path::new("t.dat"), text).unwrap();
    /// let r = &f.pointing_rows(std::path::Path::new("t.dat")).unwrap()[0];
    /// // The flipped side: mechanical HA 12 h from the sky's, Dec beyond 90°.
    /// assert!((r.commanded[1].to_degrees() - 109.33513027777778).abs() < 1e-9);
    /// let sky_ha = r.commanded[0] - std::f64::consts::PI;
    /// assert!((sky_ha - r.measured[0]).abs() < 0.1); // the mount is off by degrees
    /// ```
    pub fn pointing_rows(
        &self,
        path: &Path,
    ) -> Result<Vec<super::chain::PointingRow>, TpointError> {
        if self.mount == MountKind::Altaz {
            return Err(TpointError::MountType {
                path: path.to_path_buf(),
                line: self.observations.first().map_or(1, |o| o.line),
                message: ":ALTAZ files are not imported: the layout of an alt-az observation \
                          line is not verified on any real file (only :EQUAT is)"
                    .into(),
            });
        }
        let rows = self.observations.iter().filter_map(|o| match o.telescope {
            MountPosition::Equatorial { ra, dec } => Some(super::chain::PointingRow {
                line: o.line,
                commanded: vec![wrap_pi(o.sidereal_time - ra), dec],
                measured: [o.catalogue_ha(), o.catalogue_dec],
            }),
            MountPosition::Altaz { .. } => None,
        });
        Ok(rows.collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    fn data(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/tpoint")
            .join(name)
    }

    /// The difference of two angles, wrapped to [−π, π).
    fn dang(a: f64, b: f64) -> f64 {
        wrap_pi(a - b)
    }

    #[test]
    fn both_real_files_parse_with_their_counts() {
        for (name, n, east, west) in [
            ("cgx-l-data.dat", 148, 78, 70),
            ("gem-28.dat", 454, 248, 206),
        ] {
            let f = read_tpoint(&data(name)).unwrap();
            assert_eq!(f.observations.len(), n, "{name}");
            assert_eq!(f.mount, MountKind::Equatorial);
            assert_eq!(f.options, vec![TpointOption::NoDa]);
            assert_eq!(f.header.len(), 2, "{name}: {:?}", f.header);
            assert!(f.header[0].starts_with("!TheSky Version 10.5.0"));
            let sides: Vec<_> = f
                .observations
                .iter()
                .map(|o| o.pier_side().unwrap())
                .collect();
            assert_eq!(sides.iter().filter(|s| **s == PierSide::East).count(), east);
            assert_eq!(sides.iter().filter(|s| **s == PierSide::West).count(), west);
            assert_eq!(f.site.lapse_rate_k_per_m, Some(0.0065));
            // The first observation sits on line 6 in both files.
            assert_eq!(f.observations[0].line, 6);
        }
    }

    /// Every observation as dockcal reads it against the peer crate's parser's reading
    /// (`tests/data/tpoint/peer-parse.json`, written by `benches/pointing-peer`).
    #[test]
    fn every_observation_matches_the_peer_parser() {
        let doc: Value =
            serde_json::from_str(&std::fs::read_to_string(data("peer-parse.json")).unwrap())
                .unwrap();
        let files = doc["files"].as_array().unwrap();
        assert_eq!(files.len(), 2);
        let mut worst: f64 = 0.0;
        for peer in files {
            let name = peer["file"].as_str().unwrap();
            let f = read_tpoint(&data(name)).unwrap();
            let site = &peer["site"];
            assert!((f.site.latitude - site["latitude_rad"].as_f64().unwrap()).abs() < 1e-15);
            assert_eq!(f.site.temperature_c, site["temperature_c"].as_f64());
            assert_eq!(f.site.pressure_hpa, site["pressure_hpa"].as_f64());
            assert_eq!(f.site.humidity, site["humidity"].as_f64());
            let obs = peer["observations"].as_array().unwrap();
            assert_eq!(obs.len(), f.observations.len(), "{name}");
            for (k, (o, p)) in f.observations.iter().zip(obs).enumerate() {
                let g = |key: &str| p[key].as_f64().unwrap();
                let (ra, dec) = o.observed().unwrap();
                let diffs = [
                    dang(o.catalogue_ra, g("catalog_ra_rad")),
                    o.catalogue_dec - g("catalog_dec_rad"),
                    dang(ra, g("observed_ra_rad")),
                    dec - g("observed_dec_rad"),
                    dang(o.sidereal_time, g("lst_rad")),
                    o.catalogue_ha() - g("commanded_ha_rad"),
                ];
                for d in diffs {
                    assert!(d.abs() < 1e-12, "{name} observation {k}: {diffs:?}");
                    worst = worst.max(d.abs());
                }
                let side = match o.pier_side().unwrap() {
                    PierSide::East => "east",
                    PierSide::West => "west",
                };
                assert_eq!(
                    side,
                    p["pier_side"].as_str().unwrap(),
                    "{name} observation {k}"
                );
            }
        }
        assert!(worst < 1e-12, "largest difference {worst:e} rad");
    }

    const GOOD: &str = "Cap\n:EQUAT\n+39 00 26 2024 7 14\n\
        01 00 00 +10 00 00 01 00 10 +10 00 05 02 00.0\n\
        02 00 00 -00 30 00 14 00 10 -179 29 55 02 01.5\n";

    fn err(text: &str) -> String {
        parse_tpoint(Path::new("m.dat"), text)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_good_file_reads_its_values() {
        let f = parse_tpoint(Path::new("m.dat"), GOOD).unwrap();
        let o = &f.observations[1];
        assert_eq!(o.line, 5);
        // `-00 30 00` is negative though its degrees are zero.
        assert!((o.catalogue_dec.to_degrees() + 0.5).abs() < 1e-13);
        // Telescope Dec -179 29 55: the flipped side, sky Dec -(180 - 179.4986...) deg.
        assert_eq!(o.pier_side(), Some(PierSide::West));
        let (ra, dec) = o.observed().unwrap();
        let want = -(180.0 - (179.0 + 29.0 / 60.0 + 55.0 / 3600.0));
        assert!((dec.to_degrees() - want).abs() < 1e-12);
        assert!((ra.to_degrees() / 15.0 - (2.0 + 10.0 / 3600.0)).abs() < 1e-12);
        assert!((o.sidereal_time.to_degrees() / 15.0 - (2.0 + 1.5 / 60.0)).abs() < 1e-13);
        assert_eq!(f.site.temperature_c, None);
        assert_eq!(f.site.date, (2024, 7, 14));
    }

    #[test]
    fn an_altaz_file_reads_azimuth_and_elevation() {
        let t = ":ALTAZ\n-33 15 30 2024 1 2\n01 00 00 +10 00 00 181 30 00 +45 00 00 02 00.0\n";
        let f = parse_tpoint(Path::new("a.dat"), t).unwrap();
        assert_eq!(f.mount, MountKind::Altaz);
        assert!((f.site.latitude.to_degrees() + 33.0 + 15.5 / 60.0).abs() < 1e-13);
        let o = &f.observations[0];
        assert_eq!(o.pier_side(), None);
        assert_eq!(o.observed(), None);
        let MountPosition::Altaz { az, el } = o.telescope else {
            panic!("not altaz")
        };
        assert!((az.to_degrees() - 181.5).abs() < 1e-12 && (el.to_degrees() - 45.0).abs() < 1e-12);
    }

    const OBS: &str = "01 00 00 +10 00 00 01 00 10 +10 00 05 02 00.0";
    const HEAD: &str = "Cap\n:EQUAT\n+39 00 26 2024 7 14\n";

    fn check_errors(cases: &[(String, &str)]) {
        for (text, want) in cases {
            let e = err(text);
            assert!(e.starts_with(want), "{text:?}:\n got  {e}\n want {want}");
        }
    }

    #[test]
    fn truncated_and_unknown_mount_files_name_their_line() {
        let (obs, head) = (OBS, HEAD);
        check_errors(&[
            // Truncated observation, and a truncated last line.
            (
                format!("{head}{obs}\n01 00 00 +10 00\n"),
                "m.dat:5: truncated observation line: 5 fields where 14",
            ),
            (
                format!("{head}{obs}\n{}", &obs[..30]),
                "m.dat:5: truncated observation line: 10 fields",
            ),
            // Unknown mount type, conflicting ones, none.
            (
                format!("Cap\n:FORK\n+39 00 26 2024 7 14\n{obs}\n"),
                "m.dat:2:1: unknown option or mount type `:FORK`",
            ),
            (
                format!("Cap\n:EQUAT\n:ALTAZ\n+39 00 26 2024 7 14\n{obs}\n"),
                "m.dat:3: a second mount type contradicts line 2's",
            ),
            (
                format!("Cap\n+39 00 26 2024 7 14\n{obs}\n"),
                "m.dat:2: no mount type",
            ),
        ]);
    }

    #[test]
    fn bad_positions_and_fields_name_their_line_and_column() {
        let (obs, head) = (OBS, HEAD);
        check_errors(&[
            // Positions out of range: catalogue Dec, RA hours, RA minutes, telescope Dec, LST.
            (
                format!("{head}01 00 00 +95 00 00 01 00 10 +10 00 05 02 00.0\n"),
                "m.dat:4:10: catalogue Dec degrees: +95 is out of range",
            ),
            (
                format!("{head}{obs}\n24 00 00 +10 00 00 01 00 10 +10 00 05 02 00.0\n"),
                "m.dat:5:1: RA hours: 24 is out of range",
            ),
            (
                format!("{head}01 61 00 +10 00 00 01 00 10 +10 00 05 02 00.0\n"),
                "m.dat:4:4: minutes: 61 is out of range",
            ),
            (
                format!("{head}01 00 00 +10 00 00 01 00 10 +180 00 05 02 00.0\n"),
                "m.dat:4:29: telescope Dec degrees: +180 is out of range",
            ),
            (
                format!("{head}01 00 00 +10 00 00 01 00 10 +10 00 05 25 00.0\n"),
                "m.dat:4:39: sidereal time hours: 25 is out of range",
            ),
            (
                format!("Cap\n:EQUAT\n+91 00 26 2024 7 14\n{obs}\n"),
                "m.dat:3:1: latitude degrees: +91 is out of range",
            ),
            // Non-numeric fields.
            (
                format!("{head}01 00 00 +10 00 00 01 0x 10 +10 00 05 02 00.0\n"),
                "m.dat:4:23: minutes: `0x` is not a number",
            ),
            (
                format!("{head}{obs}\n{obs}\n01 00 00 +10 00 00 01 00 10 +10 00 05 02 NaN\n"),
                "m.dat:6:42: sidereal time minutes: `NaN` is not a number",
            ),
            (
                format!("Cap\n:EQUAT\n+39 00 26 2024 July 14\n{obs}\n"),
                "m.dat:3:16: month: `July` is not a number",
            ),
            // Too many fields, a short site line, nothing after the header.
            (
                format!("{head}{obs} 7\n"),
                "m.dat:4:47: unexpected field `7` after the 14 fields",
            ),
            (
                format!("Cap\n:EQUAT\n+39 00 26 2024\n{obs}\n"),
                "m.dat:3: truncated site line: 4 fields where 6",
            ),
            (
                format!("{head}\n\n"),
                "m.dat:3: no observation after the site line",
            ),
            ("Cap\n:EQUAT\n".to_string(), "m.dat:2: no site line"),
        ]);
    }

    #[test]
    fn crlf_and_a_byte_order_mark_read_as_plain_text() {
        let plain = parse_tpoint(Path::new("m.dat"), GOOD).unwrap();
        let dos = format!("\u{feff}{}", GOOD.replace('\n', "\r\n"));
        assert_eq!(parse_tpoint(Path::new("m.dat"), &dos).unwrap(), plain);
    }
}
