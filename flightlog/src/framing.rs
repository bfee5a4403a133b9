//! MCAP record framing and chunk decoding, sans I/O: bytes in, records out.
//!
//! Nothing here opens a file. The walk ([`crate::walk`]) and the indexed reader read bytes from
//! the file and hand them here; every length read from those bytes is checked against the bytes
//! really there before anything is allocated from it, and every failure is a [`Problem`] with
//! its kind, never a panic.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Read;

use mcap::records::{Record, op};

use crate::problem::{Problem, ProblemKind};
use crate::reader::{AttachmentInfo, RawMessage};

/// Records longer than this are taken as corruption, not data.
pub(crate) const MAX_RECORD_BYTES: u64 = 1 << 32;

/// Bytes of a record's opcode and length.
pub(crate) const RECORD_HEAD_BYTES: u64 = 9;

/// Bytes of a footer record: opcode, length, summary start, summary offset start, CRC.
pub(crate) const FOOTER_RECORD_BYTES: u64 = 1 + 8 + 8 + 8 + 4;

/// The smallest chunk record body: three times, size, CRC, empty compression string, records
/// length.
pub(crate) const MIN_CHUNK_BODY_BYTES: u64 = 8 + 8 + 8 + 4 + 4 + 8;

/// A record's name for messages, e.g. `chunk`, `unknown opcode 0x2a`.
pub(crate) fn opcode_name(opcode: u8) -> String {
    let name = match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        0x80.. => "private",
        _ => return format!("unknown opcode {opcode:#04x}"),
    };
    name.to_string()
}

/// One field of a record's layout, as far as lengths go.
#[derive(Clone, Copy)]
enum Field {
    /// A fixed-size integer of this many bytes.
    Fixed(usize),
    /// A string or byte array with a u32 length prefix.
    Bytes32,
    /// A byte array with a u64 length prefix.
    Bytes64,
    /// A map or array with a u32 byte-length prefix, of entries laid out as given.
    Map(&'static [Field]),
    /// The rest of the body.
    Rest,
}

use Field::{Bytes32, Bytes64, Fixed, Map, Rest};

/// The layout of each record type the reader parses (MCAP specification, "Records").
fn layout(opcode: u8) -> Option<&'static [Field]> {
    const STR_MAP: Field = Map(&[Bytes32, Bytes32]);
    Some(match opcode {
        op::HEADER => &[Bytes32, Bytes32],
        op::FOOTER => &[Fixed(8), Fixed(8), Fixed(4)],
        op::SCHEMA => &[Fixed(2), Bytes32, Bytes32, Bytes32],
        op::CHANNEL => &[Fixed(2), Fixed(2), Bytes32, Bytes32, STR_MAP],
        op::MESSAGE => &[Fixed(2), Fixed(4), Fixed(8), Fixed(8), Rest],
        op::CHUNK => &[Fixed(8), Fixed(8), Fixed(8), Fixed(4), Bytes32, Bytes64],
        op::MESSAGE_INDEX => &[Fixed(2), Map(&[Fixed(8), Fixed(8)])],
        op::CHUNK_INDEX => &[
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Map(&[Fixed(2), Fixed(8)]),
            Fixed(8),
            Bytes32,
            Fixed(8),
            Fixed(8),
        ],
        op::ATTACHMENT => &[Fixed(8), Fixed(8), Bytes32, Bytes32, Bytes64, Fixed(4)],
        op::ATTACHMENT_INDEX => &[
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Bytes32,
            Bytes32,
        ],
        op::STATISTICS => &[
            Fixed(8),
            Fixed(2),
            Fixed(4),
            Fixed(4),
            Fixed(4),
            Fixed(4),
            Fixed(8),
            Fixed(8),
            Map(&[Fixed(2), Fixed(8)]),
        ],
        op::METADATA => &[Bytes32, STR_MAP],
        op::METADATA_INDEX => &[Fixed(8), Fixed(8), Bytes32],
        op::SUMMARY_OFFSET => &[Fixed(1), Fixed(8), Fixed(8)],
        op::DATA_END => &[Fixed(4)],
        _ => return None,
    })
}

