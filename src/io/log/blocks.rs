//! The batch reader: the input read once, front to back, in blocks that end at a record
//! end, a batch of blocks parsed in parallel while the next is read, and the rows
//! appended within the memory budget.

use super::columns::Layout;
use super::memory::{available_memory, rows_memory, too_large, PROCESS_RESERVE};
use super::row::{parse_block, BlockRows};
use super::{LogOptions, MAX_RECORD_BYTES};
use crate::io::records::{self, Splitter};
use crate::io::IoError;
use crate::rig::LogRows;
use rayon::prelude::*;
use std::io::Read;
use std::path::Path;

/// The size of the blocks parsed in parallel.
pub(super) const BLOCK: usize = 1 << 20;
/// How many blocks are read (while the batch before is parsed) before they
/// are parsed in parallel.
const BATCH: usize = 8;

/// Reads an input in blocks that each end at a record end (a line end
/// outside quotes), or at the end of the input.
pub(super) struct BlockReader<'a, R> {
    input: R,
    /// Bytes read past the last whole record.
    carry: Vec<u8>,
    /// Blocks already parsed, whose memory the next blocks reuse (fresh memory
    /// costs a page fault per 4 KiB).
    spare: Vec<Vec<u8>>,
    eof: bool,
    block: usize,
    /// The input, for errors.
    path: &'a Path,
    /// The line before the first block's first line, plus the line ends of the blocks returned.
    lines: usize,
}

impl<'a, R: Read> BlockReader<'a, R> {
    pub(super) fn new(input: R, block: usize, path: &'a Path, header_line: usize) -> Self {
        Self {
            input,
            carry: Vec::new(),
            spare: Vec::new(),
            eof: false,
            block: block.max(1),
            path,
            lines: header_line,
        }
    }

    /// The error for a record that grows past [`MAX_RECORD_BYTES`] without ending.
    fn too_long(&self) -> IoError {
        IoError::Syntax {
            path: self.path.to_path_buf(),
            line: self.lines + 1,
            column: 1,
            message: format!(
                "a record (a line, or a quoted field with its line ends) longer than {} bytes: expected a line end, or a closing quote",
                MAX_RECORD_BYTES
            ),
        }
    }

