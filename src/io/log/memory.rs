//! How much memory the rows of a log may take, and the error when they would not fit.

use crate::io::IoError;
use std::path::Path;

/// The memory a row takes while the log is read and fitted, beyond its compact
/// storage ([`LogRows::row_bytes`]) (bytes): 4 for a line number, and the fit's
/// per-row statistics: normalised residuals (24), leverages (12, `f32`) and the
/// outlier mask (1). (The robust stages' residuals, 24, are gone before these come.)
const FIT_ROW_BYTES: u64 = 4 + 24 + 12 + 1;
/// The memory a row takes while the log is read and fitted is this many quarters of
/// its bytes: a quarter more for the vectors' growth and the allocator.
const ROW_MEMORY_QUARTERS: u64 = 5;
/// Memory kept back for the rest of the process (bytes): thread stacks, the
/// allocator's per-thread arenas (address space under `ulimit -v`), the fit's buffers.
pub(super) const PROCESS_RESERVE: u64 = 256 << 20;

/// The memory this process may still take (bytes), if the system says: the least
/// of the available memory (`MemAvailable`), the cgroup's limit less its use, and
/// the address-space limit (`ulimit -v`) less the process' size.
///
/// ```
/// if let Some(m) = dockcal::io::log::available_memory() {
///     assert!(m > 0);
/// }
/// ```
pub fn available_memory() -> Option<u64> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let field = |text: &str, key: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        line[key.len()..].split_whitespace().next()?.parse().ok()
    };
    let mut out: Option<u64> = None;
    let mut take = |v: Option<u64>| {
        if let Some(v) = v {
            out = Some(out.map_or(v, |o| o.min(v)));
        }
    };
    take(
        read("/proc/meminfo")
            .and_then(|t| field(&t, "MemAvailable:"))
            .map(|kb| kb * 1024),
    );
    let cg_max = read("/sys/fs/cgroup/memory.max").and_then(|t| t.trim().parse::<u64>().ok());
    let cg_cur = read("/sys/fs/cgroup/memory.current").and_then(|t| t.trim().parse::<u64>().ok());
    take(cg_max.map(|m| m.saturating_sub(cg_cur.unwrap_or(0))));
    let vm = read("/proc/self/status")
        .and_then(|t| field(&t, "VmSize:"))
        .map(|kb| kb * 1024);
    let limit = read("/proc/self/limits").and_then(|t| {
        let l = t.lines().find(|l| l.starts_with("Max address space"))?;
        l["Max address space".len()..]
            .split_whitespace()
            .next()?
            .parse::<u64>()
            .ok()
    });
    take(limit.map(|l| l.saturating_sub(vm.unwrap_or(0))));
    out
}

/// The memory `rows` rows of `row_bytes` ([`LogRows::row_bytes`]) take while read
/// and fitted (bytes).
pub(super) fn rows_memory(rows: u64, row_bytes: u64) -> u64 {
    rows.saturating_mul((row_bytes + FIT_ROW_BYTES) * ROW_MEMORY_QUARTERS / 4)
}

/// The error when the rows will not fit in `limit` bytes.
pub(super) fn too_large(
    path: &Path,
    rows: u64,
    limit: u64,
    whole: bool,
    row_bytes: u64,
) -> IoError {
    IoError::TooLarge {
        path: path.to_path_buf(),
        rows,
        need_mb: rows_memory(rows, row_bytes) / (1 << 20),
        available_mb: limit / (1 << 20),
        whole,
    }
}
