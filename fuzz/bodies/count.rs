// A count from two bytes, shared by the plan_input and simulate_options bodies (and
// included once beside them by the stable replay).

/// A count from two bytes: small, or at the top of `usize` (the top 16 values stand for
/// `usize::MAX - 15 ..= usize::MAX`).
fn fuzz_count(lo: u8, hi: u8) -> usize {
    let v = u16::from_le_bytes([lo, hi]);
    if v >= 0xfff0 {
        usize::MAX - (0xffff - v) as usize
    } else {
        v as usize
    }
}
