//! Provenance: where a file dockcal writes comes from.
//!
//! `calibration.json` and `verify.json` carry a [`Provenance`] object (under
//! the key `provenance`): the run id, the dockcal version and the git commit
//! it was built from, the command line, and the SHA-256 of every input, so
//! that a folder written step by step (`calibrate`, then `compensate`, then
//! `verify`) traces back to its log and problem file as a `run` folder does.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// The dockcal version (Cargo's package version).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The git commit dockcal was built from (`git rev-parse HEAD` at build time),
/// `unknown` when it was not built in its own git checkout.
pub const GIT_COMMIT: &str = env!("DOCKCAL_GIT_COMMIT");

/// An input file as a record of it: its path and the SHA-256 of its bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInput {
    /// The path given (`builtin:...` for a file compiled into dockcal).
    pub path: String,
    /// SHA-256 of its bytes (hex); `None` for the standard input.
    pub sha256: Option<String>,
    /// Its size (bytes); `None` for the standard input.
    pub bytes: Option<u64>,
}

impl RunInput {
    /// The record of bytes already read from `path`.
    ///
    /// ```
    /// let i = dockcal::io::provenance::RunInput::of_bytes(std::path::Path::new("x.csv"), b"abc");
    /// assert_eq!(i.sha256.as_deref(), Some("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"));
    /// assert_eq!((i.path.as_str(), i.bytes), ("x.csv", Some(3)));
    /// ```
    pub fn of_bytes(path: &Path, bytes: &[u8]) -> Self {
        Self {
            path: path.display().to_string(),
            sha256: Some(super::table::sha256_hex(bytes)),
            bytes: Some(bytes.len() as u64),
        }
    }

    /// The record of the file at `path` (read again here; a built-in file by
    /// its compiled-in bytes). The standard input, a FIFO or another file that
    /// is not regular, or one that cannot be read, is recorded by its path alone.
    ///
    /// ```
    /// let i = dockcal::io::provenance::RunInput::of_file(std::path::Path::new("-"));
    /// assert_eq!((i.sha256, i.bytes), (None, None));
    /// let p = dockcal::io::provenance::RunInput::of_file(&dockcal::io::builtin::sample_log());
    /// assert_eq!(p.sha256.map(|h| h.len()), Some(64));
    /// ```
    pub fn of_file(path: &Path) -> Self {
        // Only a regular file (or a built-in one) is read again: a second read of the
        // standard input or a FIFO would wait for bytes that never come.
        let regular =
            || !super::is_stdin(path) && std::fs::metadata(path).is_ok_and(|m| m.is_file());
        let digest = match super::builtin::lookup(path) {
            Some(text) => Some(Self::of_bytes(path, text.as_bytes())),
            None => regular().then(|| Self::of_stream(path).ok()).flatten(),
        };
        digest.unwrap_or_else(|| Self {
            path: path.display().to_string(),
            sha256: None,
            bytes: None,
        })
    }

    /// The file hashed as it is read, a megabyte at a time: a log of gigabytes is
    /// never held in memory a second time for its hash.
    fn of_stream(path: &Path) -> std::io::Result<Self> {
        let file = std::fs::File::open(path)?;
        let mut hashing = Hashing::new(std::io::BufReader::with_capacity(1 << 20, file));
        std::io::copy(&mut hashing, &mut std::io::sink())?;
        Ok(hashing.input(path))
    }
}

/// A reader that hashes the bytes read through it, so that a file is hashed
/// as it is read for its own use (the log reader) and not read again.
///
/// ```
/// use std::io::Read;
/// let mut h = dockcal::io::provenance::Hashing::new(&b"abc"[..]);
/// let mut s = String::new();
/// h.read_to_string(&mut s).unwrap();
/// let p = std::path::Path::new("x.csv");
/// assert_eq!(h.input(p), dockcal::io::provenance::RunInput::of_bytes(p, b"abc"));
/// ```
pub struct Hashing<R> {
    inner: R,
    hasher: sha2::Sha256,
    bytes: u64,
}

