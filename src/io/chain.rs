//! A rig's joint chain in a problem file (`docs/MODEL.md` §13): `[[rig.joints]]`
//! (name, unit axis, `range_deg`, optional `tilt_axes`), `[rig.base]` (`rotation_deg`),
//! `[rig.tool]` (`rotation_deg`, unit `boresight`, `pointing`), and `[rig] terms`, the
//! terms to fit (chain names or, on a German equatorial mount, TPOINT's). Read into a
//! checked [`Chain`]; every fault is refused at its key's line and column.
//!
//! A problem file of the paper's kind may carry the chain (it must then be the paper's);
//! a file of another rig is a [`ChainProblem`]: `[rig]` with its chain and nothing else.
//!
//! ```
//! let p = dockcal::io::chain::ChainProblem::load(std::path::Path::new(concat!(
//!     env!("CARGO_MANIFEST_DIR"), "/problems/german-equatorial.toml"))).unwrap();
//! assert_eq!(p.chain.joints().len(), 2);
//! assert_eq!(p.terms.len(), 6);
//! ```

use super::{line_col, IoError};
use crate::chain::{tpoint::term_or_alias, Chain, ChainError, Joint, Pointing};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml_edit::{ImDocument, Item};

/// `[[rig.joints]]`: one joint.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawJoint {
    name: String,
    axis: Vec<f64>,
    range_deg: Vec<f64>,
    tilt_axes: Option<Vec<Vec<f64>>>,
}

/// `[rig.base]`: the nominal base frame.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBase {
    rotation_deg: Vec<f64>,
}

/// `[rig.tool]`: the nominal tool frame, its boresight and how a direction is written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTool {
    rotation_deg: Option<Vec<f64>>,
    boresight: Vec<f64>,
    pointing: Option<String>,
}

/// The chain's keys of `[rig]`, as read.
#[derive(Debug, Default, Clone, Copy)]
pub struct RawChain<'a> {
    /// `[[rig.joints]]`.
    pub joints: Option<&'a [RawJoint]>,
    /// `[rig.base]`.
    pub base: Option<&'a RawBase>,
    /// `[rig.tool]`.
    pub tool: Option<&'a RawTool>,
    /// `[rig] terms`.
    pub terms: Option<&'a [String]>,
}

/// A term to fit: its index in [`Chain::terms`], its sign against the name given
/// (−1 for some TPOINT aliases: chain value = sign · TPOINT coefficient), and the name.
#[derive(Debug, Clone, PartialEq)]
pub struct FitTerm {
    /// Index into [`Chain::terms`].
    pub index: usize,
    /// Chain value = sign · the named term's value.
    pub sign: f64,
    /// The name as written.
    pub name: String,
}

/// A step of a path into the TOML document.
enum Step<'a> {
    Key(&'a str),
    Index(usize),
}

/// The byte offset of the deepest part of `path` the document has.
fn offset(text: &str, path: &[Step]) -> usize {
    let Ok(doc) = ImDocument::parse(text) else {
        return 0;
    };
    let mut best = 0;
    let mut item: &Item = doc.as_item();
    for step in path {
        let next = match step {
            Step::Key(k) => {
                item.as_table_like()
                    .and_then(|t| t.get_key_value(k))
                    .map(|(key, v)| {
                        if let Some(s) = key.span() {
                            best = s.start;
                        }
                        v
                    })
            }
            Step::Index(i) => item.get(*i).inspect(|v| {
                if let Some(s) = v.span().or_else(|| v.as_table().and_then(|t| t.span())) {
                    best = s.start;
                }
            }),
        };
        match next {
            Some(n) => item = n,
            None => break,
        }
    }
    best
}

