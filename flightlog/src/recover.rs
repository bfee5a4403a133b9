//! Rewriting the readable part of a damaged flight log into a complete one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::part_file::PartFile;
use crate::problem::{Problem, ProblemKind};
use crate::reader::{FlightLog, Integrity};
use crate::writer::WriterOptions;
use crate::{Error, Result};

/// What [`recover`] kept and what it could not.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoveryReport {
    /// The damaged file.
    pub input: PathBuf,
    /// The new, complete file.
    pub output: PathBuf,
    /// How the input ended.
    pub input_integrity: Integrity,
    /// Size of the input.
    pub input_bytes: u64,
    /// Bytes at the end of the input that could not be read (0 when it ends properly).
    pub bytes_lost_at_end: u64,
    /// Messages copied, per topic.
    pub messages_per_topic: BTreeMap<String, u64>,
    /// Metadata records copied.
    pub metadata_records: usize,
    /// Attachments copied.
    pub attachments: usize,
    /// Damage skipped over (corrupt chunks, messages on channels whose definition was lost).
    pub problems: Vec<Problem>,
    /// Size of the output.
    pub output_bytes: u64,
}

impl RecoveryReport {
    /// Messages copied in all.
    pub fn messages_recovered(&self) -> u64 {
        self.messages_per_topic.values().sum()
    }

    /// Whether anything of the input was lost.
    pub fn lost_anything(&self) -> bool {
        self.bytes_lost_at_end > 0 || !self.problems.is_empty()
    }
}

/// Reads `input` front to back, ignoring its summary, and writes every message of every intact
/// chunk, with the schemas, channels, metadata and attachments, into a complete, indexed file at
/// `output`
/// (written as `output.part`, renamed when done).
pub fn recover(input: &Path, output: &Path) -> Result<RecoveryReport> {
    if let (Ok(a), Ok(b)) = (input.canonicalize(), output.canonicalize())
        && a == b
    {
        return Err(Error::Unreadable {
            path: output.to_path_buf(),
            reason: "the output would overwrite the input; name another file".to_string(),
        });
    }
    let log = FlightLog::open_linear(input)?;
    let (part, file) = PartFile::create(output)?;
    let part_path = part.part_path().to_path_buf();
    let mcap_err = |source| Error::mcap(&part_path, source);
    let mut writer = WriterOptions::default()
        .mcap()
        .create(file)
        .map_err(mcap_err)?;
    copy_records(&log, &mut writer, &part_path)?;
    writer.flush().map_err(mcap_err)?;

    // A topic holding another type is copied as it is: nothing of it is lost.
    let mut problems: Vec<Problem> = log
        .problems()
        .iter()
        .filter(|p| p.kind != ProblemKind::SchemaMismatch)
        .cloned()
        .collect();
    let mut attachments = 0;
    for info in log.attachments() {
        match log.read_attachment(info) {
            Ok(a) => {
                writer
                    .attach(&mcap::Attachment {
                        log_time: a.info.log_time_ns,
                        create_time: a.info.create_time_ns,
                        name: a.info.name,
                        media_type: a.info.media_type,
                        data: a.data.into(),
                    })
                    .map_err(mcap_err)?;
                attachments += 1;
            }
            Err(e) => match e.problem() {
                Some(p) => problems.push(Problem::new(
                    p.offset,
                    p.kind,
                    format!("{}; not copied", p.what),
                )),
                None => return Err(e),
            },
        }
    }
    let mut lost_channels: BTreeMap<u16, (u64, u64)> = BTreeMap::new();
    let mut per_topic: BTreeMap<String, u64> = log
        .channels()
        .values()
        .map(|c| (c.topic.clone(), 0))
        .collect();
    for item in log.messages(None)? {
        let message = match item {
            Ok(message) => message,
            Err(e) => match e.problem() {
                Some(p) => {
                    if !problems.iter().any(|q| q.offset == p.offset) {
                        problems.push(p);
                    }
                    continue;
                }
                None => return Err(e),
            },
        };
        let Some(channel) = log.channels().get(&message.channel_id) else {
            lost_channels
                .entry(message.channel_id)
                .or_insert((message.record_offset, 0))
                .1 += 1;
            continue;
        };
        let header = mcap::records::MessageHeader {
            channel_id: message.channel_id,
            sequence: message.sequence,
            log_time: message.log_time_ns,
            publish_time: message.publish_time_ns,
        };
        writer
            .write_to_known_channel(&header, &message.data)
            .map_err(mcap_err)?;
        *per_topic.entry(channel.topic.clone()).or_default() += 1;
    }
    for (channel, (offset, count)) in lost_channels {
        problems.push(Problem::new(
            offset,
            ProblemKind::UnknownChannel,
            format!("{count} messages on channel {channel}, whose definition was lost; not copied"),
        ));
    }
    writer.finish().map_err(mcap_err)?;
    let file = writer.into_inner();
    let output = part.commit(file)?;
    let output_bytes = std::fs::metadata(&output)
        .map(|m| m.len())
        .map_err(|source| Error::Io {
            path: output.clone(),
            source,
        })?;
    problems.sort_by_key(|p| p.offset);
    let bytes_lost_at_end = match log.integrity() {
        Integrity::Truncated { offset, .. } => log.file_len().saturating_sub(*offset),
        _ => 0,
    };
    Ok(RecoveryReport {
        input: input.to_path_buf(),
        output,
        input_integrity: log.integrity().clone(),
        input_bytes: log.file_len(),
        bytes_lost_at_end,
        messages_per_topic: per_topic,
        metadata_records: log.metadata_records().len(),
        attachments,
        problems,
        output_bytes,
    })
}

/// Writes `log`'s metadata records, schemas and channels (same ids) to `writer`: the start of
/// a copy of the file (`recover`, `foxglove::annotate`).
pub(crate) fn copy_records<W: std::io::Write + std::io::Seek>(
    log: &FlightLog,
    writer: &mut mcap::Writer<W>,
    part_path: &Path,
) -> Result<()> {
    let mcap_err = |source| Error::mcap(part_path, source);
    for (name, map) in log.metadata_records() {
        writer
            .write_metadata(&mcap::records::Metadata {
                name: name.clone(),
                metadata: map.clone(),
            })
            .map_err(mcap_err)?;
    }
    for channel in log.channels().values() {
        let schema_id = if channel.schema_id == 0 {
            0
        } else {
            writer
                .add_schema_with_id(
                    channel.schema_id,
                    &channel.schema_name,
                    &channel.schema_encoding,
                    &channel.schema_data,
                )
                .map_err(mcap_err)?
        };
        writer
            .add_channel_with_id(
                channel.id,
                schema_id,
                &channel.topic,
                &channel.message_encoding,
                &channel.metadata,
            )
            .map_err(mcap_err)?;
    }
    Ok(())
}
