//! Reading MCAP files, complete or cut short, as the MCAP specification allows them.
//!
//! A complete file is read through its summary when the summary says where everything is
//! (statistics, a chunk index of every chunk, channels and schemas repeated, metadata and
//! attachment indexes): channels and counts come from the summary, messages chunk by chunk
//! through the chunk index. Any other file is read front to back, which is not damage: a file
//! without summary, with messages outside chunks, or with channels only inside its chunks is
//! valid MCAP. A damaged file (the writer crashed or was killed, the end of the file is lost)
//! is read front to back too: every chunk that is whole and passes its CRC gives its messages,
//! a damaged chunk is reported and skipped, and reading stops where the file stops making
//! sense. Only one chunk is in memory at a time.

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{Record, op};
use serde::de::DeserializeOwned;

use crate::messages::{
    self, CblEstimate, CompressedImage, ControlCommand, FlightMessage, StageTiming, TruthState,
};
use crate::metadata::FlightMetadata;
use crate::{Error, Result};

/// Records longer than this are taken as corruption, not data.
const MAX_RECORD_BYTES: u64 = 1 << 32;

/// How much of a file could be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Integrity {
    /// Data section, summary and footer are all there.
    Complete,
    /// The data section ends properly but the summary could not be read; nothing is lost.
    SummaryMissing {
        /// Why the summary was not used.
        reason: String,
    },
    /// The file stops (or stops making sense) at `offset`; what came after is lost.
    Truncated {
        /// First byte that could not be read.
        offset: u64,
        /// What was found there.
        reason: String,
    },
}

impl Integrity {
    /// True for a complete, indexed file.
    pub fn is_complete(&self) -> bool {
        matches!(self, Integrity::Complete)
    }
}

/// Something wrong at a place in the file that reading went past.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Byte offset of the record concerned.
    pub offset: u64,
    /// What is wrong and what was lost.
    pub what: String,
}

/// A channel (topic) of the file with its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Channel id in this file.
    pub id: u16,
    /// Topic name.
    pub topic: String,
    /// Message encoding, `cdr` for ours.
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
    /// Schema id in this file (0: no schema).
    pub schema_id: u16,
    /// Schema name, e.g. `cbl_msgs/msg/CblEstimate`.
    pub schema_name: String,
    /// Schema encoding, `ros2msg` for ours.
    pub schema_encoding: String,
    /// Schema text.
    pub schema_data: Vec<u8>,
}

/// One message as stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    /// Channel id.
    pub channel_id: u16,
    /// MCAP sequence number (the frame number for per-frame topics).
    pub sequence: u32,
    /// Log time, flight-clock nanoseconds.
    pub log_time_ns: u64,
    /// Publish time, flight-clock nanoseconds.
    pub publish_time_ns: u64,
    /// CDR bytes.
    pub data: Vec<u8>,
    /// Offset of the record (chunk) it was read from.
    pub record_offset: u64,
}

/// A decoded message with its MCAP times.
#[derive(Debug, Clone, PartialEq)]
pub struct Stamped<M> {
    /// Log time, flight-clock nanoseconds.
    pub log_time_ns: u64,
    /// MCAP sequence number.
    pub sequence: u32,
    /// The message.
    pub message: M,
}

/// Every topic's message for one camera frame, joined on `frame_seq`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameRow {
    /// The frame number.
    pub frame_seq: u64,
    /// The camera frame, when images were asked for (joined on its MCAP sequence number).
    pub image: Option<Stamped<CompressedImage>>,
    /// The estimate, when the frame was processed.
    pub estimate: Option<Stamped<CblEstimate>>,
    /// The decision taken on it.
    pub command: Option<Stamped<ControlCommand>>,
    /// Its stage timings.
    pub timing: Option<Stamped<StageTiming>>,
    /// Ground truth, when it exists.
    pub truth: Option<Stamped<TruthState>>,
}

/// Per-topic figures of a whole pass over the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSummary {
    /// The channel.
    pub channel: ChannelInfo,
    /// Messages read.
    pub message_count: u64,
    /// First and last log time, when there were messages.
    pub log_time_range_ns: Option<(u64, u64)>,
    /// Smallest, total and largest message size in bytes.
    pub bytes_min: u64,
    /// Sum of message sizes.
    pub bytes_total: u64,
    /// Largest message size.
    pub bytes_max: u64,
}

/// An attachment record of the file (its bytes are read on demand).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttachmentInfo {
    /// Offset of the attachment record.
    pub offset: u64,
    /// Attachment name.
    pub name: String,
    /// Media type, e.g. `text/plain`.
    pub media_type: String,
    /// Log time, ns.
    pub log_time_ns: u64,
    /// Creation time, ns.
    pub create_time_ns: u64,
    /// Size of its data, bytes.
    pub data_len: u64,
}

/// An attachment with its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    /// Where and what.
    pub info: AttachmentInfo,
    /// The data.
    pub data: Vec<u8>,
}

#[derive(Debug, Clone)]
enum Plan {
    /// Chunk record offsets from the summary's chunk index, in file order, with the channels
    /// each holds (empty: unknown).
    Indexed(Vec<(u64, Vec<u16>)>),
    /// Walk the data section from the first record.
    Linear,
}

