//! `history export --format json`: the records with every key that has a unit naming
//! it, and the same read back.
//!
//! A record's estimates and drift figures carry their unit beside them (`"unit":
//! "arcsec"`); in the export each figure's key names it instead (`value_arcsec`,
//! `sigma_ppm`, `difference_arcsec`), and the covariance is `covariance_arcsec2` (or
//! `covariance_ppm2`) when every term has one unit, else `covariance_unit_i_unit_j`
//! (entry i, j in the units of terms i and j).

use super::Record;
use serde_json::{Map, Value};

/// The keys of an object with a `unit` that are figures in that unit.
const FIGURES: [&str; 6] = [
    "value",
    "sigma",
    "before",
    "after",
    "difference",
    "combined_sigma",
];

/// The records as `history export --format json` writes them.
///
/// ```
/// # let r: dockcal::record::Record = serde_json::from_str(r#"{"run_id":"r1","kind":"run",
/// #   "identity":{"rig_id":"rig"},"measured":null,"conditions":null,"recorded_utc":"2026-12-24T00:00:00Z",
/// #   "command":"dockcal run","dockcal_version":"0.1.0","git_commit":"x","log":null,"problem":null,
/// #   "model":null,"loss":null,"terms":null,"estimates":{"terms":[{"term":"delta1","unit":"arcsec",
/// #   "value":25.0,"sigma":0.5}],"covariance":[[0.25]]},"files":[],"verification":null}"#).unwrap();
/// let v = dockcal::record::export::to_json(std::slice::from_ref(&r));
/// assert_eq!(v[0]["estimates"]["terms"][0]["value_arcsec"], 25.0);
/// assert_eq!(v[0]["estimates"]["covariance_arcsec2"][0][0], 0.25);
/// assert_eq!(dockcal::record::export::from_json(v).unwrap(), vec![r]);
/// ```
pub fn to_json(records: &[Record]) -> Value {
    let mut v = serde_json::to_value(records).unwrap_or(Value::Null);
    walk(&mut v, &name_units);
    v
}

/// The records of an export read back (its unit-named keys as the record's own).
pub fn from_json(mut v: Value) -> Result<Vec<Record>, serde_json::Error> {
    walk(&mut v, &unname_units);
    serde_json::from_value(v)
}

fn walk(v: &mut Value, f: &dyn Fn(&mut Map<String, Value>)) {
    match v {
        Value::Object(m) => {
            f(m);
            m.values_mut().for_each(|x| walk(x, f));
        }
        Value::Array(a) => a.iter_mut().for_each(|x| walk(x, f)),
        _ => {}
    }
}

fn rename(m: &mut Map<String, Value>, from: &str, to: String) {
    if let Some(x) = m.remove(from) {
        m.insert(to, x);
    }
}

/// The terms' units of an estimates object (`terms` and `covariance`).
fn term_units(m: &Map<String, Value>) -> Option<Vec<String>> {
    m.get("terms")?
        .as_array()?
        .iter()
        .map(|t| t.get("unit").and_then(Value::as_str).map(str::to_string))
        .collect()
}

fn covariance_key(units: &[String]) -> String {
    match units.first() {
        Some(u) if units.iter().all(|x| x == u) => format!("covariance_{u}2"),
        None => "covariance_arcsec2".into(),
        _ => "covariance_unit_i_unit_j".into(),
    }
}

fn name_units(m: &mut Map<String, Value>) {
    if let Some(u) = m.get("unit").and_then(Value::as_str).map(str::to_string) {
        for k in FIGURES {
            rename(m, k, format!("{k}_{u}"));
        }
    }
    if let Some(units) = term_units(m).filter(|_| m.contains_key("covariance")) {
        rename(m, "covariance", covariance_key(&units));
    }
}

fn unname_units(m: &mut Map<String, Value>) {
    if let Some(u) = m.get("unit").and_then(Value::as_str).map(str::to_string) {
        for k in FIGURES {
            rename(m, &format!("{k}_{u}"), k.to_string());
        }
    }
    if let Some(units) = term_units(m) {
        rename(m, &covariance_key(&units), "covariance".into());
    }
}