/// Walks `fields` over `bytes` from `at`, checking every length against the bytes there;
/// returns where the fields end.
fn check_fields(fields: &[Field], bytes: &[u8], mut at: usize) -> Result<usize, String> {
    let take = |at: usize, n: u64, what: &str| -> Result<usize, String> {
        let left = bytes.len().saturating_sub(at) as u64;
        if n > left {
            Err(format!("{what} of {n} bytes where {left} are left"))
        } else {
            Ok(at + n as usize)
        }
    };
    let length = |at: usize, n: usize| -> Result<u64, String> {
        let field = bytes
            .get(at..at + n)
            .ok_or_else(|| format!("record ends inside a {n}-byte length"))?;
        let mut buf = [0u8; 8];
        buf.get_mut(..n)
            .ok_or("bad length width")?
            .copy_from_slice(field);
        Ok(u64::from_le_bytes(buf))
    };
    for field in fields {
        at = match *field {
            Fixed(n) => {
                let left = bytes.len().saturating_sub(at);
                if n > left {
                    return Err(format!(
                        "the record ends before a {n}-byte field ({left} bytes left)"
                    ));
                }
                at + n
            }
            Bytes32 => {
                let n = length(at, 4)?;
                take(at + 4, n, "a string or byte array")?
            }
            Bytes64 => {
                let n = length(at, 8)?;
                take(at + 8, n, "a byte array")?
            }
            Map(entry) => {
                let n = length(at, 4)?;
                let end = take(at + 4, n, "a map")?;
                let inner = bytes.get(..end).ok_or("map overruns the record")?;
                let mut pos = at + 4;
                while pos < end {
                    pos = check_fields(entry, inner, pos)?;
                }
                end
            }
            Rest => bytes.len(),
        };
    }
    Ok(at)
}

/// Parses a record body as the `mcap` crate does, after checking every length in it against
/// the bytes really there: the crate reserves a string's claimed length before reading it (a
/// 4 GiB claim in a 100-byte record), and slices some records without checking (an attachment
/// shorter than its CRC panics).
pub(crate) fn parse_record(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    if let Some(fields) = layout(opcode) {
        check_fields(fields, body, 0)?;
    }
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

/// A record's opcode and the length of its body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RecordHead {
    pub opcode: u8,
    pub len: u64,
}

impl RecordHead {
    /// Reads the nine head bytes.
    pub fn parse(head: &[u8; 9]) -> Self {
        let [opcode, l0, l1, l2, l3, l4, l5, l6, l7] = *head;
        Self {
            opcode,
            len: u64::from_le_bytes([l0, l1, l2, l3, l4, l5, l6, l7]),
        }
    }

    /// Whether a record with this head at `offset` can be true, with `available` bytes after
    /// its head in the file: the opcode is one a data section holds (a defined or private one),
    /// the length is not the writer's placeholder, fits in the file and is not absurd.
    pub fn check(self, offset: u64, available: u64) -> Result<Self, Problem> {
        let name = opcode_name(self.opcode);
        if self.opcode == 0 || (0x10..0x80).contains(&self.opcode) {
            return Err(Problem::new(
                offset,
                ProblemKind::BadRecord,
                format!("{name} where a record should start: corrupt data"),
            ));
        }
        if self.len == u64::MAX {
            // The mcap writer puts this placeholder in a record's length until the record is
            // complete: the writer stopped (crash, kill, full disk) while writing it.
            return Err(Problem::new(
                offset,
                ProblemKind::Unfinished,
                format!(
                    "unfinished {name} record (the writer stopped while writing it; \
                     {available} bytes of it are in the file)"
                ),
            ));
        }
        if self.len > available {
            return Err(Problem::new(
                offset,
                ProblemKind::Truncated,
                format!(
                    "{name} record of {} bytes cut after {available} bytes",
                    self.len
                ),
            ));
        }
        if self.len > MAX_RECORD_BYTES {
            return Err(Problem::new(
                offset,
                ProblemKind::BadRecord,
                format!("{name} record claims {} bytes: corrupt length", self.len),
            ));
        }
        Ok(self)
    }
}

/// One record found in a byte string: where, its opcode, its body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Framed<'a> {
    pub offset: u64,
    pub opcode: u8,
    pub body: &'a [u8],
}

/// The records of a byte string that holds whole records back to back (a chunk's records, a
/// summary section). `base` is the file offset the bytes stand for, `place` names them in
/// messages ("the chunk", "the summary"). A record that overruns the bytes ends the walk with
/// an error.
pub(crate) struct Records<'a> {
    rest: &'a [u8],
    offset: u64,
    place: &'static str,
    failed: bool,
}