/// An open flight log.
#[derive(Debug, Clone)]
pub struct FlightLog {
    path: PathBuf,
    file_len: u64,
    channels: BTreeMap<u16, ChannelInfo>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    attachments: Vec<AttachmentInfo>,
    integrity: Integrity,
    problems: Vec<Problem>,
    counts: BTreeMap<u16, u64>,
    chunk_count: u64,
    compression: Vec<String>,
    plan: Plan,
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn printable_prefix(bytes: &[u8]) -> String {
    let text: String = bytes
        .iter()
        .map(|&b| match b {
            0x20..=0x7e => b as char,
            _ => '.',
        })
        .collect();
    format!("{:02x?} \"{text}\"", bytes)
}

impl FlightLog {
    /// Opens a flight log: through its summary when it has a good one, otherwise by reading it
    /// front to back. Fails only when nothing can be read (not a file, empty, not MCAP).
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_inner(path, false)
    }

    /// Opens a flight log ignoring any summary: every record of the data section is read.
    /// This is what recovery uses, since a summary says nothing of a damaged chunk.
    pub fn open_linear(path: &Path) -> Result<Self> {
        Self::open_inner(path, true)
    }

    fn open_inner(path: &Path, force_linear: bool) -> Result<Self> {
        let meta = std::fs::metadata(path).map_err(io_error(path))?;
        if meta.is_dir() {
            return Err(Error::IsDirectory {
                path: path.to_path_buf(),
            });
        }
        let file_len = meta.len();
        if file_len == 0 {
            return Err(Error::Empty {
                path: path.to_path_buf(),
            });
        }
        let mut file = File::open(path).map_err(io_error(path))?;
        let mut magic = [0u8; 8];
        let got = read_up_to(&mut file, &mut magic).map_err(io_error(path))?;
        let start = magic.get(..got).unwrap_or_default();
        if Some(start) != mcap::MAGIC.get(..got) {
            return Err(Error::NotMcap {
                path: path.to_path_buf(),
                found: printable_prefix(start),
            });
        }
        if got < mcap::MAGIC.len() {
            return Err(Error::Unreadable {
                path: path.to_path_buf(),
                reason: format!("MCAP file cut inside its magic ({file_len} bytes): no data"),
            });
        }

        let summary = read_summary(&mut file, file_len);
        if !force_linear
            && let SummaryState::Present(summary) = &summary
            && let Ok(()) = summary.covers_the_data()
        {
            return Self::from_summary(path, file, file_len, summary);
        }
        Self::scan(path, file_len, &summary)
    }

    fn from_summary(
        path: &Path,
        mut file: File,
        file_len: u64,
        summary: &SummaryInfo,
    ) -> Result<Self> {
        let mut channels = BTreeMap::new();
        for (id, channel) in &summary.channels {
            let schema = summary.schemas.get(&channel.schema_id);
            channels.insert(
                *id,
                ChannelInfo {
                    id: *id,
                    topic: channel.topic.clone(),
                    message_encoding: channel.message_encoding.clone(),
                    metadata: channel.metadata.clone(),
                    schema_id: channel.schema_id,
                    schema_name: schema.map(|s| s.0.clone()).unwrap_or_default(),
                    schema_encoding: schema.map(|s| s.1.clone()).unwrap_or_default(),
                    schema_data: schema.map(|s| s.2.clone()).unwrap_or_default(),
                },
            );
        }
        let mut problems = Vec::new();
        let mut metadata = Vec::new();
        let mut indexes = summary.metadata_indexes.clone();
        indexes.sort_by_key(|m| m.offset);
        for index in &indexes {
            match read_record_at(&mut file, index.offset, file_len) {
                Ok((op::METADATA, body)) => match mcap::parse_record(op::METADATA, &body) {
                    Ok(Record::Metadata(m)) => metadata.push((m.name, m.metadata)),
                    _ => problems.push(Problem {
                        offset: index.offset,
                        what: format!("metadata record {:?} does not parse", index.name),
                    }),
                },
                Ok((opcode, _)) => problems.push(Problem {
                    offset: index.offset,
                    what: format!(
                        "metadata index {:?} points at a record of opcode {opcode:#04x}",
                        index.name
                    ),
                }),
                Err(what) => problems.push(Problem {
                    offset: index.offset,
                    what,
                }),
            }
        }
        let mut attachments: Vec<AttachmentInfo> = summary
            .attachment_indexes
            .iter()
            .map(|a| AttachmentInfo {
                offset: a.offset,
                name: a.name.clone(),
                media_type: a.media_type.clone(),
                log_time_ns: a.log_time,
                create_time_ns: a.create_time,
                data_len: a.data_size,
            })
            .collect();
        attachments.sort_by_key(|a| a.offset);
        let stats = summary.stats.clone().unwrap_or_default();
        let mut chunks: Vec<_> = summary
            .chunk_indexes
            .iter()
            .map(|c| {
                (
                    c.chunk_start_offset,
                    c.message_index_offsets.keys().copied().collect::<Vec<_>>(),
                    c.compression.clone(),
                )
            })
            .collect();
        chunks.sort_by_key(|c| c.0);
        let mut compression: Vec<String> = chunks.iter().map(|c| c.2.clone()).collect();
        compression.sort();
        compression.dedup();
        Ok(Self {
            path: path.to_path_buf(),
            file_len,
            channels,
            metadata,
            attachments,
            integrity: Integrity::Complete,
            problems,
            counts: stats.channel_message_counts.into_iter().collect(),
            chunk_count: chunks.len() as u64,
            compression,
            plan: Plan::Indexed(chunks.into_iter().map(|c| (c.0, c.1)).collect()),
        })
    }

