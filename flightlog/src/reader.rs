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

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{Record, op};
use serde::de::DeserializeOwned;

use crate::framing::{self, FOOTER_RECORD_BYTES, Found, SummaryInfo, opcode_name};
use crate::messages::{
    self, CblEstimate, CompressedImage, ControlCommand, FlightMessage, GROUND_STATION_FRAME,
    Message, StageTiming, TruthState,
};
use crate::metadata::FlightMetadata;
use crate::problem::{Problem, ProblemKind};
use crate::walk::{LinearWalk, Walked, read_record_at, read_up_to};
use crate::{Error, Result};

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
        /// What kind of damage stopped the reading.
        kind: ProblemKind,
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

/// In words, as a problem is (`byte N: …`): `complete`, `summary missing (…)`, or
/// `byte N: truncated: …`.
impl std::fmt::Display for Integrity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Integrity::Complete => f.write_str("complete"),
            Integrity::SummaryMissing { reason } => write!(f, "summary missing ({reason})"),
            Integrity::Truncated {
                offset,
                kind,
                reason,
            } => write!(f, "byte {offset}: {kind}: {reason}"),
        }
    }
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

impl RawMessage {
    /// `message` (this one, decoded) with this message's MCAP times.
    pub fn stamped<M>(&self, message: M) -> Stamped<M> {
        Stamped {
            log_time_ns: self.log_time_ns,
            sequence: self.sequence,
            message,
        }
    }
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

pub(crate) fn io_error(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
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
            return Self::from_summary(path, file, file_len, summary).map(Self::check_channels);
        }
        Self::scan(path, file_len, &summary).map(Self::check_channels)
    }

    /// Reports each of our topics that holds another type or encoding than ours: its messages
    /// are not decoded by any command, and the file is not what the toolkit wrote.
    fn check_channels(mut self) -> Self {
        for channel in self.channels.values() {
            let Some(ours) = Message::type_of_topic(&channel.topic) else {
                continue;
            };
            if channel.schema_name != ours || channel.message_encoding != "cdr" {
                let count = self.counts.get(&channel.id).copied().unwrap_or(0);
                self.problems.push(Problem::new(
                    0,
                    ProblemKind::SchemaMismatch,
                    format!(
                        "topic {} holds {:?} ({:?}-encoded), not {ours} (cdr): its {count} \
                         messages are not read",
                        channel.topic, channel.schema_name, channel.message_encoding
                    ),
                ));
            }
        }
        self.problems.sort_by_key(|p| p.offset);
        self
    }

    /// Whether messages on this channel are ours to decode: one of our topics, holding our
    /// type, CDR-encoded.
    fn is_ours(channel: &ChannelInfo) -> bool {
        Message::type_of_topic(&channel.topic)
            .is_some_and(|ty| channel.schema_name == ty && channel.message_encoding == "cdr")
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
                Ok((op::METADATA, body)) => match framing::parse_record(op::METADATA, &body) {
                    Ok(Record::Metadata(m)) => metadata.push((m.name, m.metadata)),
                    _ => problems.push(Problem::new(
                        index.offset,
                        ProblemKind::BadRecord,
                        format!("metadata record {:?} does not parse", index.name),
                    )),
                },
                Ok((opcode, _)) => problems.push(Problem::new(
                    index.offset,
                    ProblemKind::BadIndex,
                    format!(
                        "metadata index {:?} points at a {} record",
                        index.name,
                        opcode_name(opcode)
                    ),
                )),
                Err(problem) => problems.push(problem),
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
            let found = match event {
                Walked::Found(found) => found,
                Walked::Problem(problem) => {
                    log.problems.push(problem);
                    continue;
                }
                Walked::End(end) => {
                    integrity = Some(end);
                    continue;
                }
            };
            match found {
                Found::Schema {
                    id,
                    name,
                    encoding,
                    data,
                } => {
                    schemas.insert(id, (name, encoding, data));
                }
                Found::Channel(channel) => {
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
                Found::Message(message) => {
                    *log.counts.entry(message.channel_id).or_default() += 1;
                }
                Found::Chunk { compression } => {
                    log.chunk_count += 1;
                    if !log.compression.contains(&compression) {
                        log.compression.push(compression);
                    }
                }
                Found::Metadata { name, map } => log.metadata.push((name, map)),
                Found::Attachment(info) => log.attachments.push(info),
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
        if nothing && let Integrity::Truncated { offset, reason, .. } = &log.integrity {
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

    /// The channel of our `topic` when it holds our type, CDR-encoded (the channel every
    /// command reads that topic from); `None` when absent or holding something else.
    pub fn our_channel(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channel_by_topic(topic).filter(|c| Self::is_ours(c))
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
        let mut file = File::open(&self.path).map_err(io_error(&self.path))?;
        let at = |problem| Error::at(&self.path, problem);
        let (opcode, body) = read_record_at(&mut file, info.offset, self.file_len).map_err(at)?;
        if opcode != op::ATTACHMENT {
            return Err(at(Problem::new(
                info.offset,
                ProblemKind::BadIndex,
                format!(
                    "attachment index points at a {} record",
                    opcode_name(opcode)
                ),
            )));
        }
        let (info, data) = framing::parse_attachment(&body, info.offset).map_err(at)?;
        Ok(Attachment { info, data })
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

    /// Every message on our `topics` (all of ours when `None`), decoded: the one dispatch over
    /// the topic types that every command shares. Damage comes as `Err` ([`Error::At`], with
    /// its [`ProblemKind`]) and reading goes on after it: a damaged chunk, a message that does
    /// not decode (`Undecodable`), messages on a channel the file never defines
    /// (`UnknownChannel`, once per channel). Topics that are not ours, and ours holding another
    /// type (reported once by [`FlightLog::problems`]), are left out.
    pub fn decoded(&self, topics: Option<&[&str]>) -> Result<DecodedMessages<'_>> {
        let topics: Vec<&str> = match topics {
            Some(topics) => topics.to_vec(),
            None => messages::TOPICS.iter().map(|(t, _)| *t).collect(),
        };
        let ours: BTreeMap<u16, &'static str> = self
            .channels
            .values()
            .filter(|c| Self::is_ours(c) && topics.contains(&c.topic.as_str()))
            .filter_map(|c| {
                messages::TOPICS
                    .iter()
                    .find(|(t, _)| *t == c.topic)
                    .map(|(t, _)| (c.id, *t))
            })
            .collect();
        // Messages whose channel is unknown are only looked at when reading everything (a
        // topic filter cannot name them).
        let filter: Option<Vec<&str>> = if ours.len() == self.channels.len() {
            None
        } else {
            Some(ours.values().copied().collect())
        };
        Ok(DecodedMessages {
            log: self,
            ours,
            messages: self.messages(filter.as_deref())?,
            unknown_reported: BTreeSet::new(),
        })
    }

    /// Decodes one message read from this file: `None` when its channel is not one of ours.
    pub fn decode(&self, raw: &RawMessage) -> Option<Result<Message>> {
        let channel = self.channels.get(&raw.channel_id)?;
        if !Self::is_ours(channel) {
            return None;
        }
        Some(decode_message(&channel.topic, raw, &self.path))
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
        let mut unknown: BTreeMap<u16, (u64, u64)> = BTreeMap::new();
        for item in self.messages(None)? {
            let message = match item {
                Ok(message) => message,
                Err(e) => match e.problem() {
                    Some(problem) => {
                        if !problems.iter().any(|p| p.offset == problem.offset) {
                            problems.push(problem);
                        }
                        continue;
                    }
                    None => return Err(e),
                },
            };
            let Some(topic) = topics.get_mut(&message.channel_id) else {
                let entry = unknown
                    .entry(message.channel_id)
                    .or_insert((message.record_offset, 0));
                entry.1 += 1;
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
        for (channel, (offset, count)) in unknown {
            problems.push(unknown_channel(offset, channel, Some(count)));
        }
        problems.sort_by_key(|p| p.offset);
        Ok((topics.into_values().collect(), problems))
    }

    /// Every frame with its messages, joined on `frame_seq` (images on their MCAP sequence
    /// number), in frame order. Images are decoded only when `with_images`. Problems met on the
    /// way are returned beside the rows; a second message of a topic for the same frame is a
    /// `Duplicate` problem and the first is kept.
    pub fn frames(&self, with_images: bool) -> Result<(Vec<FrameRow>, Vec<Problem>)> {
        let mut rows: BTreeMap<u64, FrameRow> = BTreeMap::new();
        let mut problems = Vec::new();
        let mut topics = vec![
            messages::TOPIC_ESTIMATE,
            messages::TOPIC_COMMAND,
            messages::TOPIC_TIMING,
            messages::TOPIC_TRUTH,
        ];
        if with_images {
            topics.push(messages::TOPIC_IMAGE);
        }
        let mut duplicates: BTreeMap<&'static str, (u64, u64, u64)> = BTreeMap::new();
        for item in self.decoded(Some(&topics))? {
            let Decoded { raw, message } = match item {
                Ok(decoded) => decoded,
                Err(e) => match e.problem() {
                    Some(problem) => {
                        problems.push(problem);
                        continue;
                    }
                    None => return Err(e),
                },
            };
            let topic = message.topic();
            let seq = message
                .frame_seq()
                .unwrap_or_else(|| u64::from(raw.sequence));
            let row = rows.entry(seq).or_insert_with(|| FrameRow {
                frame_seq: seq,
                ..FrameRow::default()
            });
            let taken = match message {
                Message::Estimate(m) => set_once(&mut row.estimate, raw.stamped(m)),
                // A command the ground station sent on its own belongs to no frame.
                Message::Command(m) if m.header.frame_id == GROUND_STATION_FRAME => true,
                Message::Command(m) => set_once(&mut row.command, raw.stamped(m)),
                Message::Timing(m) => set_once(&mut row.timing, raw.stamped(m)),
                Message::Truth(m) => set_once(&mut row.truth, raw.stamped(m)),
                Message::Image(m) => set_once(&mut row.image, raw.stamped(m)),
                Message::Event(_) | Message::Flown(_) => true,
            };
            if !taken {
                let entry = duplicates
                    .entry(topic)
                    .or_insert((raw.record_offset, seq, 0));
                entry.2 += 1;
            }
        }
        for (topic, (offset, seq, count)) in duplicates {
            problems.push(Problem::new(
                offset,
                ProblemKind::Duplicate,
                format!(
                    "{count} duplicate {topic} messages (first for frame {seq}); the first of \
                     each kept"
                ),
            ));
        }
        problems.sort_by_key(|p| p.offset);
        Ok((rows.into_values().collect(), problems))
    }
}

/// Puts `value` in an empty `slot`; false (and nothing changed) when it was taken.
fn set_once<T>(slot: &mut Option<T>, value: T) -> bool {
    if slot.is_some() {
        return false;
    }
    *slot = Some(value);
    true
}

/// The problem of messages on a channel the file never defines.
fn unknown_channel(offset: u64, channel: u16, count: Option<u64>) -> Problem {
    let count = count.map(|n| format!("{n} ")).unwrap_or_default();
    Problem::new(
        offset,
        ProblemKind::UnknownChannel,
        format!(
            "{count}messages on channel {channel}, which the file does not define (its channel \
             record is lost): not read"
        ),
    )
}

/// A message that does not decode, as damage at its record.
fn undecodable(raw: &RawMessage, path: &Path, error: &Error) -> Error {
    Error::at(
        path,
        Problem::new(
            raw.record_offset,
            ProblemKind::Undecodable,
            format!(
                "message {} (log time {} ns): {error}",
                raw.sequence, raw.log_time_ns
            ),
        ),
    )
}

fn decode_message(topic: &str, raw: &RawMessage, path: &Path) -> Result<Message> {
    match Message::decode(topic, &raw.data) {
        Some(Ok(message)) => Ok(message),
        Some(Err(e)) => Err(undecodable(raw, path, &e)),
        None => Err(Error::at(
            path,
            Problem::new(
                raw.record_offset,
                ProblemKind::SchemaMismatch,
                format!("topic {topic} is not a flight-log topic"),
            ),
        )),
    }
}

fn decode_stamped<M: DeserializeOwned>(raw: &RawMessage, path: &Path) -> Result<Stamped<M>> {
    let message = messages::decode::<M>(&raw.data).map_err(|e| undecodable(raw, path, &e))?;
    Ok(raw.stamped(message))
}

/// A message of one of our topics with its record, as [`FlightLog::decoded`] gives it.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// The message as stored (channel, times, sequence, CDR bytes, record offset).
    pub raw: RawMessage,
    /// The message, decoded.
    pub message: Message,
}

/// Iterator of [`FlightLog::decoded`].
pub struct DecodedMessages<'a> {
    log: &'a FlightLog,
    ours: BTreeMap<u16, &'static str>,
    messages: Messages,
    unknown_reported: BTreeSet<u16>,
}

impl Iterator for DecodedMessages<'_> {
    type Item = Result<Decoded>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let raw = match self.messages.next()? {
                Ok(raw) => raw,
                Err(e) => return Some(Err(e)),
            };
            let Some(topic) = self.ours.get(&raw.channel_id) else {
                if !self.log.channels.contains_key(&raw.channel_id)
                    && self.unknown_reported.insert(raw.channel_id)
                {
                    return Some(Err(Error::at(
                        &self.log.path,
                        unknown_channel(raw.record_offset, raw.channel_id, None),
                    )));
                }
                continue;
            };
            return Some(
                decode_message(topic, &raw, &self.log.path).map(|message| Decoded { raw, message }),
            );
        }
    }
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
                    Walked::Found(Found::Message(message))
                        if wanted(&self.wanted, message.channel_id) =>
                    {
                        return Some(Ok(message));
                    }
                    Walked::Problem(problem) => return Some(Err(Error::at(&self.path, problem))),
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
                    let found =
                        read_record_at(file, offset, *file_len).and_then(|(opcode, body)| {
                            if opcode != op::CHUNK {
                                return Err(Problem::new(
                                    offset,
                                    ProblemKind::BadIndex,
                                    format!(
                                        "the chunk index points at a {} record",
                                        opcode_name(opcode)
                                    ),
                                ));
                            }
                            framing::decode_chunk(&body, offset)
                        });
                    match found {
                        Ok(found) => {
                            for item in found {
                                if let Found::Message(message) = item
                                    && wanted(&self.wanted, message.channel_id)
                                {
                                    self.pending.push_back(message);
                                }
                            }
                        }
                        Err(problem) => return Some(Err(Error::at(&self.path, problem))),
                    }
                }
            }
        }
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
    let footer = framing::parse_footer(&tail)?;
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
    framing::check_summary_crc(&section, &tail, footer.summary_crc)?;
    framing::parse_summary(&section, footer.summary_start, file_len).map(Some)
}