impl<'a> Records<'a> {
    pub fn new(bytes: &'a [u8], base: u64, place: &'static str) -> Self {
        Self {
            rest: bytes,
            offset: base,
            place,
            failed: false,
        }
    }
}

impl<'a> Iterator for Records<'a> {
    type Item = Result<Framed<'a>, Problem>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.rest.is_empty() || self.failed {
            return None;
        }
        let offset = self.offset;
        let Some((head, tail)) = self.rest.split_first_chunk::<9>() else {
            self.failed = true;
            return Some(Err(Problem::new(
                offset,
                ProblemKind::BadRecord,
                format!(
                    "record head cut after {} of 9 bytes inside {}",
                    self.rest.len(),
                    self.place
                ),
            )));
        };
        let head = RecordHead::parse(head);
        if head.len > tail.len() as u64 {
            self.failed = true;
            return Some(Err(Problem::new(
                offset,
                ProblemKind::BadRecord,
                format!(
                    "{} record of {} bytes overruns {} ({} bytes left)",
                    opcode_name(head.opcode),
                    head.len,
                    self.place,
                    tail.len()
                ),
            )));
        }
        let (body, next) = tail.split_at(head.len as usize);
        self.rest = next;
        self.offset = offset + RECORD_HEAD_BYTES + head.len;
        Some(Ok(Framed {
            offset,
            opcode: head.opcode,
            body,
        }))
    }
}

/// What the data section holds, in file order, as the walk and the chunk decoder find it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Found {
    Schema {
        id: u16,
        name: String,
        encoding: String,
        data: Vec<u8>,
    },
    Channel(mcap::records::Channel),
    Message(RawMessage),
    Chunk {
        compression: String,
    },
    Metadata {
        name: String,
        map: BTreeMap<String, String>,
    },
    Attachment(AttachmentInfo),
}

