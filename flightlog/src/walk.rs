//! The front-to-back walk of a data section, with resynchronisation past damage.
//!
//! This is the I/O half of reading: it reads record heads and bodies from the file, and hands
//! the bytes to [`crate::framing`] to check and decode. When a record head cannot be true
//! (garbage, an impossible length) the walk looks for the next chunk that is whole and decodes,
//! and goes on from there; the bytes between are reported as one problem.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use mcap::records::op;

use crate::Result;
use crate::framing::{
    self, Found, MAX_RECORD_BYTES, MIN_CHUNK_BODY_BYTES, RECORD_HEAD_BYTES, RecordHead, opcode_name,
};
use crate::problem::{Problem, ProblemKind};
use crate::reader::{Integrity, io_error};

/// Reads `buf.len()` bytes or up to the end of the reader.
pub(crate) fn read_up_to(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while let Some(rest) = buf.get_mut(filled..).filter(|rest| !rest.is_empty()) {
        match reader.read(rest) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// One record read from a file.
#[derive(Debug)]
pub(crate) enum ReadRecord {
    /// A whole record.
    Record { opcode: u8, body: Vec<u8> },
    /// Clean end of the file at a record boundary.
    End,
    /// The record cannot be read: cut, impossible, or the read failed (kind `Io`).
    Bad(Problem),
}

/// Reads one record from the reader's position, which is `offset` in a file of `file_len`
/// bytes. The body is allocated only once its length is known to fit in the file.
pub(crate) fn read_record(reader: &mut impl Read, offset: u64, file_len: u64) -> ReadRecord {
    let remaining = file_len.saturating_sub(offset);
    if remaining == 0 {
        return ReadRecord::End;
    }
    let io =
        |e: std::io::Error| ReadRecord::Bad(Problem::new(offset, ProblemKind::Io, e.to_string()));
    let mut head = [0u8; 9];
    match read_up_to(reader, &mut head) {
        Ok(9) => {}
        Ok(n) => {
            return ReadRecord::Bad(Problem::new(
                offset,
                ProblemKind::Truncated,
                format!("record head cut after {n} of 9 bytes"),
            ));
        }
        Err(e) => return io(e),
    }
    let available = remaining.saturating_sub(RECORD_HEAD_BYTES);
    let head = match RecordHead::parse(&head).check(offset, available) {
        Ok(head) => head,
        Err(problem) => return ReadRecord::Bad(problem),
    };
    let mut body = vec![0u8; head.len as usize];
    match read_up_to(reader, &mut body) {
        Ok(n) if n as u64 == head.len => ReadRecord::Record {
            opcode: head.opcode,
            body,
        },
        Ok(n) => ReadRecord::Bad(Problem::new(
            offset,
            ProblemKind::Truncated,
            format!(
                "{} record of {} bytes cut after {n}",
                opcode_name(head.opcode),
                head.len
            ),
        )),
        Err(e) => io(e),
    }
}

/// Reads the whole record at `offset`: (opcode, body).
pub(crate) fn read_record_at(
    file: &mut File,
    offset: u64,
    file_len: u64,
) -> Result<(u8, Vec<u8>), Problem> {
    file.seek(SeekFrom::Start(offset))
        .map_err(|e| Problem::new(offset, ProblemKind::Io, e.to_string()))?;
    match read_record(file, offset, file_len) {
        ReadRecord::Record { opcode, body } => Ok((opcode, body)),
        ReadRecord::End => Err(Problem::new(
            offset,
            ProblemKind::BadIndex,
            "record expected, end of file found",
        )),
        ReadRecord::Bad(problem) => Err(problem),
    }
}

/// What walking the data section finds, in file order.
#[derive(Debug)]
pub(crate) enum Walked {
    /// A record's content.
    Found(Found),
    /// Damage read past.
    Problem(Problem),
    /// The walk is over, and how the data section ended.
    End(Integrity),
}

/// Walks the data section record by record from the start of the file.
pub(crate) struct LinearWalk {
    reader: BufReader<File>,
    pos: u64,
    file_len: u64,
    pending: std::collections::VecDeque<Found>,
    finished: bool,
}

impl LinearWalk {
    /// A walk from the first record after the magic.
    pub fn new(path: &Path, file_len: u64) -> Result<Self> {
        let mut file = File::open(path).map_err(io_error(path))?;
        file.seek(SeekFrom::Start(mcap::MAGIC.len() as u64))
            .map_err(io_error(path))?;
        Ok(Self {
            reader: BufReader::with_capacity(1 << 20, file),
            pos: mcap::MAGIC.len() as u64,
            file_len,
            pending: Default::default(),
            finished: false,
        })
    }

    fn end(&mut self, integrity: Integrity) -> Option<Walked> {
        self.finished = true;
        Some(Walked::End(integrity))
    }

    fn truncated(&mut self, problem: Problem) -> Option<Walked> {
        self.end(Integrity::Truncated {
            offset: problem.offset,
            kind: problem.kind,
            reason: problem.what,
        })
    }

    /// The offset of the next chunk record at or after `from` that is whole and decodes, if
    /// any. Candidates are bytes 0x06 followed by a length that fits in the file; most random
    /// bytes fail that test, so only a few candidates are read and decoded.
    fn resync(&self, from: u64) -> Option<u64> {
        const BLOCK: usize = 1 << 20;
        let mut file = self.reader.get_ref().try_clone().ok()?;
        let mut probe = file.try_clone().ok()?;
        let mut block = vec![0u8; BLOCK + 8];
        let mut start = from;
        while start + RECORD_HEAD_BYTES <= self.file_len {
            file.seek(SeekFrom::Start(start)).ok()?;
            let got = read_up_to(&mut file, &mut block).ok()?;
            if got < 9 {
                return None;
            }
            for i in 0..got.saturating_sub(8).min(BLOCK) {
                if block.get(i) != Some(&op::CHUNK) {
                    continue;
                }
                let len = u64::from_le_bytes(block.get(i + 1..i + 9)?.try_into().ok()?);
                let at = start + i as u64;
                if len < MIN_CHUNK_BODY_BYTES
                    || len > self.file_len.saturating_sub(at + RECORD_HEAD_BYTES)
                    || len > MAX_RECORD_BYTES
                {
                    continue;
                }
                probe.seek(SeekFrom::Start(at)).ok()?;
                if let ReadRecord::Record {
                    opcode: op::CHUNK,
                    body,
                } = read_record(&mut probe, at, self.file_len)
                    && framing::decode_chunk(&body, at).is_ok()
                {
                    return Some(at);
                }
            }
            start += BLOCK as u64;
        }
        None
    }
}

impl Iterator for LinearWalk {
    type Item = Walked;

    fn next(&mut self) -> Option<Walked> {
        loop {
            if let Some(found) = self.pending.pop_front() {
                return Some(Walked::Found(found));
            }
            if self.finished {
                return None;
            }
            let offset = self.pos;
            let (opcode, body) = match read_record(&mut self.reader, offset, self.file_len) {
                ReadRecord::Record { opcode, body } => (opcode, body),
                ReadRecord::End => {
                    return self.truncated(Problem::new(
                        offset,
                        ProblemKind::Truncated,
                        "the file ends after a complete record, without data end, summary or \
                         footer (the writer did not finish)",
                    ));
                }
                ReadRecord::Bad(problem) if problem.kind == ProblemKind::Io => {
                    return self.truncated(problem);
                }
                ReadRecord::Bad(problem) => match self.resync(offset + 1) {
                    // Damage in the middle of the file: skip to the next intact chunk.
                    Some(next) => {
                        self.pos = next;
                        if self.reader.seek(SeekFrom::Start(next)).is_err() {
                            return self.truncated(problem);
                        }
                        return Some(Walked::Problem(Problem::new(
                            problem.offset,
                            problem.kind,
                            format!(
                                "{}; {} bytes up to the next intact chunk at byte {next} skipped",
                                problem.what,
                                next - problem.offset
                            ),
                        )));
                    }
                    None => return self.truncated(problem),
                },
            };
            self.pos = offset + RECORD_HEAD_BYTES + body.len() as u64;
            match opcode {
                op::CHUNK => match framing::decode_chunk(&body, offset) {
                    Ok(found) => self.pending.extend(found),
                    Err(problem) => return Some(Walked::Problem(problem)),
                },
                op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA | op::ATTACHMENT => {
                    match framing::parse_record(opcode, &body) {
                        Ok(record) => {
                            if let Some(found) = framing::found_in_data(record, offset) {
                                return Some(Walked::Found(found));
                            }
                        }
                        Err(e) => {
                            return Some(Walked::Problem(Problem::new(
                                offset,
                                ProblemKind::BadRecord,
                                format!("{} record does not parse: {e}", opcode_name(opcode)),
                            )));
                        }
                    }
                }
                op::DATA_END | op::FOOTER => return self.end(Integrity::Complete),
                _ => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unfinished_record_says_so_in_words() {
        let mut bytes = vec![op::CHUNK];
        bytes.extend_from_slice(&u64::MAX.to_le_bytes());
        bytes.extend_from_slice(&[0u8; 100]);
        let len = bytes.len() as u64;
        match read_record(&mut std::io::Cursor::new(bytes), 0, len) {
            ReadRecord::Bad(problem) => {
                assert_eq!(problem.kind, ProblemKind::Unfinished);
                assert!(problem.what.contains("unfinished"), "{}", problem.what);
                assert!(!problem.what.contains("18446744073709551615"));
            }
            other => panic!("an unfinished chunk is bad, not {other:?}"),
        }
    }

    #[test]
    fn a_record_longer_than_the_file_is_not_allocated() {
        // A chunk head claiming 4 GiB in a 100-byte file: refused from the head alone.
        let mut bytes = vec![op::CHUNK];
        bytes.extend_from_slice(&(4u64 << 30).to_le_bytes());
        bytes.extend_from_slice(&[0u8; 91]);
        match read_record(&mut std::io::Cursor::new(bytes), 0, 100) {
            ReadRecord::Bad(problem) => assert_eq!(problem.kind, ProblemKind::Truncated),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_end_of_the_file_at_a_boundary_is_an_end() {
        assert!(matches!(
            read_record(&mut std::io::Cursor::new(Vec::new()), 10, 10),
            ReadRecord::End
        ));
    }
}
