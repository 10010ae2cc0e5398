//! See fuzz/bodies/plan_input.rs: its body is shared with the stable replay.
#![no_main]
use libfuzzer_sys::fuzz_target;

include!("../bodies/count.rs");
include!("../bodies/plan_input.rs");

fuzz_target!(|data: &[u8]| plan_target(data));