struct Reader<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Reader<'_> {
    fn fault(&self, at: &[Step], key: &str, message: &str) -> IoError {
        let (line, column) = line_col(self.text, offset(self.text, at));
        IoError::Syntax {
            path: self.path.to_path_buf(),
            line,
            column,
            message: format!("`{key}`: {message}"),
        }
    }

    fn vector(&self, v: &[f64], at: &[Step], key: &str) -> Result<[f64; 3], IoError> {
        match v {
            [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
            _ => Err(self.fault(at, key, &format!("{v:?}: expected three finite numbers"))),
        }
    }

    fn joint(&self, i: usize, j: &RawJoint) -> Result<Joint, IoError> {
        let at = |k| {
            [
                Step::Key("rig"),
                Step::Key("joints"),
                Step::Index(i),
                Step::Key(k),
            ]
        };
        let key = |k: &str| format!("rig.joints[{}].{k}", i + 1);
        let axis = self.vector(&j.axis, &at("axis"), &key("axis"))?;
        let range = match j.range_deg[..] {
            [lo, hi] => [lo.to_radians(), hi.to_radians()],
            _ => {
                let m = format!("{:?}: expected [lo, hi] in degrees", j.range_deg);
                return Err(self.fault(&at("range_deg"), &key("range_deg"), &m));
            }
        };
        let joint = Joint::new(&j.name, axis, range);
        match &j.tilt_axes {
            None => Ok(joint),
            Some(t) if t.len() == 2 => {
                let u1 = self.vector(&t[0], &at("tilt_axes"), &key("tilt_axes"))?;
                let u2 = self.vector(&t[1], &at("tilt_axes"), &key("tilt_axes"))?;
                Ok(joint.with_tilt_axes(u1, u2))
            }
            Some(_) => Err(self.fault(
                &at("tilt_axes"),
                &key("tilt_axes"),
                "expected two unit vectors",
            )),
        }
    }

    fn rotation(&self, v: &Option<Vec<f64>>, frame: &'static str) -> Result<[f64; 3], IoError> {
        let at = [
            Step::Key("rig"),
            Step::Key(frame),
            Step::Key("rotation_deg"),
        ];
        match v {
            None => Ok([0.0; 3]),
            Some(v) => Ok(self
                .vector(v, &at, &format!("rig.{frame}.rotation_deg"))?
                .map(f64::to_radians)),
        }
    }

    /// The chain's fault at the key it names.
    fn chain_fault(&self, joints: &[RawJoint], e: ChainError) -> IoError {
        let joint = |name: &str| joints.iter().position(|j| j.name == name).unwrap_or(0);
        let at_joint = |i: usize, k: &'static str| {
            let steps = [
                Step::Key("rig"),
                Step::Key("joints"),
                Step::Index(i),
                Step::Key(k),
            ];
            (
                offset(self.text, &steps),
                format!("rig.joints[{}].{k}", i + 1),
            )
        };
        let (off, key) = match &e {
            ChainError::NoJoints => (offset(self.text, &[Step::Key("rig")]), "rig.joints".into()),
            ChainError::DuplicateName(n) => {
                let last = joints.iter().rposition(|j| &j.name == n).unwrap_or(0);
                at_joint(last, "name")
            }
            ChainError::BadName(n) => at_joint(joint(n), "name"),
            ChainError::NotUnit {
                joint: Some(n),
                key,
                ..
            } => at_joint(joint(n), key),
            ChainError::Parallel(_, b) => at_joint(joint(b), "axis"),
            ChainError::TiltAxes { joint: n } => at_joint(joint(n), "tilt_axes"),
            ChainError::Range { joint: n, .. } => at_joint(joint(n), "range_deg"),
            _ => {
                let steps = [Step::Key("rig"), Step::Key("tool"), Step::Key("boresight")];
                (offset(self.text, &steps), "rig.tool.boresight".into())
            }
        };
        let (line, column) = line_col(self.text, off);
        IoError::Syntax {
            path: self.path.to_path_buf(),
            line,
            column,
            message: format!("`{key}`: {e}"),
        }
    }

    fn chain(&self, raw: &RawChain) -> Result<Option<Chain>, IoError> {
        let Some(joints) = raw.joints else {
            if raw.base.is_some() || raw.tool.is_some() || raw.terms.is_some() {
                let at = [Step::Key("rig")];
                return Err(self.fault(
                    &at,
                    "rig",
                    "[rig.base], [rig.tool] and terms need [[rig.joints]]",
                ));
            }
            return Ok(None);
        };
        let built: Vec<Joint> = joints
            .iter()
            .enumerate()
            .map(|(i, j)| self.joint(i, j))
            .collect::<Result<_, _>>()?;
        let base = self.rotation(&raw.base.map(|b| b.rotation_deg.clone()), "base")?;
        let tool = raw.tool.ok_or_else(|| {
            self.fault(
                &[Step::Key("rig")],
                "rig.tool",
                "missing (the tool frame's boresight)",
            )
        })?;
        let rotation = self.rotation(&tool.rotation_deg, "tool")?;
        let bore_at = [Step::Key("rig"), Step::Key("tool"), Step::Key("boresight")];
        let boresight = self.vector(&tool.boresight, &bore_at, "rig.tool.boresight")?;
        let pointing = match &tool.pointing {
            None => None,
            Some(p) => Some(p.parse::<Pointing>().map_err(|e| {
                let at = [Step::Key("rig"), Step::Key("tool"), Step::Key("pointing")];
                self.fault(&at, "rig.tool.pointing", &e.to_string())
            })?),
        };
        Chain::new(built, base, rotation, boresight, pointing)
            .map(Some)
            .map_err(|e| self.chain_fault(joints, e))
    }

    fn terms(&self, chain: &Chain, names: &[String]) -> Result<Vec<FitTerm>, IoError> {
        let mut out: Vec<FitTerm> = Vec::new();
        for (i, name) in names.iter().enumerate() {
            let at = [Step::Key("rig"), Step::Key("terms"), Step::Index(i)];
            let fault = |e: ChainError| self.fault(&at, "rig.terms", &e.to_string());
            let (index, sign) = term_or_alias(chain, name).map_err(fault)?;
            if out.iter().any(|t| t.index == index) {
                return Err(fault(ChainError::TermTwice(name.clone())));
            }
            out.push(FitTerm {
                index,
                sign,
                name: name.clone(),
            });
        }
        Ok(out)
    }
}