impl<R> Hashing<R> {
    /// Hashes what is read from `inner`.
    pub fn new(inner: R) -> Self {
        use sha2::Digest;
        Self {
            inner,
            hasher: sha2::Sha256::new(),
            bytes: 0,
        }
    }

    /// The record of the bytes read so far, as from `path`.
    pub fn input(self, path: &Path) -> RunInput {
        use sha2::Digest;
        RunInput {
            path: path.display().to_string(),
            sha256: Some(super::table::hex(&self.hasher.finalize())),
            bytes: Some(self.bytes),
        }
    }
}

impl<R: std::io::Read> std::io::Read for Hashing<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        use sha2::Digest;
        let n = self.inner.read(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }
}

/// Where a result comes from: the run, the program, and its inputs.
///
/// ```
/// use dockcal::io::provenance::{Provenance, RunInput};
/// let mut p = Provenance::new("20261213T203128Z-1a2b3c4d", "dockcal calibrate log.csv");
/// p.log = Some(RunInput::of_bytes(std::path::Path::new("log.csv"), b"psi_deg\n"));
/// assert_eq!(p.dockcal_version, dockcal::io::provenance::VERSION);
/// let back: Provenance = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
/// assert_eq!(back, p);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The run id of the set of files written together (`YYYYMMDDTHHMMSSZ-HASH8`).
    pub run_id: String,
    /// The dockcal version that wrote the file.
    pub dockcal_version: String,
    /// The git commit it was built from (`unknown` outside a git checkout).
    pub git_commit: String,
    /// The command line (`dockcal ...`).
    pub command: String,
    /// When the file was made (UTC, ISO 8601).
    pub written_utc: String,
    /// The rig log fitted (for `verify.json`: the calibration's log, when known).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log: Option<RunInput>,
    /// The problem file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub problem: Option<RunInput>,
    /// The calibration read (`verify.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<RunInput>,
    /// The table verified (`verify.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table: Option<RunInput>,
    /// The log measured with the table applied (`verify.json` of `verify --log`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured_log: Option<RunInput>,
}

impl Provenance {
    /// The provenance of run `run_id` by `command`, made now, without inputs.
    pub fn new(run_id: &str, command: &str) -> Self {
        Self {
            run_id: run_id.to_string(),
            dockcal_version: VERSION.to_string(),
            git_commit: GIT_COMMIT.to_string(),
            command: command.to_string(),
            written_utc: super::output::utc_iso(std::time::SystemTime::now()),
            log: None,
            problem: None,
            calibration: None,
            table: None,
            measured_log: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_commit_is_a_full_hash_or_unknown() {
        let hex = GIT_COMMIT.len() == 40 && GIT_COMMIT.bytes().all(|b| b.is_ascii_hexdigit());
        assert!(hex || GIT_COMMIT == "unknown", "{GIT_COMMIT}");
    }

    #[test]
    fn a_file_is_recorded_by_the_hash_of_its_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log.csv");
        std::fs::write(&p, b"abc").unwrap();
        let i = RunInput::of_file(&p);
        assert_eq!(
            i.sha256.as_deref(),
            Some("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
        );
        assert_eq!(i.bytes, Some(3));
        let missing = RunInput::of_file(&dir.path().join("none.csv"));
        assert_eq!((missing.sha256, missing.bytes), (None, None));
        // A folder is not read.
        assert_eq!(RunInput::of_file(dir.path()).sha256, None);
    }

    #[test]
    fn a_file_longer_than_the_read_buffer_hashes_as_its_bytes_do() {
        // 2.5 MiB, so that the stream is hashed in three reads, the last a partial one;
        // compared with the whole bytes hashed at once (the FIPS-checked function).
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("long.csv");
        let bytes: Vec<u8> = (0..(5usize << 19)).map(|i| (i * 31 % 251) as u8).collect();
        std::fs::write(&p, &bytes).unwrap();
        assert_eq!(RunInput::of_file(&p), RunInput::of_bytes(&p, &bytes));
    }
}
