//! dockcal's independent peer for the real-data check (issue 22): reads each TPOINT
//! file with `celestial-pointing`'s own parser, fits IH ID CH NP MA ME with its own
//! least-squares fitter, evaluates its own model, and writes what it found as JSON.
//!
//! Usage: `pointing-peer fit FILE.dat...`   (fit, sigmas, RMS, per-observation residuals)
//!        `pointing-peer parse FILE.dat...` (each observation as the crate's parser reads it)
//!
//! Nothing here is dockcal's code: every number comes from the crate.

use celestial_pointing::model::PointingModel;
use celestial_pointing::observation::{IndatFile, IndatOption, MountType, Observation, PierSide};
use celestial_pointing::parser::parse_indat;
use celestial_pointing::solver::{build_residuals, compute_sky_rms, fit_model};
use celestial_pointing::terms::{create_term, Term};
use serde_json::{json, Value};
use std::path::Path;
use std::process::ExitCode;

const TERMS: [&str; 6] = ["IH", "ID", "CH", "NP", "MA", "ME"];
const CRATE: &str = "celestial-pointing 0.1.1-alpha.2";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mode, files) = match args.split_first() {
        Some((m, f)) if !f.is_empty() && (m == "fit" || m == "parse") => (m.clone(), f.to_vec()),
        _ => {
            eprintln!("usage: pointing-peer fit|parse FILE.dat...");
            return ExitCode::from(2);
        }
    };
    let mut out = Vec::new();
    for f in &files {
        match run_one(&mode, Path::new(f)) {
            Ok(v) => out.push(v),
            Err(e) => {
                eprintln!("{f}: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let doc = json!({ "peer": CRATE, "mode": mode, "files": out });
    println!(
        "{}",
        serde_json::to_string_pretty(&doc).expect("JSON of plain values")
    );
    ExitCode::SUCCESS
}

fn run_one(mode: &str, path: &Path) -> Result<Value, String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let indat = parse_indat(&text).map_err(|e| e.to_string())?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if mode == "parse" {
        Ok(parse_dump(&name, &indat))
    } else {
        fit_dump(&name, &indat)
    }
}

fn pier_name(p: PierSide) -> &'static str {
    match p {
        PierSide::East => "east",
        PierSide::West => "west",
        PierSide::Unknown => "unknown",
    }
}

fn mount_name(m: MountType) -> &'static str {
    match m {
        MountType::GermanEquatorial => "german_equatorial",
        MountType::ForkEquatorial => "fork_equatorial",
        MountType::Altazimuth => "altazimuth",
    }
}

fn option_name(o: &IndatOption) -> String {
    match o {
        IndatOption::NoDA => "NODA".into(),
        IndatOption::AllSky => "ALLSKY".into(),
        IndatOption::Equinox => "EQUINOX".into(),
        IndatOption::Equatorial => "EQUAT".into(),
        IndatOption::Altaz => "ALTAZ".into(),
        other => format!("{other:?}"),
    }
}

/// Everything the crate's parser read, in radians, for dockcal's reader to compare with.
fn parse_dump(name: &str, indat: &IndatFile) -> Value {
    let obs: Vec<Value> = indat
        .observations
        .iter()
        .map(|o| {
            json!({
                "catalog_ra_rad": o.catalog_ra.radians(),
                "catalog_dec_rad": o.catalog_dec.radians(),
                "observed_ra_rad": o.observed_ra.radians(),
                "observed_dec_rad": o.observed_dec.radians(),
                "lst_rad": o.lst.radians(),
                "commanded_ha_rad": o.commanded_ha.radians(),
                "actual_ha_rad": o.actual_ha.radians(),
                "pier_side": pier_name(o.pier_side),
            })
        })
        .collect();
    let s = &indat.site;
    json!({
        "file": name,
        "mount_type": mount_name(indat.mount_type),
        "options": indat.options.iter().map(option_name).collect::<Vec<_>>(),
        "header_lines": indat.header_lines,
        "site": {
            "latitude_rad": s.latitude.radians(),
            "temperature_c": s.temperature,
            "pressure_hpa": s.pressure,
            "elevation_m": s.elevation,
            "humidity": s.humidity,
            "wavelength_um": s.wavelength,
            "lapse_rate_k_per_m": s.lapse_rate,
        },
        "n_observations": indat.observations.len(),
        "observations": obs,
    })
}