/// The chain of a problem file of the paper's kind: `None` without `[[rig.joints]]` (the
/// paper's chain is the default); refused unless it is the paper's chain, which is all
/// the paper rig's stages evaluate, with each joint's `range_deg` the file's
/// `[joint_range]`. `[rig] terms` is refused: such a file's fit takes `--terms`.
pub(super) fn paper_chain(
    path: &Path,
    text: &str,
    raw: &RawChain,
    joint_range: &crate::rig::JointBox,
) -> Result<Option<Chain>, IoError> {
    let r = Reader { path, text };
    if raw.terms.is_some() {
        return Err(r.fault(
            &[Step::Key("rig"), Step::Key("terms")],
            "rig.terms",
            "not used by a problem file of the paper's kind (its fit takes `--terms`); \
             list the terms to fit in a file of its own [rig] alone",
        ));
    }
    let Some(chain) = r.chain(raw)? else {
        return Ok(None);
    };
    if !same_geometry(&chain, &Chain::paper()) {
        let at = [Step::Key("rig"), Step::Key("joints")];
        return Err(r.fault(
            &at,
            "rig.joints",
            "a chain other than the paper's (joints phi z, psi y, theta x): this problem file's \
             stages evaluate the paper's rig; describe another rig in a file of its own [rig] alone",
        ));
    }
    for (i, joint) in chain.joints().iter().enumerate() {
        let want = match joint.name() {
            "psi" => joint_range.psi,
            "theta" => joint_range.theta,
            _ => joint_range.phi,
        };
        let [lo, hi] = joint.range();
        if (lo - want.lo).abs() > 1e-12 || (hi - want.hi).abs() > 1e-12 {
            let at = [
                Step::Key("rig"),
                Step::Key("joints"),
                Step::Index(i),
                Step::Key("range_deg"),
            ];
            let m = format!(
                "[{}, {}] but [joint_range] {}_deg is [{}, {}]: the two must agree",
                lo.to_degrees(),
                hi.to_degrees(),
                joint.name(),
                want.lo.to_degrees(),
                want.hi.to_degrees()
            );
            return Err(r.fault(&at, &format!("rig.joints[{}].range_deg", i + 1), &m));
        }
    }
    Ok(Some(chain))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawChainProblem {
    rig: RawChainRig,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawChainRig {
    name: String,
    joints: Option<Vec<RawJoint>>,
    base: Option<RawBase>,
    tool: Option<RawTool>,
    terms: Option<Vec<String>>,
}

/// Whether two chains have the same joints (names, axes, tilt axes; ranges aside), frames,
/// boresight and pointing convention.
fn same_geometry(a: &Chain, b: &Chain) -> bool {
    a.joints().len() == b.joints().len()
        && a.joints().iter().zip(b.joints()).all(|(x, y)| {
            x.name() == y.name() && x.axis() == y.axis() && x.tilt_axes() == y.tilt_axes()
        })
        && a.base() == b.base()
        && a.tool() == b.tool()
        && a.boresight() == b.boresight()
        && a.pointing() == b.pointing()
}

/// The problem file of a rig described by its chain alone (`problems/german-equatorial.toml`).
#[derive(Debug, Clone, PartialEq)]
pub struct ChainProblem {
    /// The file it came from.
    pub path: PathBuf,
    /// `[rig] name`.
    pub name: String,
    /// The chain.
    pub chain: Chain,
    /// The terms to fit (`[rig] terms`; empty when absent).
    pub terms: Vec<FitTerm>,
}

impl ChainProblem {
    /// Reads and checks a chain problem file.
    pub fn load(path: &Path) -> Result<ChainProblem, IoError> {
        Self::parse(path, &super::read_text(path)?)
    }

    /// Checks chain problem text; `path` names it in errors.
    ///
    /// ```
    /// use dockcal::io::chain::ChainProblem;
    /// let text = "[rig]\nname = \"x\"\n[[rig.joints]]\nname = \"a\"\naxis = [0, 0, 2]\nrange_deg = [-10, 10]\n[rig.tool]\nboresight = [1, 0, 0]\n";
    /// let e = ChainProblem::parse(std::path::Path::new("m.toml"), text).unwrap_err().to_string();
    /// assert!(e.starts_with("m.toml:5:1:") && e.contains("not a unit vector"), "{e}");
    /// ```
    pub fn parse(path: &Path, text: &str) -> Result<ChainProblem, IoError> {
        let raw: RawChainProblem = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
            IoError::Syntax {
                path: path.to_path_buf(),
                line,
                column,
                message: e.message().trim().to_string(),
            }
        })?;
        let r = Reader { path, text };
        let rig = raw.rig;
        let raw_chain = RawChain {
            joints: rig.joints.as_deref(),
            base: rig.base.as_ref(),
            tool: rig.tool.as_ref(),
            terms: rig.terms.as_deref(),
        };
        let chain = r.chain(&raw_chain)?.ok_or_else(|| {
            r.fault(
                &[Step::Key("rig")],
                "rig.joints",
                "missing (expected at least one [[rig.joints]])",
            )
        })?;
        let terms = match raw_chain.terms {
            Some(names) => r.terms(&chain, names)?,
            None => Vec::new(),
        };
        Ok(ChainProblem {
            path: path.to_path_buf(),
            name: rig.name.clone(),
            chain,
            terms,
        })
    }
}