    fn scan(path: &Path, file_len: u64, summary: &SummaryState) -> Result<Self> {
        let mut log = Self {
            path: path.to_path_buf(),
            file_len,
            channels: BTreeMap::new(),
            metadata: Vec::new(),
            attachments: Vec::new(),
            integrity: Integrity::Complete,
            problems: Vec::new(),
            counts: BTreeMap::new(),
            chunk_count: 0,
            compression: Vec::new(),
            plan: Plan::Linear,
        };
        let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
        let mut integrity = None;
        for event in LinearWalk::new(path, file_len)? {
            match event {
                WalkEvent::Schema {
                    id,
                    name,
                    encoding,
                    data,
                } => {
                    schemas.insert(id, (name, encoding, data));
                }
                WalkEvent::Channel(channel) => {
                    let (name, encoding, data) =
                        schemas.get(&channel.schema_id).cloned().unwrap_or_default();
                    log.channels.insert(
                        channel.id,
                        ChannelInfo {
                            id: channel.id,
                            topic: channel.topic,
                            message_encoding: channel.message_encoding,
                            metadata: channel.metadata,
                            schema_id: channel.schema_id,
                            schema_name: name,
                            schema_encoding: encoding,
                            schema_data: data,
                        },
                    );
                }
                WalkEvent::Message(message) => {
                    *log.counts.entry(message.channel_id).or_default() += 1;
                }
                WalkEvent::Chunk { compression } => {
                    log.chunk_count += 1;
                    if !log.compression.contains(&compression) {
                        log.compression.push(compression);
                    }
                }
                WalkEvent::Metadata { name, map } => log.metadata.push((name, map)),
                WalkEvent::Attachment(info) => log.attachments.push(info),
                WalkEvent::Problem(problem) => log.problems.push(problem),
                WalkEvent::End(end) => integrity = Some(end),
            }
        }
        log.compression.sort();
        log.integrity = match (integrity, summary) {
            // The data section ended with its Data End record: the file is whole when its
            // footer is good, whether or not it has a summary (the summary is optional).
            (Some(Integrity::Complete) | None, SummaryState::Present(_) | SummaryState::Absent) => {
                Integrity::Complete
            }
            (Some(Integrity::Complete) | None, SummaryState::Unreadable(reason)) => {
                Integrity::SummaryMissing {
                    reason: reason.clone(),
                }
            }
            (Some(other), _) => other,
        };
        let nothing = log.channels.is_empty()
            && log.counts.is_empty()
            && log.metadata.is_empty()
            && log.attachments.is_empty();
        if nothing && let Integrity::Truncated { offset, reason } = &log.integrity {
            return Err(Error::Unreadable {
                path: path.to_path_buf(),
                reason: format!("no complete record could be read (byte {offset}: {reason})"),
            });
        }
        Ok(log)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file's size in bytes.
    pub fn file_len(&self) -> u64 {
        self.file_len
    }

    /// How much of the file could be read.
    pub fn integrity(&self) -> &Integrity {
        &self.integrity
    }

    /// Damage found while opening (corrupt chunks, unreadable metadata).
    pub fn problems(&self) -> &[Problem] {
        &self.problems
    }

    /// Whether channels and messages are read through the summary's index.
    pub fn is_indexed(&self) -> bool {
        matches!(self.plan, Plan::Indexed(_))
    }

    /// Channels by id.
    pub fn channels(&self) -> &BTreeMap<u16, ChannelInfo> {
        &self.channels
    }

    /// The channel of `topic`, if any.
    pub fn channel_by_topic(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channels.values().find(|c| c.topic == topic)
    }

    /// Messages per channel id: from the statistics record of a complete file, counted while
    /// opening otherwise.
    pub fn message_counts(&self) -> &BTreeMap<u16, u64> {
        &self.counts
    }

    /// Total messages (see [`FlightLog::message_counts`]).
    pub fn message_count(&self) -> u64 {
        self.counts.values().sum()
    }

    /// Number of chunks (readable chunks for a file without summary).
    pub fn chunk_count(&self) -> u64 {
        self.chunk_count
    }

    /// Chunk compression formats used (`""` is uncompressed).
    pub fn compression(&self) -> &[String] {
        &self.compression
    }

    /// Metadata records in file order.
    pub fn metadata_records(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    /// Attachment records in file order (their bytes: [`FlightLog::read_attachment`]).
    pub fn attachments(&self) -> &[AttachmentInfo] {
        &self.attachments
    }

    /// An attachment with its bytes, read from the file and checked against its CRC.
    pub fn read_attachment(&self, info: &AttachmentInfo) -> Result<Attachment> {
        let at = |what: String| Error::At {
            path: self.path.clone(),
            offset: info.offset,
            what,
        };
        let mut file = File::open(&self.path).map_err(io_error(&self.path))?;
        let (opcode, body) = read_record_at(&mut file, info.offset, self.file_len).map_err(at)?;
        if opcode != op::ATTACHMENT {
            return Err(at(format!(
                "attachment index points at a {} record",
                opcode_name(opcode)
            )));
        }
        match mcap::parse_record(op::ATTACHMENT, &body) {
            Ok(Record::Attachment { header, data, crc }) => {
                if crc != 0 {
                    // The CRC covers the record's fields up to the CRC itself (records may
                    // carry extra bytes after it).
                    let crc_at = 8
                        + 8
                        + 4
                        + header.name.len()
                        + 4
                        + header.media_type.len()
                        + 8
                        + data.len();
                    let covered = body.get(..crc_at).unwrap_or_default();
                    if crc32fast::hash(covered) != crc {
                        return Err(at(format!(
                            "attachment {:?} fails its CRC check",
                            header.name
                        )));
                    }
                }
                Ok(Attachment {
                    info: AttachmentInfo {
                        offset: info.offset,
                        name: header.name,
                        media_type: header.media_type,
                        log_time_ns: header.log_time,
                        create_time_ns: header.create_time,
                        data_len: data.len() as u64,
                    },
                    data: data.into_owned(),
                })
            }
            Ok(_) | Err(_) => Err(at("attachment record does not parse".to_string())),
        }
    }

    /// The typed view of the `cbl.*` metadata records.
    pub fn metadata(&self) -> FlightMetadata {
        FlightMetadata::from_records(&self.metadata)
    }

    /// Every message on `topics` (all when `None`), in file order. A damaged chunk yields one
    /// `Err` naming its offset, and reading goes on after it.
    pub fn messages(&self, topics: Option<&[&str]>) -> Result<Messages> {
        let wanted = topics.map(|topics| {
            self.channels
                .values()
                .filter(|c| topics.contains(&c.topic.as_str()))
                .map(|c| c.id)
                .collect::<Vec<_>>()
        });
        let source = match &self.plan {
            Plan::Linear => Source::Linear(LinearWalk::new(&self.path, self.file_len)?),
            Plan::Indexed(chunks) => {
                let chunks = chunks
                    .iter()
                    .filter(|(_, ids)| match &wanted {
                        Some(wanted) => ids.is_empty() || ids.iter().any(|id| wanted.contains(id)),
                        None => true,
                    })
                    .map(|(offset, _)| *offset)
                    .collect();
                let file = File::open(&self.path).map_err(io_error(&self.path))?;
                Source::Indexed {
                    file,
                    chunks,
                    next: 0,
                    file_len: self.file_len,
                }
            }
        };
        Ok(Messages {
            source,
            wanted,
            pending: VecDeque::new(),
            path: self.path.clone(),
        })
    }

    /// Every message of type `M` on its topic, decoded. Errors if the topic holds another type.
    pub fn read<M: FlightMessage>(
        &self,
    ) -> Result<impl Iterator<Item = Result<Stamped<M>>> + use<M>> {
        let channel = self.channel_by_topic(M::TOPIC);
        if let Some(channel) = channel
            && channel.schema_name != M::TYPE_NAME
        {
            return Err(Error::Unreadable {
                path: self.path.clone(),
                reason: format!(
                    "topic {} holds {:?}, not {}",
                    M::TOPIC,
                    channel.schema_name,
                    M::TYPE_NAME
                ),
            });
        }
        let path = self.path.clone();
        let messages = self.messages(Some(&[M::TOPIC]))?;
        Ok(messages.map(move |raw| {
            let raw = raw?;
            decode_stamped::<M>(&raw, &path)
        }))
    }

    /// One pass over every message: per-topic counts, times and sizes, plus every problem met.
    /// `inspect` sees each message on the way (e.g. to look into images).
    pub fn survey(
        &self,
        mut inspect: impl FnMut(&ChannelInfo, &RawMessage),
    ) -> Result<(Vec<TopicSummary>, Vec<Problem>)> {
        let mut topics: BTreeMap<u16, TopicSummary> = self
            .channels
            .values()
            .map(|c| {
                (
                    c.id,
                    TopicSummary {
                        channel: c.clone(),
                        message_count: 0,
                        log_time_range_ns: None,
                        bytes_min: 0,
                        bytes_total: 0,
                        bytes_max: 0,
                    },
                )
            })
            .collect();
        let mut problems = self.problems.clone();
        for item in self.messages(None)? {
            let message = match item {
                Ok(message) => message,
                Err(Error::At { offset, what, .. }) => {
                    if !problems.iter().any(|p| p.offset == offset) {
                        problems.push(Problem { offset, what });
                    }
                    continue;
                }
                Err(other) => return Err(other),
            };
            let Some(topic) = topics.get_mut(&message.channel_id) else {
                problems.push(Problem {
                    offset: message.record_offset,
                    what: format!("message on unknown channel {}", message.channel_id),
                });
                continue;
            };
            inspect(&topic.channel, &message);
            let size = message.data.len() as u64;
            topic.bytes_min = if topic.message_count == 0 {
                size
            } else {
                topic.bytes_min.min(size)
            };
            topic.bytes_max = topic.bytes_max.max(size);
            topic.bytes_total += size;
            topic.message_count += 1;
            let t = message.log_time_ns;
            topic.log_time_range_ns = Some(match topic.log_time_range_ns {
                None => (t, t),
                Some((a, b)) => (a.min(t), b.max(t)),
            });
        }
        problems.sort_by_key(|p| p.offset);
        Ok((topics.into_values().collect(), problems))
    }

    /// Every frame with its messages, joined on `frame_seq` (images on their MCAP sequence
    /// number), in frame order. Images are decoded only when `with_images`. Problems met on the
    /// way are returned beside the rows.
    pub fn frames(&self, with_images: bool) -> Result<(Vec<FrameRow>, Vec<Problem>)> {
        let mut rows: BTreeMap<u64, FrameRow> = BTreeMap::new();
        let mut problems = Vec::new();
        let topic_of: BTreeMap<u16, &str> = self
            .channels
            .values()
            .map(|c| (c.id, c.topic.as_str()))
            .collect();
        let mut topics = vec![
            messages::TOPIC_ESTIMATE,
            messages::TOPIC_COMMAND,
            messages::TOPIC_TIMING,
            messages::TOPIC_TRUTH,
        ];
        if with_images {
            topics.push(messages::TOPIC_IMAGE);
        }
        fn row(rows: &mut BTreeMap<u64, FrameRow>, frame_seq: u64) -> &mut FrameRow {
            rows.entry(frame_seq).or_insert_with(|| FrameRow {
                frame_seq,
                ..FrameRow::default()
            })
        }
        for item in self.messages(Some(&topics))? {
            let raw = match item {
                Ok(raw) => raw,
                Err(Error::At { offset, what, .. }) => {
                    problems.push(Problem { offset, what });
                    continue;
                }
                Err(other) => return Err(other),
            };
            let result = (|| -> Result<()> {
                match topic_of.get(&raw.channel_id).copied() {
                    Some(messages::TOPIC_ESTIMATE) => {
                        let m = decode_stamped::<CblEstimate>(&raw, &self.path)?;
                        let seq = m.message.frame_seq;
                        row(&mut rows, seq).estimate = Some(m);
                    }
                    Some(messages::TOPIC_COMMAND) => {
                        let m = decode_stamped::<ControlCommand>(&raw, &self.path)?;
                        let seq = m.message.frame_seq;
                        row(&mut rows, seq).command = Some(m);
                    }
                    Some(messages::TOPIC_TIMING) => {
                        let m = decode_stamped::<StageTiming>(&raw, &self.path)?;
                        let seq = m.message.frame_seq;
                        row(&mut rows, seq).timing = Some(m);
                    }
                    Some(messages::TOPIC_TRUTH) => {
                        let m = decode_stamped::<TruthState>(&raw, &self.path)?;
                        let seq = m.message.frame_seq;
                        row(&mut rows, seq).truth = Some(m);
                    }
                    Some(messages::TOPIC_IMAGE) => {
                        let m = decode_stamped::<CompressedImage>(&raw, &self.path)?;
                        let seq = u64::from(m.sequence);
                        row(&mut rows, seq).image = Some(m);
                    }
                    _ => {}
                }
                Ok(())
            })();
            if let Err(e) = result {
                problems.push(Problem {
                    offset: raw.record_offset,
                    what: e.to_string(),
                });
            }
        }
        Ok((rows.into_values().collect(), problems))
    }
}

fn decode_stamped<M: DeserializeOwned>(raw: &RawMessage, path: &Path) -> Result<Stamped<M>> {
    let message = messages::decode::<M>(&raw.data).map_err(|e| Error::At {
        path: path.to_path_buf(),
        offset: raw.record_offset,
        what: format!(
            "message {} (log time {} ns): {e}",
            raw.sequence, raw.log_time_ns
        ),
    })?;
    Ok(Stamped {
        log_time_ns: raw.log_time_ns,
        sequence: raw.sequence,
        message,
    })
}

/// Iterator over the messages of a [`FlightLog`].
pub struct Messages {
    source: Source,
    wanted: Option<Vec<u16>>,
    pending: VecDeque<RawMessage>,
    path: PathBuf,
}

enum Source {
    Linear(LinearWalk),
    Indexed {
        file: File,
        chunks: Vec<u64>,
        next: usize,
        file_len: u64,
    },
}

/// Whether a message on `channel_id` passes the topic filter.
fn wanted(filter: &Option<Vec<u16>>, channel_id: u16) -> bool {
    filter.as_ref().is_none_or(|ids| ids.contains(&channel_id))
}

impl Iterator for Messages {
    type Item = Result<RawMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(message) = self.pending.pop_front() {
                return Some(Ok(message));
            }
            match &mut self.source {
                Source::Linear(walk) => match walk.next()? {
                    WalkEvent::Message(message) if wanted(&self.wanted, message.channel_id) => {
                        return Some(Ok(message));
                    }
                    WalkEvent::Problem(problem) => {
                        return Some(Err(Error::At {
                            path: self.path.clone(),
                            offset: problem.offset,
                            what: problem.what,
                        }));
                    }
                    _ => {}
                },
                Source::Indexed {
                    file,
                    chunks,
                    next,
                    file_len,
                } => {
                    let offset = *chunks.get(*next)?;
                    *next += 1;
                    let items =
                        read_record_at(file, offset, *file_len).and_then(|(opcode, body)| {
                            if opcode != op::CHUNK {
                                return Err(format!(
                                    "chunk index points at a record of opcode {opcode:#04x}"
                                ));
                            }
                            decode_chunk(&body, offset)
                        });
                    match items {
                        Ok(items) => {
                            for item in items {
                                if let WalkEvent::Message(message) = item
                                    && wanted(&self.wanted, message.channel_id)
                                {
                                    self.pending.push_back(message);
                                }
                            }
                        }
                        Err(what) => {
                            return Some(Err(Error::At {
                                path: self.path.clone(),
                                offset,
                                what,
                            }));
                        }
                    }
                }
            }
        }
    }
}

