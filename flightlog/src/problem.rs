//! Damage found in a file, by kind: what every command reports, counts and exits 3 on.

use std::fmt;

/// What kind of damage a [`Problem`] (or an [`crate::Error::At`]) is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ProblemKind {
    /// The file stops inside a record, or after the last complete record without its end.
    Truncated,
    /// A record whose length is still the writer's placeholder: the writer stopped while
    /// writing it (crash, kill, full disk).
    Unfinished,
    /// A chunk, summary or attachment whose bytes fail their CRC.
    BadCrc,
    /// Bytes that are not a record where one should be, a length that cannot be true, or a
    /// record that does not parse.
    BadRecord,
    /// A chunk that does not decompress, or in a compression this reader does not know.
    BadCompression,
    /// A summary index that points at the wrong record.
    BadIndex,
    /// A message on a channel the file never defines.
    UnknownChannel,
    /// One of our topics holding another type than ours.
    SchemaMismatch,
    /// A message whose bytes do not decode as its type.
    Undecodable,
    /// A second message for the same frame on a per-frame topic.
    Duplicate,
    /// The operating system failed a read.
    Io,
}

impl ProblemKind {
    /// Every kind, in the order above.
    pub const ALL: [ProblemKind; 11] = [
        ProblemKind::Truncated,
        ProblemKind::Unfinished,
        ProblemKind::BadCrc,
        ProblemKind::BadRecord,
        ProblemKind::BadCompression,
        ProblemKind::BadIndex,
        ProblemKind::UnknownChannel,
        ProblemKind::SchemaMismatch,
        ProblemKind::Undecodable,
        ProblemKind::Duplicate,
        ProblemKind::Io,
    ];

    /// The kind's stable name in JSON output (`snake_case`).
    pub fn as_str(self) -> &'static str {
        match self {
            ProblemKind::Truncated => "truncated",
            ProblemKind::Unfinished => "unfinished",
            ProblemKind::BadCrc => "bad_crc",
            ProblemKind::BadRecord => "bad_record",
            ProblemKind::BadCompression => "bad_compression",
            ProblemKind::BadIndex => "bad_index",
            ProblemKind::UnknownChannel => "unknown_channel",
            ProblemKind::SchemaMismatch => "schema_mismatch",
            ProblemKind::Undecodable => "undecodable",
            ProblemKind::Duplicate => "duplicate",
            ProblemKind::Io => "io",
        }
    }
}

impl fmt::Display for ProblemKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Something wrong at a place in the file that reading went past.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Byte offset of the record concerned.
    pub offset: u64,
    /// What kind of damage.
    pub kind: ProblemKind,
    /// What is wrong and what was lost, in words.
    pub what: String,
}

impl Problem {
    /// A problem of `kind` at `offset`.
    pub fn new(offset: u64, kind: ProblemKind, what: impl Into<String>) -> Self {
        Self {
            offset,
            kind,
            what: what.into(),
        }
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "byte {}: {}", self.offset, self.what)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kind_names_are_distinct_snake_case() {
        let names: std::collections::BTreeSet<_> =
            ProblemKind::ALL.iter().map(|k| k.as_str()).collect();
        assert_eq!(names.len(), ProblemKind::ALL.len());
        for name in names {
            assert!(name.chars().all(|c| c.is_ascii_lowercase() || c == '_'));
        }
    }
}