/// The text of a chain problem file for `chain` named `name`, fitting `terms`, with
/// comment lines `notes` on top; it reads back as the same chain.
pub fn chain_problem_text(name: &str, chain: &Chain, terms: &[&str], notes: &[String]) -> String {
    let mut s = String::new();
    for n in notes {
        s.push_str(&format!("# {n}\n"));
    }
    let vec = |v: nalgebra::Vector3<f64>| format!("[{}, {}, {}]", v.x, v.y, v.z);
    let quoted: Vec<String> = terms.iter().map(|t| format!("\"{t}\"")).collect();
    s.push_str(&format!(
        "\n[rig]\nname = \"{name}\"\nterms = [{}]\n",
        quoted.join(", ")
    ));
    for j in chain.joints() {
        let [lo, hi] = j.range();
        let [u1, u2] = j.tilt_axes();
        s.push_str(&format!(
            "\n[[rig.joints]]\nname = \"{}\"\naxis = {}\nrange_deg = [{}, {}]\ntilt_axes = [{}, {}]\n",
            j.name(),
            vec(j.axis()),
            lo.to_degrees(),
            hi.to_degrees(),
            vec(u1),
            vec(u2)
        ));
    }
    let angles = |m: nalgebra::Matrix3<f64>| {
        // Rx(a)·Ry(b)·Rz(c): b = asin(m₁₃), a = atan2(−m₂₃, m₃₃), c = atan2(−m₁₂, m₁₁).
        let b = m[(0, 2)].clamp(-1.0, 1.0).asin();
        let (a, c) = ((-m[(1, 2)]).atan2(m[(2, 2)]), (-m[(0, 1)]).atan2(m[(0, 0)]));
        // `+ 0.0` writes a zero as `0`, not `-0`.
        let deg = |x: f64| x.to_degrees() + 0.0;
        format!("[{}, {}, {}]", deg(a), deg(b), deg(c))
    };
    s.push_str(&format!(
        "\n[rig.base]\nrotation_deg = {}\n",
        angles(chain.base())
    ));
    s.push_str(&format!(
        "\n[rig.tool]\nrotation_deg = {}\nboresight = {}\n",
        angles(chain.tool()),
        vec(chain.boresight())
    ));
    if let Some(p) = chain.pointing() {
        s.push_str(&format!("pointing = \"{p}\"\n"));
    }
    s
}

