//! The compensation table reader and its sidecar check on any bytes: the input
//! is the table, then a NUL byte, then the sidecar's text.
#![no_main]
use dockcal::io::table::{check_against_sidecar, table_from_bytes};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let cut = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (table, side) = (&data[..cut], data.get(cut + 1..).unwrap_or(&[]));
    if let Ok(t) = table_from_bytes(Path::new("t.csv"), table) {
        if let Ok(text) = std::str::from_utf8(side) {
            let _ = check_against_sidecar(Path::new("t.csv"), &t, Path::new("t.json"), text);
        }
    }
});
