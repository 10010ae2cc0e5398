//! What the benchmarks share: the timing loop and its line.

use std::hint::black_box;
use std::time::{Duration, Instant};

/// Runs `f` `runs` times, prints the best and median wall time under `name`, returns the best.
pub fn time<T>(name: &str, runs: usize, mut f: impl FnMut() -> T) -> Duration {
    let mut t: Vec<Duration> = (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            black_box(f());
            t0.elapsed()
        })
        .collect();
    t.sort();
    println!(
        "{name:<48} best {:>10.3} ms   median {:>10.3} ms   ({runs} runs)",
        t[0].as_secs_f64() * 1e3,
        t[runs / 2].as_secs_f64() * 1e3
    );
    t[0]
}