/// The crate's fit of the six base terms, and its model's residual at every observation.
fn fit_dump(name: &str, indat: &IndatFile) -> Result<Value, String> {
    let lat = indat.site.latitude.radians();
    let active: Vec<&Observation> = indat.observations.iter().filter(|o| !o.masked).collect();
    let terms: Vec<Box<dyn Term>> = TERMS
        .iter()
        .map(|t| create_term(t).map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    let fixed = [false; TERMS.len()];
    let zeros = [0.0; TERMS.len()];
    let fit = fit_model(&active, &terms, &fixed, &zeros, lat).map_err(|e| e.to_string())?;
    let raw = build_residuals(&active);
    let raw_rms = compute_sky_rms(&raw, &active);
    let mut model = PointingModel::new();
    for t in TERMS {
        model.add_term(t).map_err(|e| e.to_string())?;
    }
    model
        .set_coefficients(&fit.coefficients)
        .map_err(|e| e.to_string())?;
    let (residuals, model_rms) = residuals(&model, &active, raw.as_slice(), lat);
    let by_name = |v: &[f64]| -> Value {
        TERMS
            .iter()
            .zip(v)
            .map(|(t, x)| ((*t).to_string(), json!(x)))
            .collect::<serde_json::Map<_, _>>()
            .into()
    };
    let east = active
        .iter()
        .filter(|o| o.pier_side == PierSide::East)
        .count();
    let west = active
        .iter()
        .filter(|o| o.pier_side == PierSide::West)
        .count();
    let max_dh = (0..active.len())
        .map(|i| raw[2 * i].abs())
        .fold(0.0, f64::max);
    Ok(json!({
        "file": name,
        "mount_type": mount_name(indat.mount_type),
        "latitude_rad": lat,
        "n_observations": indat.observations.len(),
        "n_used": active.len(),
        "pier_side": {
            "east": east,
            "west": west,
            "rule": "raw telescope Dec beyond +-90 deg: pier west, Dec = sign*(180-|Dec|), RA + 12 h; terms ID, CH, NP take pier sign -1 on the west side",
        },
        "terms": TERMS,
        "coefficients_arcsec": by_name(&fit.coefficients),
        "sigma_arcsec": by_name(&fit.sigma),
        "sigma_source": "celestial-pointing's own solver::fit_model (s^2 (A^T W A)^-1, s^2 = weighted RSS / (2n - m), W = diag(cos^2 dec, 1))",
        "sky_rms_arcsec": fit.sky_rms,
        "raw_sky_rms_arcsec": raw_rms,
        "model_sky_rms_arcsec": model_rms,
        "max_abs_raw_dh_arcsec": max_dh,
        "residuals": residuals,
    }))
}

/// Per observation: the raw offsets (observed minus catalogue) and what is left after
/// subtracting the crate's model (`PointingModel::apply_equatorial`), in arcsec.
fn residuals(
    model: &PointingModel,
    active: &[&Observation],
    raw: &[f64],
    lat: f64,
) -> (Vec<Value>, f64) {
    let mut sum = 0.0;
    let rows = active
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let h = o.commanded_ha.radians();
            let dec = o.catalog_dec.radians();
            let (mh, md) = model.apply_equatorial(h, dec, lat, o.pier_side.sign());
            let dh = raw[2 * i] - mh;
            let dd = raw[2 * i + 1] - md;
            let dx = dh * dec.cos();
            sum += dx * dx + dd * dd;
            json!({
                "index": i,
                "pier_side": pier_name(o.pier_side),
                "ha_rad": h,
                "dec_rad": dec,
                "raw_dh_arcsec": raw[2 * i],
                "raw_dd_arcsec": raw[2 * i + 1],
                "model_dh_arcsec": mh,
                "model_dd_arcsec": md,
                "residual_dh_arcsec": dh,
                "residual_dx_arcsec": dx,
                "residual_dd_arcsec": dd,
            })
        })
        .collect();
    (rows, (sum / active.len().max(1) as f64).sqrt())
}
