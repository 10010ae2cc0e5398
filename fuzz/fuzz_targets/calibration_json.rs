//! The calibration JSON reader (with its validation) on any text; a
//! calibration it accepts has finite parameters within range.
#![no_main]
use dockcal::calibrate::CalibrationReport;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(r) = CalibrationReport::from_json(text) {
            for (_, e) in r.parameters.iter() {
                assert!(e.value_arcsec.is_finite());
                assert!(e.value_arcsec.abs() <= dockcal::calibrate::validate::MAX_PARAM_ARCSEC);
            }
            let _ = r.covariance_rad2();
        } else if let Err(e) = CalibrationReport::from_json(text) {
            let _ = (e.line(), e.column(), e.to_string());
        }
    }
});
