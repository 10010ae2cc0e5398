//! See fuzz/bodies/simulate_options.rs: its body is shared with the stable replay.
#![no_main]
use libfuzzer_sys::fuzz_target;

include!("../bodies/count.rs");
include!("../bodies/simulate_options.rs");

fuzz_target!(|data: &[u8]| simulate_target(data));