/// Reads `buf.len()` bytes or up to the end of the file.
fn read_up_to(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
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

/// What the summary section holds, as far as reading uses it.
#[derive(Debug, Default)]
struct SummaryInfo {
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    channels: BTreeMap<u16, mcap::records::Channel>,
    chunk_indexes: Vec<mcap::records::ChunkIndex>,
    attachment_indexes: Vec<mcap::records::AttachmentIndex>,
    metadata_indexes: Vec<mcap::records::MetadataIndex>,
    stats: Option<mcap::records::Statistics>,
}

impl SummaryInfo {
    /// Whether the summary alone says where every message, channel, metadata record and
    /// attachment is, so the file can be read through it; otherwise why not (the file is then
    /// read front to back, which is not damage: the MCAP summary is optional in all of this).
    fn covers_the_data(&self) -> std::result::Result<(), String> {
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

/// The summary of a file, as its footer describes it.
#[derive(Debug)]
enum SummaryState {
    /// The footer says the file has no summary section (valid MCAP).
    Absent,
    /// A summary section that reads and passes its CRC.
    Present(SummaryInfo),
    /// No good footer, or a summary that does not read: why.
    Unreadable(String),
}

/// Bytes of a footer record: opcode, length, summary start, summary offset start, CRC.
const FOOTER_RECORD_BYTES: u64 = 1 + 8 + 8 + 8 + 4;

/// Reads the footer and the summary section it points at; any failure is a reason, not an
/// error. The summary is checked against the footer's CRC (when it has one) before any of it
/// is believed, and every length against the bytes really there.
fn read_summary(file: &mut File, file_len: u64) -> SummaryState {
    match try_read_summary(file, file_len) {
        Ok(Some(summary)) => SummaryState::Present(summary),
        Ok(None) => SummaryState::Absent,
        Err(reason) => SummaryState::Unreadable(reason),
    }
}

fn try_read_summary(
    file: &mut File,
    file_len: u64,
) -> std::result::Result<Option<SummaryInfo>, String> {
    let magic_len = mcap::MAGIC.len() as u64;
    let Some(footer_at) = file_len.checked_sub(magic_len + FOOTER_RECORD_BYTES) else {
        return Err("the file is too short for a footer".into());
    };
    if footer_at < magic_len {
        return Err("the file is too short for a footer".into());
    }
    let mut tail = [0u8; (FOOTER_RECORD_BYTES + 8) as usize];
    file.seek(SeekFrom::Start(footer_at))
        .and_then(|_| file.read_exact(&mut tail))
        .map_err(|e| format!("footer unreadable: {e}"))?;
    let (footer_bytes, end_magic) = tail.split_at(FOOTER_RECORD_BYTES as usize);
    if end_magic != mcap::MAGIC {
        return Err("the file does not end with the MCAP magic".into());
    }
    let footer = match footer_bytes.split_first() {
        Some((&op::FOOTER, rest)) if rest.get(..8) == Some(&20u64.to_le_bytes()[..]) => {
            match mcap::parse_record(op::FOOTER, rest.get(8..).unwrap_or_default()) {
                Ok(Record::Footer(footer)) => footer,
                _ => return Err("the footer record does not parse".into()),
            }
        }
        _ => return Err("no footer record before the closing magic".into()),
    };
    if footer.summary_start == 0 {
        return Ok(None);
    }
    if footer.summary_start < magic_len || footer.summary_start > footer_at {
        return Err(format!(
            "the footer's summary start {} is outside the file",
            footer.summary_start
        ));
    }
    // The summary's length is bounded by the file: a hostile footer cannot make this allocate
    // more than the file holds.
    let len = (footer_at - footer.summary_start) as usize;
    let mut section = vec![0u8; len];
    file.seek(SeekFrom::Start(footer.summary_start))
        .and_then(|_| file.read_exact(&mut section))
        .map_err(|e| format!("summary unreadable: {e}"))?;
    if footer.summary_crc != 0 {
        let mut crc = crc32fast::Hasher::new();
        crc.update(&section);
        // The CRC covers the footer up to (not including) its CRC field.
        crc.update(
            footer_bytes
                .get(..FOOTER_RECORD_BYTES as usize - 4)
                .unwrap_or_default(),
        );
        if crc.finalize() != footer.summary_crc {
            return Err("the summary fails its CRC check".into());
        }
    }
    let mut summary = SummaryInfo::default();
    let mut rest: &[u8] = &section;
    let mut offset = footer.summary_start;
    while !rest.is_empty() {
        let Some((head, tail)) = rest.split_first_chunk::<9>() else {
            return Err(format!("summary record header cut at byte {offset}"));
        };
        let opcode = head[0];
        let len = u64::from_le_bytes([
            head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8],
        ]);
        if len > tail.len() as u64 {
            return Err(format!(
                "{} record of {len} bytes at byte {offset} overruns the summary",
                opcode_name(opcode)
            ));
        }
        let (body, next) = tail.split_at(len as usize);
        let unparsable = |e: mcap::McapError| {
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
            | op::STATISTICS => match mcap::parse_record(opcode, body).map_err(unparsable)? {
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
        offset += 9 + len;
        rest = next;
    }
    Ok(Some(summary))
}

/// Reads the whole record at `offset`: (opcode, body).
fn read_record_at(file: &mut File, offset: u64, file_len: u64) -> Result<(u8, Vec<u8>), String> {
    file.seek(SeekFrom::Start(offset))
        .map_err(|e| e.to_string())?;
    match read_record(file, offset, file_len) {
        Framed::Record { opcode, body } => Ok((opcode, body)),
        Framed::End => Err("record expected, end of file found".to_string()),
        Framed::Cut { reason, .. } | Framed::Failed { reason, .. } => Err(reason),
    }
}

enum Framed {
    Record {
        opcode: u8,
        body: Vec<u8>,
    },
    /// Clean end of file at a record boundary.
    End,
    /// The record at `offset` does not fit in the file, or its header is garbage.
    Cut {
        offset: u64,
        reason: String,
    },
    /// Reading failed.
    Failed {
        offset: u64,
        reason: String,
    },
}

fn opcode_name(opcode: u8) -> String {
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

/// Reads one record from the reader's position, which is `offset` in a file of `file_len`.
fn read_record(reader: &mut impl Read, offset: u64, file_len: u64) -> Framed {
    let remaining = file_len.saturating_sub(offset);
    if remaining == 0 {
        return Framed::End;
    }
    let mut head = [0u8; 9];
    match read_up_to(reader, &mut head) {
        Ok(9) => {}
        Ok(n) => {
            return Framed::Cut {
                offset,
                reason: format!("record header cut after {n} of 9 bytes"),
            };
        }
        Err(e) => {
            return Framed::Failed {
                offset,
                reason: e.to_string(),
            };
        }
    }
    let opcode = head[0];
    let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
    if opcode == 0 || (0x10..0x80).contains(&opcode) {
        return Framed::Cut {
            offset,
            reason: format!(
                "{} where a record should start: corrupt data",
                opcode_name(opcode)
            ),
        };
    }
    let available = remaining - 9;
    if len == u64::MAX {
        // The mcap writer puts this placeholder in a record's length until the record is
        // complete: the writer stopped (crash, kill, full disk) while writing it.
        return Framed::Cut {
            offset,
            reason: format!(
                "unfinished {} record (the writer stopped while writing it; {available} bytes of it are in the file)",
                opcode_name(opcode)
            ),
        };
    }
    if len > available {
        return Framed::Cut {
            offset,
            reason: format!(
                "{} record of {len} bytes cut after {available} bytes",
                opcode_name(opcode)
            ),
        };
    }
    if len > MAX_RECORD_BYTES {
        return Framed::Cut {
            offset,
            reason: format!(
                "{} record claims {len} bytes: corrupt length",
                opcode_name(opcode)
            ),
        };
    }
    let mut body = vec![0u8; len as usize];
    match read_up_to(reader, &mut body) {
        Ok(n) if n as u64 == len => Framed::Record { opcode, body },
        Ok(n) => Framed::Cut {
            offset,
            reason: format!(
                "{} record of {len} bytes cut after {n}",
                opcode_name(opcode)
            ),
        },
        Err(e) => Framed::Failed {
            offset,
            reason: e.to_string(),
        },
    }
}

/// What walking the data section finds, in file order.
enum WalkEvent {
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
    Problem(Problem),
    End(Integrity),
}

/// Decodes a whole chunk record body; any failure discards the whole chunk.
///
/// Decompression, CRC check and record framing are done here rather than by the `mcap` crate's
/// chunk reader, which panics on some corrupt chunks.
fn decode_chunk(body: &[u8], offset: u64) -> Result<Vec<WalkEvent>, String> {
    let record = mcap::parse_record(op::CHUNK, body)
        .map_err(|e| format!("chunk of {} bytes does not parse: {e}", body.len()))?;
    let Record::Chunk { header, data } = record else {
        return Err("chunk record does not parse as a chunk".to_string());
    };
    let compression = header.compression.clone();
    let lost = |what: String| format!("{what}; the chunk's messages are lost");
    let ceiling = (data.len() as u64).saturating_mul(1024).max(1 << 20);
    if header.uncompressed_size > ceiling.min(MAX_RECORD_BYTES) {
        return Err(lost(format!(
            "chunk claims {} uncompressed bytes from {}: corrupt header",
            header.uncompressed_size,
            data.len()
        )));
    }
    let size = header.uncompressed_size as usize;
    let records: std::borrow::Cow<'_, [u8]> = match compression.as_str() {
        "" => data,
        "zstd" => zstd::bulk::decompress(&data, size)
            .map_err(|e| lost(format!("zstd chunk does not decompress: {e}")))?
            .into(),
        "lz4" => {
            let mut out = Vec::with_capacity(size);
            lz4::Decoder::new(&data[..])
                .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut out))
                .map_err(|e| lost(format!("lz4 chunk does not decompress: {e}")))?;
            out.into()
        }
        other => {
            return Err(lost(format!(
                "chunk compression {other:?} is not supported"
            )));
        }
    };
    if records.len() != size {
        return Err(lost(format!(
            "{compression} chunk holds {} bytes, its header says {size}",
            records.len()
        )));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&records) != header.uncompressed_crc {
        return Err(lost(format!("{compression} chunk fails its CRC check")));
    }
    let mut items = vec![WalkEvent::Chunk {
        compression: compression.clone(),
    }];
    let mut rest: &[u8] = &records;
    while !rest.is_empty() {
        let Some((head, tail)) = rest.split_first_chunk::<9>() else {
            return Err(lost("record header cut inside the chunk".to_string()));
        };
        let opcode = head[0];
        let len = u64::from_le_bytes([
            head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8],
        ]);
        if len > tail.len() as u64 {
            return Err(lost(format!(
                "{} record of {len} bytes overruns the chunk",
                opcode_name(opcode)
            )));
        }
        let (record_body, next) = tail.split_at(len as usize);
        rest = next;
        let record = mcap::parse_record(opcode, record_body).map_err(|e| {
            lost(format!(
                "{} record in the chunk does not parse: {e}",
                opcode_name(opcode)
            ))
        })?;
        if let Some(item) = top_level_event(record, offset) {
            items.push(item);
        }
    }
    Ok(items)
}

/// The walk event for a record found outside or inside a chunk (chunks excluded).
fn top_level_event(record: Record<'_>, offset: u64) -> Option<WalkEvent> {
    match record {
        Record::Schema { header, data } => Some(WalkEvent::Schema {
            id: header.id,
            name: header.name,
            encoding: header.encoding,
            data: data.into_owned(),
        }),
        Record::Channel(channel) => Some(WalkEvent::Channel(channel)),
        Record::Message { header, data } => Some(WalkEvent::Message(RawMessage {
            channel_id: header.channel_id,
            sequence: header.sequence,
            log_time_ns: header.log_time,
            publish_time_ns: header.publish_time,
            data: data.into_owned(),
            record_offset: offset,
        })),
        Record::Metadata(m) => Some(WalkEvent::Metadata {
            name: m.name,
            map: m.metadata,
        }),
        Record::Attachment { header, data, .. } => Some(WalkEvent::Attachment(AttachmentInfo {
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

/// Walks the data section record by record from the start of the file.
struct LinearWalk {
    reader: BufReader<File>,
    pos: u64,
    file_len: u64,
    pending: VecDeque<WalkEvent>,
    finished: bool,
}

impl LinearWalk {
    fn new(path: &Path, file_len: u64) -> Result<Self> {
        let mut file = File::open(path).map_err(io_error(path))?;
        file.seek(SeekFrom::Start(mcap::MAGIC.len() as u64))
            .map_err(io_error(path))?;
        Ok(Self {
            reader: BufReader::with_capacity(1 << 20, file),
            pos: mcap::MAGIC.len() as u64,
            file_len,
            pending: VecDeque::new(),
            finished: false,
        })
    }

    fn end(&mut self, integrity: Integrity) -> Option<WalkEvent> {
        self.finished = true;
        Some(WalkEvent::End(integrity))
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
        while start + 9 <= self.file_len {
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
                // A chunk header alone is 40 bytes; the record must end inside the file.
                if len < 40 || len > self.file_len.saturating_sub(at + 9) || len > MAX_RECORD_BYTES
                {
                    continue;
                }
                probe.seek(SeekFrom::Start(at)).ok()?;
                if let Framed::Record {
                    opcode: op::CHUNK,
                    body,
                } = read_record(&mut probe, at, self.file_len)
                    && decode_chunk(&body, at).is_ok()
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
    type Item = WalkEvent;

    fn next(&mut self) -> Option<WalkEvent> {
        loop {
            if let Some(event) = self.pending.pop_front() {
                return Some(event);
            }
            if self.finished {
                return None;
            }
            let offset = self.pos;
            let (opcode, body) = match read_record(&mut self.reader, offset, self.file_len) {
                Framed::Record { opcode, body } => (opcode, body),
                Framed::End => {
                    return self.end(Integrity::Truncated {
                        offset,
                        reason: "the file ends after a complete record, without data end, \
                                 summary or footer (the writer did not finish)"
                            .to_string(),
                    });
                }
                Framed::Cut { offset, reason } => match self.resync(offset + 1) {
                    // Damage in the middle of the file: skip to the next intact chunk.
                    Some(next) => {
                        self.pending.push_back(WalkEvent::Problem(Problem {
                            offset,
                            what: format!(
                                "{reason}; {} bytes up to the next intact chunk at byte {next} skipped",
                                next - offset
                            ),
                        }));
                        self.pos = next;
                        if self.reader.seek(SeekFrom::Start(next)).is_err() {
                            return self.end(Integrity::Truncated { offset, reason });
                        }
                        continue;
                    }
                    None => return self.end(Integrity::Truncated { offset, reason }),
                },
                Framed::Failed { offset, reason } => {
                    return self.end(Integrity::Truncated { offset, reason });
                }
            };
            self.pos = offset + 9 + body.len() as u64;
            match opcode {
                op::CHUNK => match decode_chunk(&body, offset) {
                    Ok(items) => self.pending.extend(items),
                    Err(what) => return Some(WalkEvent::Problem(Problem { offset, what })),
                },
                op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA | op::ATTACHMENT => {
                    match mcap::parse_record(opcode, &body) {
                        Ok(record) => {
                            if let Some(event) = top_level_event(record, offset) {
                                return Some(event);
                            }
                        }
                        Err(e) => {
                            return Some(WalkEvent::Problem(Problem {
                                offset,
                                what: format!("{} record does not parse: {e}", opcode_name(opcode)),
                            }));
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
            Framed::Cut { reason, .. } => {
                assert!(reason.contains("unfinished"), "{reason}");
                assert!(!reason.contains("18446744073709551615"), "{reason}");
            }
            _ => panic!("an unfinished chunk is a cut"),
        }
    }
}