/// One row of a pointing log (defined beside the chain, which the fit takes it with).
pub use crate::chain::PointingRow;

/// The columns of a pointing log of `chain`: `{joint}_cmd_deg` per joint, then the
/// pointing convention's two (`ha_deg,dec_deg` or `az_deg,el_deg`).
pub fn pointing_columns(chain: &Chain) -> Result<Vec<String>, ChainError> {
    let p = chain.pointing().ok_or(ChainError::NoPointing)?;
    let mut cols: Vec<String> = chain
        .joints()
        .iter()
        .map(|j| format!("{}_cmd_deg", j.name()))
        .collect();
    cols.extend(p.columns().iter().map(|c| c.to_string()));
    Ok(cols)
}

/// The text of a pointing log: `# ` comment lines, the header, one row per line (degrees,
/// 10 decimals: 3.6e-7″), plus a `source_line` column when `with_lines`.
pub fn pointing_log_text(
    chain: &Chain,
    rows: &[PointingRow],
    comments: &[String],
    with_lines: bool,
) -> Result<String, ChainError> {
    let mut cols = pointing_columns(chain)?;
    if with_lines {
        cols.push("source_line".into());
    }
    let mut s = String::new();
    for c in comments {
        s.push_str(&format!("# {}\n", c.replace(['\n', '\r'], " ")));
    }
    s.push_str(&cols.join(","));
    s.push('\n');
    for r in rows {
        let fields: Vec<String> = r
            .commanded
            .iter()
            .chain(&r.measured)
            .map(|x| format!("{:.10}", x.to_degrees()))
            .collect();
        s.push_str(&fields.join(","));
        if with_lines {
            s.push_str(&format!(",{}", r.line));
        }
        s.push('\n');
    }
    Ok(s)
}

/// Reads a pointing log of `chain` ([`pointing_columns`]; other columns ignored): every
/// commanded angle within its joint's range, every longitude within ±360° and every
/// latitude within ±90°, else an error at the value's line and column, naming the column.
///
/// ```
/// use dockcal::chain::Chain;
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("log.csv");
/// std::fs::write(&p, "ha_cmd_deg,dec_cmd_deg,ha_deg,dec_deg\n10,20,10.5,19.5\n").unwrap();
/// let rows = dockcal::io::chain::read_pointing_log(&p, &Chain::german_equatorial()).unwrap();
/// assert!((rows[0].measured[1].to_degrees() - 19.5).abs() < 1e-12);
/// std::fs::write(&p, "ha_cmd_deg,dec_cmd_deg,ha_deg,dec_deg\n10,20,10.5,95\n").unwrap();
/// let e = dockcal::io::chain::read_pointing_log(&p, &Chain::german_equatorial()).unwrap_err();
/// assert!(e.to_string().contains(":2:12:") && e.to_string().contains("dec_deg"), "{e}");
/// ```
pub fn read_pointing_log(path: &Path, chain: &Chain) -> Result<Vec<PointingRow>, IoError> {
    let cols = pointing_columns(chain).map_err(|e| IoError::Syntax {
        path: path.to_path_buf(),
        line: 1,
        column: 1,
        message: e.to_string(),
    })?;
    let names: Vec<&str> = cols.iter().map(String::as_str).collect();
    let n = chain.joints().len();
    let bytes = super::read_bytes(path)?;
    let mut out = Vec::new();
    for row in super::numeric_csv_from_bytes(path, &bytes, &names)? {
        let v: Vec<f64> = row.values.iter().map(|x| x.to_radians()).collect();
        let bad = |k: usize, expected: String| IoError::Syntax {
            path: path.to_path_buf(),
            line: row.line,
            column: value_column(&bytes, row.line, names[k]),
            message: format!("{} = {}: expected {expected}", names[k], row.values[k]),
        };
        for (k, j) in chain.joints().iter().enumerate() {
            let [lo, hi] = j.range();
            if v[k] < lo || v[k] > hi {
                let want = format!(
                    "within the joint's range [{}, {}] deg",
                    lo.to_degrees(),
                    hi.to_degrees()
                );
                return Err(bad(k, want));
            }
        }
        if v[n].abs() > std::f64::consts::TAU {
            return Err(bad(n, "a longitude within [-360, 360] deg".into()));
        }
        if v[n + 1].abs() > std::f64::consts::FRAC_PI_2 {
            return Err(bad(n + 1, "a latitude within [-90, 90] deg".into()));
        }
        out.push(PointingRow {
            line: row.line,
            commanded: v[..n].to_vec(),
            measured: [v[n], v[n + 1]],
        });
    }
    Ok(out)
}