/// Decodes a whole chunk record body found at `offset`; any failure discards the whole chunk
/// (its records cannot be trusted once one of them is wrong).
///
/// Decompression, CRC check and record framing are done here rather than by the `mcap` crate's
/// chunk reader, which panics on some corrupt chunks. The uncompressed size the header claims
/// is checked against a ratio of the compressed bytes before anything is allocated from it.
pub(crate) fn decode_chunk(body: &[u8], offset: u64) -> Result<Vec<Found>, Problem> {
    let problem = |kind, what: String| {
        Problem::new(
            offset,
            kind,
            format!("{what}; the chunk's messages are lost"),
        )
    };
    let record = parse_record(op::CHUNK, body).map_err(|e| {
        problem(
            ProblemKind::BadRecord,
            format!("chunk of {} bytes does not parse: {e}", body.len()),
        )
    })?;
    let Record::Chunk { header, data } = record else {
        return Err(problem(
            ProblemKind::BadRecord,
            "chunk record does not parse as a chunk".to_string(),
        ));
    };
    let compression = header.compression.clone();
    let ceiling = (data.len() as u64).saturating_mul(1024).max(1 << 20);
    if header.uncompressed_size > ceiling.min(MAX_RECORD_BYTES) {
        return Err(problem(
            ProblemKind::BadRecord,
            format!(
                "chunk claims {} uncompressed bytes from {}: corrupt header",
                header.uncompressed_size,
                data.len()
            ),
        ));
    }
    let size = header.uncompressed_size as usize;
    let records: Cow<'_, [u8]> = match compression.as_str() {
        "" => data,
        "zstd" => zstd::bulk::decompress(&data, size)
            .map_err(|e| {
                problem(
                    ProblemKind::BadCompression,
                    format!("zstd chunk does not decompress: {e}"),
                )
            })?
            .into(),
        "lz4" => {
            let mut out = Vec::with_capacity(size);
            lz4::Decoder::new(&data[..])
                .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut out))
                .map_err(|e| {
                    problem(
                        ProblemKind::BadCompression,
                        format!("lz4 chunk does not decompress: {e}"),
                    )
                })?;
            out.into()
        }
        other => {
            return Err(problem(
                ProblemKind::BadCompression,
                format!("chunk compression {other:?} is not supported"),
            ));
        }
    };
    if records.len() != size {
        return Err(problem(
            ProblemKind::BadRecord,
            format!(
                "{compression} chunk holds {} bytes, its header says {size}",
                records.len()
            ),
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&records) != header.uncompressed_crc {
        return Err(problem(
            ProblemKind::BadCrc,
            format!("{compression} chunk fails its CRC check"),
        ));
    }
    let mut found = vec![Found::Chunk {
        compression: compression.clone(),
    }];
    for record in Records::new(&records, 0, "the chunk") {
        let record = record.map_err(|p| problem(p.kind, p.what))?;
        let parsed = parse_record(record.opcode, record.body).map_err(|e| {
            problem(
                ProblemKind::BadRecord,
                format!(
                    "{} record in the chunk does not parse: {e}",
                    opcode_name(record.opcode)
                ),
            )
        })?;
        found.extend(found_in_data(parsed, offset));
    }
    Ok(found)
}

/// What a record found outside or inside a chunk gives (chunks and indexes give nothing).
/// `offset` is the record's (or its chunk's) place in the file.
pub(crate) fn found_in_data(record: Record<'_>, offset: u64) -> Option<Found> {
    match record {
        Record::Schema { header, data } => Some(Found::Schema {
            id: header.id,
            name: header.name,
            encoding: header.encoding,
            data: data.into_owned(),
        }),
        Record::Channel(channel) => Some(Found::Channel(channel)),
        Record::Message { header, data } => Some(Found::Message(RawMessage {
            channel_id: header.channel_id,
            sequence: header.sequence,
            log_time_ns: header.log_time,
            publish_time_ns: header.publish_time,
            data: data.into_owned(),
            record_offset: offset,
        })),
        Record::Metadata(m) => Some(Found::Metadata {
            name: m.name,
            map: m.metadata,
        }),
        Record::Attachment { header, data, .. } => Some(Found::Attachment(AttachmentInfo {
            offset,
            name: header.name,
            media_type: header.media_type,
            log_time_ns: header.log_time,
            create_time_ns: header.create_time,
            data_len: data.len() as u64,
        })),
        _ => None,
    }
}

/// Checks an attachment record body against its CRC (when it has one) and returns what it
/// holds.
pub(crate) fn parse_attachment(
    body: &[u8],
    offset: u64,
) -> Result<(AttachmentInfo, Vec<u8>), Problem> {
    match parse_record(op::ATTACHMENT, body) {
        Ok(Record::Attachment { header, data, crc }) => {
            if crc != 0 {
                // The CRC covers the record's fields up to the CRC itself (records may carry
                // extra bytes after it).
                let crc_at =
                    8 + 8 + 4 + header.name.len() + 4 + header.media_type.len() + 8 + data.len();
                let covered = body.get(..crc_at).unwrap_or_default();
                if crc32fast::hash(covered) != crc {
                    return Err(Problem::new(
                        offset,
                        ProblemKind::BadCrc,
                        format!("attachment {:?} fails its CRC check", header.name),
                    ));
                }
            }
            let info = AttachmentInfo {
                offset,
                name: header.name,
                media_type: header.media_type,
                log_time_ns: header.log_time,
                create_time_ns: header.create_time,
                data_len: data.len() as u64,
            };
            Ok((info, data.into_owned()))
        }
        Ok(_) | Err(_) => Err(Problem::new(
            offset,
            ProblemKind::BadRecord,
            "attachment record does not parse",
        )),
    }
}

/// What the summary section holds, as far as reading uses it.
#[derive(Debug, Default)]
pub(crate) struct SummaryInfo {
    pub schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    pub channels: BTreeMap<u16, mcap::records::Channel>,
    pub chunk_indexes: Vec<mcap::records::ChunkIndex>,
    pub attachment_indexes: Vec<mcap::records::AttachmentIndex>,
    pub metadata_indexes: Vec<mcap::records::MetadataIndex>,
    pub stats: Option<mcap::records::Statistics>,
}

impl SummaryInfo {
    /// Whether the summary alone says where every message, channel, metadata record and
    /// attachment is, so the file can be read through it; otherwise why not (the file is then
    /// read front to back, which is not damage: the MCAP summary is optional in all of this).
    pub fn covers_the_data(&self) -> Result<(), String> {
        let stats = self.stats.as_ref().ok_or("no statistics record")?;
        if stats.chunk_count as usize != self.chunk_indexes.len() {
            return Err("not every chunk is in the chunk index".into());
        }
        if stats.message_count > 0 && self.chunk_indexes.is_empty() {
            return Err("messages outside chunks".into());
        }
        if stats.message_count != stats.channel_message_counts.values().sum::<u64>() {
            return Err("no per-channel message counts".into());
        }
        if (stats.metadata_count as usize) > self.metadata_indexes.len() {
            return Err("metadata records without an index".into());
        }
        if (stats.attachment_count as usize) > self.attachment_indexes.len() {
            return Err("attachments without an index".into());
        }
        if (stats.channel_count as usize) > self.channels.len()
            || (stats.schema_count as usize) > self.schemas.len()
        {
            return Err("channels or schemas not repeated in the summary".into());
        }
        for channel in self.channels.values() {
            if channel.schema_id != 0 && !self.schemas.contains_key(&channel.schema_id) {
                return Err(format!(
                    "channel {} refers to schema {} which the summary does not repeat",
                    channel.id, channel.schema_id
                ));
            }
        }
        for chunk in &self.chunk_indexes {
            if chunk.chunk_start_offset < mcap::MAGIC.len() as u64 {
                return Err("a chunk index points into the magic".into());
            }
        }
        Ok(())
    }
}

/// Parses the footer record and closing magic at the end of a file (the last
/// [`FOOTER_RECORD_BYTES`] + 8 bytes).
pub(crate) fn parse_footer(
    tail: &[u8; (FOOTER_RECORD_BYTES + 8) as usize],
) -> Result<mcap::records::Footer, String> {
    let (footer_bytes, end_magic) = tail.split_at(FOOTER_RECORD_BYTES as usize);
    if end_magic != mcap::MAGIC {
        return Err("the file does not end with the MCAP magic".into());
    }
    match footer_bytes.split_first() {
        Some((&op::FOOTER, rest)) if rest.get(..8) == Some(&20u64.to_le_bytes()[..]) => {
            match parse_record(op::FOOTER, rest.get(8..).unwrap_or_default()) {
                Ok(Record::Footer(footer)) => Ok(footer),
                _ => Err("the footer record does not parse".into()),
            }
        }
        _ => Err("no footer record before the closing magic".into()),
    }
}

/// Checks a summary section against the footer's CRC: it covers the section and the footer up
/// to (not including) its CRC field. A CRC of 0 means none was written.
pub(crate) fn check_summary_crc(
    section: &[u8],
    footer_bytes: &[u8],
    expected: u32,
) -> Result<(), String> {
    if expected == 0 {
        return Ok(());
    }
    let mut crc = crc32fast::Hasher::new();
    crc.update(section);
    crc.update(
        footer_bytes
            .get(..FOOTER_RECORD_BYTES as usize - 4)
            .unwrap_or_default(),
    );
    if crc.finalize() == expected {
        Ok(())
    } else {
        Err("the summary fails its CRC check".into())
    }
}

/// Parses a summary section starting at file offset `start` of a file of `file_len` bytes.
pub(crate) fn parse_summary(
    section: &[u8],
    start: u64,
    file_len: u64,
) -> Result<SummaryInfo, String> {
    let mut summary = SummaryInfo::default();
    for record in Records::new(section, start, "the summary") {
        let Framed {
            offset,
            opcode,
            body,
        } = record.map_err(|p| format!("byte {}: {}", p.offset, p.what))?;
        let unparsable = |e: String| {
            format!(
                "{} record at byte {offset} in the summary does not parse: {e}",
                opcode_name(opcode)
            )
        };
        match opcode {
            op::SCHEMA
            | op::CHANNEL
            | op::CHUNK_INDEX
            | op::ATTACHMENT_INDEX
            | op::METADATA_INDEX
            | op::STATISTICS => match parse_record(opcode, body).map_err(unparsable)? {
                Record::Schema { header, data } => {
                    summary
                        .schemas
                        .insert(header.id, (header.name, header.encoding, data.into_owned()));
                }
                Record::Channel(channel) => {
                    summary.channels.insert(channel.id, channel);
                }
                Record::ChunkIndex(index) => {
                    if index.chunk_start_offset.saturating_add(index.chunk_length) > file_len {
                        return Err(format!(
                            "chunk index points past the end of the file (byte {})",
                            index.chunk_start_offset
                        ));
                    }
                    summary.chunk_indexes.push(index);
                }
                Record::AttachmentIndex(index) => summary.attachment_indexes.push(index),
                Record::MetadataIndex(index) => summary.metadata_indexes.push(index),
                Record::Statistics(stats) => summary.stats = Some(stats),
                _ => {}
            },
            // Summary offsets and records this reader does not know are skipped.
            _ => {}
        }
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut out = vec![opcode];
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        out.extend_from_slice(body);
        out
    }

    fn string(s: &str) -> Vec<u8> {
        let mut out = (s.len() as u32).to_le_bytes().to_vec();
        out.extend_from_slice(s.as_bytes());
        out
    }

    /// A message record body: channel, sequence, log time, publish time, data.
    fn message(channel: u16, sequence: u32, data: &[u8]) -> Vec<u8> {
        let mut body = channel.to_le_bytes().to_vec();
        body.extend_from_slice(&sequence.to_le_bytes());
        body.extend_from_slice(&1_000u64.to_le_bytes());
        body.extend_from_slice(&1_000u64.to_le_bytes());
        body.extend_from_slice(data);
        record(op::MESSAGE, &body)
    }

    /// A chunk record body around `records`, uncompressed, with or without its CRC.
    fn chunk(records: &[u8], crc: bool) -> Vec<u8> {
        let mut body = 1_000u64.to_le_bytes().to_vec();
        body.extend_from_slice(&1_000u64.to_le_bytes());
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        let crc = if crc { crc32fast::hash(records) } else { 0 };
        body.extend_from_slice(&crc.to_le_bytes());
        body.extend_from_slice(&string(""));
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        body.extend_from_slice(records);
        body
    }

    #[test]
    fn a_string_claiming_more_than_the_record_is_refused_before_parsing() {
        // Schema id 1, a name claiming 4 GiB, in a 19-byte record.
        let mut body = 1u16.to_le_bytes().to_vec();
        body.extend_from_slice(&u32::MAX.to_le_bytes());
        body.extend_from_slice(b"sensor_msgs/x");
        let err = parse_record(op::SCHEMA, &body).unwrap_err();
        assert!(err.contains("4294967295 bytes where 13 are left"), "{err}");
    }

    #[test]
    fn an_attachment_shorter_than_its_crc_is_an_error_not_a_panic() {
        // Found by the fuzzer: the mcap crate slices `body[header..len - 4]` unchecked.
        let mut body = 0u64.to_le_bytes().to_vec();
        body.extend_from_slice(&0u64.to_le_bytes());
        body.extend(string("a"));
        body.extend(string("b"));
        body.extend_from_slice(&0u64.to_le_bytes()); // data length 0, then no CRC
        assert!(parse_record(op::ATTACHMENT, &body).is_err());
        body.extend_from_slice(&0u32.to_le_bytes());
        assert!(matches!(
            parse_record(op::ATTACHMENT, &body),
            Ok(Record::Attachment { .. })
        ));
    }

    #[test]
    fn a_map_entry_overrunning_its_map_is_refused() {
        // Metadata: name "m", then a map of 6 bytes holding a key that claims 9.
        let mut body = string("m");
        body.extend_from_slice(&6u32.to_le_bytes());
        body.extend_from_slice(&9u32.to_le_bytes());
        body.extend_from_slice(b"ke");
        body.extend_from_slice(b"yvalue!!!");
        assert!(parse_record(op::METADATA, &body).is_err());
        let mut good = string("m");
        let mut map = string("k");
        map.extend(string("v"));
        good.extend_from_slice(&(map.len() as u32).to_le_bytes());
        good.extend(map);
        assert!(matches!(
            parse_record(op::METADATA, &good),
            Ok(Record::Metadata(m)) if m.metadata["k"] == "v"
        ));
    }

    #[test]
    fn a_record_head_reads_opcode_and_length() {
        let bytes = record(op::MESSAGE, &[1, 2, 3]);
        let head: [u8; 9] = bytes[..9].try_into().unwrap();
        let head = RecordHead::parse(&head);
        assert_eq!(head, RecordHead { opcode: 5, len: 3 });
        assert_eq!(head.check(8, 3), Ok(head));
    }

    #[test]
    fn impossible_heads_are_typed() {
        let check = |opcode, len, available| RecordHead { opcode, len }.check(100, available);
        assert_eq!(check(0x00, 3, 10).unwrap_err().kind, ProblemKind::BadRecord);
        assert_eq!(check(0x42, 3, 10).unwrap_err().kind, ProblemKind::BadRecord);
        assert!(check(0x80, 3, 10).is_ok(), "private records are allowed");
        let cut = check(op::CHUNK, 11, 10).unwrap_err();
        assert_eq!(cut.kind, ProblemKind::Truncated);
        assert_eq!(cut.offset, 100);
        assert!(cut.what.contains("cut after 10 bytes"), "{}", cut.what);
        let unfinished = check(op::CHUNK, u64::MAX, 10).unwrap_err();
        assert_eq!(unfinished.kind, ProblemKind::Unfinished);
        assert!(
            !unfinished.what.contains("18446744073709551615"),
            "{}",
            unfinished.what
        );
        let absurd = check(op::CHUNK, MAX_RECORD_BYTES + 1, u64::MAX - 1).unwrap_err();
        assert_eq!(absurd.kind, ProblemKind::BadRecord);
    }

    #[test]
    fn records_walks_back_to_back_records_and_stops_at_an_overrun() {
        let mut bytes = record(op::MESSAGE, b"abc");
        bytes.extend(record(op::METADATA, b""));
        let got: Vec<_> = Records::new(&bytes, 50, "the chunk").collect();
        assert_eq!(got.len(), 2);
        let first = got[0].clone().unwrap();
        assert_eq!(
            (first.offset, first.opcode, first.body),
            (50, 5, &b"abc"[..])
        );
        assert_eq!(got[1].clone().unwrap().offset, 50 + 12);

        let mut overrun = record(op::MESSAGE, b"abc");
        overrun.extend_from_slice(&[op::MESSAGE, 200, 0, 0, 0, 0, 0, 0, 0, 1]);
        overrun.extend_from_slice(b"more bytes");
        let got: Vec<_> = Records::new(&overrun, 0, "the chunk").collect();
        assert_eq!(got.len(), 2);
        let err = got[1].clone().unwrap_err();
        assert_eq!(err.offset, 12);
        assert!(err.what.contains("overruns the chunk"), "{}", err.what);

        let cut_head = [op::MESSAGE, 1, 0];
        let got: Vec<_> = Records::new(&cut_head, 0, "the summary").collect();
        assert!(got[0].clone().unwrap_err().what.contains("3 of 9 bytes"));
    }

    #[test]
    fn an_uncompressed_chunk_gives_its_messages() {
        let mut records = message(1, 7, b"cdr bytes");
        records.extend(message(1, 8, b""));
        for crc in [true, false] {
            let found = decode_chunk(&chunk(&records, crc), 4096).unwrap();
            assert_eq!(found.len(), 3);
            assert_eq!(
                found[0],
                Found::Chunk {
                    compression: String::new()
                }
            );
            let Found::Message(m) = &found[1] else {
                panic!("{found:?}")
            };
            assert_eq!((m.channel_id, m.sequence, m.record_offset), (1, 7, 4096));
            assert_eq!(m.data, b"cdr bytes");
        }
    }

    #[test]
    fn a_chunk_that_fails_its_crc_is_lost_whole() {
        let records = message(1, 7, b"cdr bytes");
        let mut body = chunk(&records, true);
        let last = body.len() - 1;
        body[last] ^= 0x01;
        let err = decode_chunk(&body, 64).unwrap_err();
        assert_eq!(err.kind, ProblemKind::BadCrc);
        assert_eq!(err.offset, 64);
        assert!(err.what.contains("messages are lost"), "{}", err.what);
    }

    #[test]
    fn a_chunk_claiming_a_huge_size_is_refused_before_allocating() {
        let records = message(1, 7, b"x");
        let mut body = chunk(&records, false);
        body[16..24].copy_from_slice(&(4u64 << 30).to_le_bytes());
        let err = decode_chunk(&body, 0).unwrap_err();
        assert_eq!(err.kind, ProblemKind::BadRecord);
        assert!(err.what.contains("corrupt header"), "{}", err.what);
    }

    #[test]
    fn a_chunk_with_a_record_overrunning_it_is_lost() {
        let mut records = message(1, 7, b"x");
        records.extend_from_slice(&[op::MESSAGE, 99, 0, 0, 0, 0, 0, 0, 0]);
        let err = decode_chunk(&chunk(&records, false), 0).unwrap_err();
        assert_eq!(err.kind, ProblemKind::BadRecord);
        assert!(err.what.contains("overruns the chunk"), "{}", err.what);
    }

    #[test]
    fn unknown_compression_and_bad_zstd_are_compression_problems() {
        let records = message(1, 7, b"x");
        let mut body = 0u64.to_le_bytes().to_vec();
        body.extend_from_slice(&0u64.to_le_bytes());
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        body.extend_from_slice(&0u32.to_le_bytes());
        let plain = body.clone();
        body.extend(string("brotli"));
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        body.extend_from_slice(&records);
        let err = decode_chunk(&body, 0).unwrap_err();
        assert_eq!(err.kind, ProblemKind::BadCompression);
        assert!(err.what.contains("\"brotli\""), "{}", err.what);

        let mut zstd = plain;
        zstd.extend(string("zstd"));
        zstd.extend_from_slice(&(records.len() as u64).to_le_bytes());
        zstd.extend_from_slice(&records); // not zstd frames
        assert_eq!(
            decode_chunk(&zstd, 0).unwrap_err().kind,
            ProblemKind::BadCompression
        );
    }

    #[test]
    fn a_zstd_chunk_decodes() {
        let records = message(3, 1, b"payload");
        let compressed = zstd::bulk::compress(&records, 3).unwrap();
        let mut body = 0u64.to_le_bytes().to_vec();
        body.extend_from_slice(&0u64.to_le_bytes());
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        body.extend_from_slice(&crc32fast::hash(&records).to_le_bytes());
        body.extend(string("zstd"));
        body.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
        body.extend_from_slice(&compressed);
        let found = decode_chunk(&body, 8).unwrap();
        assert!(matches!(&found[1], Found::Message(m) if m.data == b"payload"));
    }

    #[test]
    fn a_footer_is_found_before_the_closing_magic() {
        let mut tail = vec![op::FOOTER];
        tail.extend_from_slice(&20u64.to_le_bytes());
        tail.extend_from_slice(&1234u64.to_le_bytes());
        tail.extend_from_slice(&0u64.to_le_bytes());
        tail.extend_from_slice(&0u32.to_le_bytes());
        tail.extend_from_slice(mcap::MAGIC);
        let footer = parse_footer(&tail.clone().try_into().unwrap()).unwrap();
        assert_eq!(footer.summary_start, 1234);
        let mut no_magic = tail.clone();
        *no_magic.last_mut().unwrap() = b'x';
        assert!(
            parse_footer(&no_magic.try_into().unwrap())
                .unwrap_err()
                .contains("magic")
        );
        let mut not_footer = tail;
        not_footer[0] = op::MESSAGE;
        assert!(
            parse_footer(&not_footer.try_into().unwrap())
                .unwrap_err()
                .contains("no footer")
        );
    }

    #[test]
    fn a_summary_chunk_index_past_the_file_is_refused() {
        let mut index = 100u64.to_le_bytes().to_vec(); // message start time
        index.extend_from_slice(&100u64.to_le_bytes()); // message end time
        index.extend_from_slice(&16u64.to_le_bytes()); // chunk start offset
        index.extend_from_slice(&1_000_000u64.to_le_bytes()); // chunk length
        index.extend_from_slice(&0u32.to_le_bytes()); // message index offsets (empty map)
        index.extend_from_slice(&0u64.to_le_bytes()); // message index length
        index.extend(string("")); // compression
        index.extend_from_slice(&0u64.to_le_bytes()); // compressed size
        index.extend_from_slice(&0u64.to_le_bytes()); // uncompressed size
        let section = record(op::CHUNK_INDEX, &index);
        let err = parse_summary(&section, 500, 2_000).unwrap_err();
        assert!(err.contains("past the end of the file"), "{err}");
        let ok = parse_summary(&section, 500, 2_000_000).unwrap();
        assert_eq!(ok.chunk_indexes.len(), 1);
        assert!(ok.covers_the_data().unwrap_err().contains("statistics"));
    }

    #[test]
    fn a_summary_crc_covers_section_and_footer_head() {
        let section = record(op::METADATA_INDEX, b"");
        let footer_head = [op::FOOTER, 20, 0, 0, 0, 0, 0, 0, 0];
        let mut footer = footer_head.to_vec();
        footer.extend_from_slice(&[0u8; 16]);
        let mut crc = crc32fast::Hasher::new();
        crc.update(&section);
        crc.update(&footer);
        let expected = crc.finalize();
        footer.extend_from_slice(&expected.to_le_bytes());
        assert!(check_summary_crc(&section, &footer, expected).is_ok());
        assert!(check_summary_crc(&section, &footer, expected ^ 1).is_err());
        assert!(check_summary_crc(&section, &footer, 0).is_ok());
    }
}
