//! See fuzz/bodies/report_inputs.rs: its body is shared with the stable replay.
#![no_main]
use libfuzzer_sys::fuzz_target;

include!("../bodies/report_inputs.rs");

fuzz_target!(|data: &[u8]| report_target(data));