/// The 1-based character column, on line `line` of `bytes`, of the value of the column
/// named `name` (1 if the header is not found: the line alone then places the error).
fn value_column(bytes: &[u8], line: usize, name: &str) -> usize {
    let text = String::from_utf8_lossy(bytes);
    let text = text.trim_start_matches('\u{feff}');
    let header = text
        .lines()
        .find(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .unwrap_or("");
    match header.split(',').position(|h| h.trim() == name) {
        Some(field) => super::poses::column_of(text, line, field),
        None => 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ChainProblem, IoError> {
        ChainProblem::parse(Path::new("m.toml"), text)
    }

    fn shipped() -> String {
        std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/problems/german-equatorial.toml"
        ))
        .unwrap()
    }

    /// The error of `text` and the line of the first line containing `needle`.
    fn fails_at(text: &str, needle: &str) -> (String, usize) {
        let e = parse(text).unwrap_err().to_string();
        let line = text.lines().position(|l| l.contains(needle)).unwrap() + 1;
        (e, line)
    }

    #[test]
    fn the_shipped_mount_is_the_german_equatorial_chain_and_writes_back() {
        let p = parse(&shipped()).unwrap();
        assert_eq!(p.chain, Chain::german_equatorial());
        let signs: Vec<f64> = p.terms.iter().map(|t| t.sign).collect();
        assert_eq!(signs, [1.0, 1.0, -1.0, -1.0, -1.0, -1.0]);
        let text = chain_problem_text("m", &p.chain, &["IH", "ha_scale"], &["a note".into()]);
        let back = parse(&text).unwrap();
        assert_eq!(back.chain, p.chain);
        assert_eq!(back.terms[1].index, p.chain.term_index("ha_scale").unwrap());
        assert!(!text.contains("-0,") && !text.contains("-0]"), "{text}");
    }

    #[test]
    fn faults_name_their_key_and_line() {
        let text = shipped();
        let cases = [
            (
                text.replace("axis = [0, -1, 0]", "axis = [0, 0, -1]")
                    .replace("[[0, 0, 1], [1, 0, 0]]", "[[1, 0, 0], [0, 1, 0]]"),
                "axis = [0, 0, -1]\nrange",
                "parallel axes",
            ),
            (
                text.replace("axis = [0, -1, 0]", "axis = [0, -1, 1]"),
                "axis = [0, -1, 1]",
                "not a unit vector",
            ),
            (
                text.replace("\"NP\", \"MA\"", "\"NP\", \"TF\""),
                "terms = [",
                "cannot be expressed",
            ),
            (
                text.replace("\"NP\", \"MA\"", "\"NP\", \"XX\""),
                "terms = [",
                "unknown chain term `XX`",
            ),
            (
                text.replace("\"NP\", \"MA\"", "\"NP\", \"dec_bias\""),
                "terms = [",
                "named twice",
            ),
            (
                text.replacen("range_deg = [-180, 180]", "range_deg = [10, -10]", 1),
                "range_deg = [10, -10]",
                "lo < hi",
            ),
            (
                text.replace("boresight = [1, 0, 0]", "boresight = [1, 0]"),
                "boresight =",
                "three finite numbers",
            ),
            (
                text.replace("pointing = \"ha_dec\"", "pointing = \"radec\""),
                "pointing =",
                "unknown pointing convention",
            ),
            (
                text.replacen("name = \"dec\"", "name = \"ha\"", 1),
                "name = \"ha\"\naxis = [0, -1",
                "used twice",
            ),
        ];
        for (bad, needle, message) in cases {
            let first = needle.split('\n').next().unwrap();
            let starts: Vec<usize> = bad.match_indices(needle).map(|(i, _)| i).collect();
            let line = bad[..*starts.last().unwrap()].lines().count() + 1;
            let e = parse(&bad).unwrap_err().to_string();
            assert!(
                e.starts_with(&format!("m.toml:{line}:")) && e.contains(message),
                "{first}: {e}"
            );
        }
        let (e, line) = fails_at(
            &text.replace(
                "tilt_axes = [[0, 0, 1], [1, 0, 0]]",
                "tilt_axes = [[0, 1, 0], [1, 0, 0]]",
            ),
            "[[0, 1, 0], [1, 0, 0]]",
        );
        assert!(
            e.starts_with(&format!("m.toml:{line}:")) && e.contains("perpendicular"),
            "{e}"
        );
    }

    #[test]
    fn a_paper_problem_takes_only_the_papers_chain() {
        let paper = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/problems/paper-rig.toml"
        ))
        .unwrap();
        let chain = "[[rig.joints]]\nname = \"phi\"\naxis = [0, 0, 1]\nrange_deg = [-0.5, 10.5]\n\
            [[rig.joints]]\nname = \"psi\"\naxis = [0, 1, 0]\nrange_deg = [-0.5, 10.5]\ntilt_axes = [[0, 0, -1], [-1, 0, 0]]\n\
            [[rig.joints]]\nname = \"theta\"\naxis = [1, 0, 0]\nrange_deg = [-0.5, 10.5]\n\
            [rig.tool]\nboresight = [0, 0, 1]\n\n";
        let with = paper.replacen(
            "# The operating envelope",
            &format!("{chain}# The operating envelope"),
            1,
        );
        let path = Path::new("p.toml");
        assert_eq!(
            super::super::Problem::parse(path, &with).unwrap().rig,
            super::super::Problem::parse(path, &paper).unwrap().rig
        );
        let other = with.replacen(
            "axis = [1, 0, 0]",
            "axis = [0, 0, 1]\ntilt_axes = [[1, 0, 0], [0, 1, 0]]",
            1,
        );
        let e = super::super::Problem::parse(path, &other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a chain other than the paper's"), "{e}");
        let line_of = |t: &str, l: &str| t.lines().position(|x| x == l).unwrap() + 1;
        let wide = with.replacen(
            "axis = [1, 0, 0]\nrange_deg = [-0.5, 10.5]",
            "axis = [1, 0, 0]\nrange_deg = [-0.5, 12]",
            1,
        );
        let e = super::super::Problem::parse(path, &wide)
            .unwrap_err()
            .to_string();
        let line = line_of(&wide, "range_deg = [-0.5, 12]");
        assert!(
            e.starts_with(&format!("p.toml:{line}:"))
                && e.contains("rig.joints[3].range_deg")
                && e.contains("theta_deg is [-0.5, 10.5]"),
            "{e}"
        );
        for text in [&paper, &with] {
            let terms = text.replacen(
                "name = \"paper-rig\"\n",
                "name = \"paper-rig\"\nterms = [\"psi_bias\"]\n",
                1,
            );
            let e = super::super::Problem::parse(path, &terms)
                .unwrap_err()
                .to_string();
            let line = line_of(&terms, "terms = [\"psi_bias\"]");
            assert!(
                e.starts_with(&format!("p.toml:{line}:")) && e.contains("`rig.terms`: not used"),
                "{e}"
            );
        }
    }

    #[test]
    fn pointing_log_errors_give_the_value_column_and_check_the_longitude() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log.csv");
        let c = Chain::german_equatorial();
        let head = "# a comment\nha_cmd_deg, dec_cmd_deg,ha_deg,dec_deg\n";
        let cases = [
            (
                "10,20,10.5,19.5\n10,20,400,19.5\n",
                4,
                7,
                "ha_deg = 400: expected a longitude",
            ),
            ("10,20,10.5,19.5\n10,20,-361,19.5\n", 4, 7, "ha_deg = -361"),
            (
                "10,20, 10.5,95.25\n",
                3,
                13,
                "dec_deg = 95.25: expected a latitude",
            ),
            (
                "10,2000,10.5,19.5\n",
                3,
                4,
                "dec_cmd_deg = 2000: expected within",
            ),
        ];
        for (rows, line, column, message) in cases {
            std::fs::write(&p, format!("{head}{rows}")).unwrap();
            let e = read_pointing_log(&p, &c).unwrap_err().to_string();
            assert!(
                e.contains(&format!(":{line}:{column}: ")) && e.contains(message),
                "{rows}: {e}"
            );
        }
        std::fs::write(&p, format!("{head}10,20,-359.5,19.5\n")).unwrap();
        let rows = read_pointing_log(&p, &c).unwrap();
        assert!((rows[0].measured[0].to_degrees() + 359.5).abs() < 1e-12);
    }
}