    /// Reads into `buf` until it is full or the input ends; returns the count.
    fn fill(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut got = 0;
        while got < buf.len() {
            match self.input.read(&mut buf[got..]) {
                Ok(0) => {
                    self.eof = true;
                    break;
                }
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(got)
    }

    /// The next block and the line before its first, or `None` at the end of the input.
    fn next_block(&mut self) -> Result<Option<(usize, Vec<u8>)>, IoError> {
        let read_err = |source| IoError::Read {
            path: self.path.to_path_buf(),
            source,
        };
        let mut buf = self.spare.pop().unwrap_or_default();
        buf.clear();
        buf.append(&mut self.carry);
        while !self.eof {
            let start = buf.len();
            buf.resize(start + self.block, 0);
            let got = self.fill(&mut buf[start..]).map_err(read_err)?;
            buf.truncate(start + got);
            let whole = records::whole_records_len(&buf);
            if whole.is_none() && buf.len() > self.block + MAX_RECORD_BYTES {
                return Err(self.too_long());
            }
            if self.eof {
                break;
            }
            if let Some(k) = whole {
                self.carry.extend_from_slice(&buf[k..]);
                buf.truncate(k);
                let first = self.lines;
                self.lines += memchr::memchr_iter(b'\n', &buf).count();
                return Ok(Some((first, buf)));
            }
        }
        Ok((!buf.is_empty()).then_some((self.lines, buf)))
    }

    /// Gives back blocks that were parsed, for their memory.
    fn recycle(&mut self, blocks: Vec<(usize, Vec<u8>)>) {
        self.spare.extend(blocks.into_iter().map(|(_, b)| b));
    }

    /// Up to `n` next blocks (none at the end of the input).
    fn next_batch(&mut self, n: usize) -> Result<Vec<(usize, Vec<u8>)>, IoError> {
        let mut blocks = Vec::with_capacity(n);
        while blocks.len() < n {
            match self.next_block()? {
                Some(b) => blocks.push(b),
                None => break,
            }
        }
        Ok(blocks)
    }
}

/// The rows of a log and the rows skipped.
pub(super) type Rows = (LogRows, Vec<IoError>);

/// Reads and parses the rows after the header: each batch of blocks is
/// parsed in parallel on a second thread while this one appends the batch
/// before it and reads the next. The blocks' bytes and rows are reused from
/// batch to batch.
pub(super) fn read_rows<R: Read>(
    path: &Path,
    blocks: &mut BlockReader<'_, R>,
    layout: &Layout,
    opts: LogOptions,
    size_hint: u64,
) -> Result<Rows, IoError> {
    let mut acc = (LogRows::new(), Vec::new());
    let budget = Budget {
        limit: opts
            .memory_limit
            .or_else(|| available_memory().map(|m| m.saturating_sub(PROCESS_RESERVE)))
            .unwrap_or(u64::MAX),
        size_hint,
        row_bytes: LogRows::row_bytes(layout.sigma.is_some()) as u64,
    };
    // A short first batch, so that parsing starts early.
    let mut batch = blocks.next_batch(2)?;
    // The batch parsed but not yet appended, and its first block's length.
    let mut pending: Option<(Vec<BlockRows>, usize)> = None;
    // Rows of blocks already appended, emptied for the next blocks.
    let mut spare: Vec<LogRows> = Vec::new();
    while !batch.is_empty() {
        let first_bytes = batch[0].1.len();
        let into: Vec<LogRows> = (0..batch.len())
            .map(|_| spare.pop().unwrap_or_default())
            .collect();
        let (parsed, appended, next) = std::thread::scope(|sc| {
            let parse = sc.spawn(|| {
                batch
                    .par_iter()
                    .zip(into)
                    .map(|((first, b), rows)| {
                        let split = Splitter::for_text(b);
                        parse_block(path, b, *first, layout, opts.skip_bad_rows, split, rows)
                    })
                    .collect::<Vec<BlockRows>>()
            });
            let appended = match pending.take() {
                Some((p, bytes)) => absorb(path, &mut acc, p, bytes, opts, &budget, &mut spare),
                None => Ok(()),
            };
            let next = match appended {
                Ok(()) => blocks.next_batch(BATCH),
                Err(_) => Ok(Vec::new()),
            };
            let parsed = parse
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p));
            (parsed, appended, next)
        });
        appended?;
        pending = Some((parsed, first_bytes));
        blocks.recycle(std::mem::replace(&mut batch, next?));
    }
    if let Some((p, bytes)) = pending {
        absorb(path, &mut acc, p, bytes, opts, &budget, &mut spare)?;
    }
    Ok(acc)
}

/// The memory the rows may take.
pub(super) struct Budget {
    /// Bytes the rows may take.
    limit: u64,
    /// The input's size (bytes; 0 when unknown).
    size_hint: u64,
    /// Bytes a row takes.
    row_bytes: u64,
}

/// Appends a parsed batch (whose first block had `first_bytes` bytes) to the
/// rows and the rows skipped, the blocks' emptied rows to `spare`; at the first
/// batch reserves room for the whole input. An error when the rows would pass
/// the budget, or a row is bad and not to be skipped.
pub(super) fn absorb(
    path: &Path,
    (rows, skipped): &mut Rows,
    parsed: Vec<BlockRows>,
    first_bytes: usize,
    opts: LogOptions,
    budget: &Budget,
    spare: &mut Vec<LogRows>,
) -> Result<(), IoError> {
    let Budget {
        limit,
        size_hint,
        row_bytes,
    } = *budget;
    if rows.is_empty() {
        let per_byte = parsed[0].rows.len() as f64 / first_bytes.max(1) as f64;
        let est = (size_hint as f64 * per_byte * 1.02) as usize;
        if rows_memory(est as u64, row_bytes) > limit {
            return Err(too_large(path, est as u64, limit, true, row_bytes));
        }
        if rows
            .try_reserve(est.min(size_hint as usize / 8 + 16))
            .is_err()
        {
            return Err(too_large(path, est as u64, limit, true, row_bytes));
        }
    }
    let after: usize = rows.len() + parsed.iter().map(|b| b.rows.len()).sum::<usize>();
    if rows_memory(after as u64, row_bytes) > limit {
        return Err(too_large(path, after as u64, limit, false, row_bytes));
    }
    for b in parsed {
        for e in b.errs {
            if !opts.skip_bad_rows {
                return Err(e);
            }
            skipped.push(e);
        }
        let mut block = b.rows;
        rows.append_from(&mut block);
        spare.push(block);
    }
    Ok(())
}
