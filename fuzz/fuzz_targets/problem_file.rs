//! The problem-file reader on any text.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let p = Path::new("f.toml");
    if let Ok(text) = dockcal::io::utf8_text(p, data.to_vec()) {
        let _ = dockcal::io::Problem::parse(p, &text);
    }
});
