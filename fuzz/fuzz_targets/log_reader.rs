//! The rig-log reader on any bytes, at a block size taken from the input
//! (so that records straddle block boundaries), both paths (fast and csv).
#![no_main]
use dockcal::io::log::{read_log_blocks, LogOptions};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let (block, skip, text) = match data {
        [a, b, rest @ ..] => (1 + (*a as usize % 64) * (1 + *b as usize % 4), b & 1 == 1, rest),
        _ => (1 << 20, false, data),
    };
    let opts = LogOptions { skip_bad_rows: skip, force_units: false, memory_limit: Some(1 << 30) };
    let small = read_log_blocks(Path::new("f.csv"), text, opts, block);
    let big = read_log_blocks(Path::new("f.csv"), text, opts, 1 << 20);
    // The block size never changes the outcome.
    match (&small, &big) {
        (Ok(a), Ok(b)) => assert_eq!(a.rows, b.rows),
        (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
        _ => panic!("block {block}: {:?} vs {:?}", small.is_ok(), big.is_ok()),
    }
});
