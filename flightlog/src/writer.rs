//! Writing flight logs.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::messages::{self, CompressedImage, FlightMessage, OPTIONAL_TOPICS, TOPICS};
use crate::metadata::FlightMetadata;
use crate::part_file::PartFile;
use crate::schema::{self, SCHEMA_ENCODING};
use crate::{Error, Result};

/// How a flight log is laid out on disk.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Target uncompressed chunk size in bytes (a chunk closes once it is larger).
    pub chunk_size: u64,
    /// zstd compression of chunks (`false`: uncompressed chunks).
    pub zstd: bool,
    /// Camera frames and telemetry in separate chunks: the telemetry written since the last
    /// flush is held (at most `chunk_size` bytes) and written as chunks of its own at each
    /// flush, so a reader of the telemetry skips every image chunk through the chunk index.
    /// (`false`: everything in one stream of chunks, as files before this option.)
    pub separate_frames: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            chunk_size: 1 << 20,
            zstd: true,
            separate_frames: true,
        }
    }
}

impl WriterOptions {
    /// The MCAP writer options these stand for. Compression is single-threaded so the bytes do
    /// not depend on the host's core count.
    pub(crate) fn mcap(&self) -> mcap::WriteOptions {
        mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("cbl-flightlog ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(self.chunk_size))
            .compression(self.zstd.then_some(mcap::Compression::Zstd))
            .compression_threads(0)
            .emit_statistics(true)
            .emit_message_indexes(true)
            .emit_chunk_indexes(true)
            .emit_metadata_indexes(true)
            .emit_summary_offsets(true)
    }
}

/// What a finished file holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteSummary {
    /// The final path.
    pub path: PathBuf,
    /// Messages written.
    pub message_count: u64,
    /// Chunks written.
    pub chunk_count: u32,
    /// File size in bytes.
    pub file_bytes: u64,
}

/// Writes one flight to an MCAP file.
///
/// The file is written as `PATH.part` and renamed to `PATH` by [`FlightWriter::finish`]. The
/// metadata, schemas and channels go into the first chunk, which is flushed at once, so even a
/// file cut right after opening names its topics. Call [`FlightWriter::flush`] at least once a
/// second: a crash then loses at most what was written since.
pub struct FlightWriter {
    mcap: mcap::Writer<BufWriter<File>>,
    part: PartFile,
    /// Channel id of each entry of [`TOPICS`]; `None` until an optional topic's first message.
    channel_ids: [Option<u16>; TOPICS.len()],
    /// MCAP sequence counters for messages that carry no frame number.
    counters: [u32; TOPICS.len()],
    scratch: Vec<u8>,
    /// Telemetry waiting for the next flush (with `separate_frames`).
    held: Vec<(mcap::records::MessageHeader, Vec<u8>)>,
    held_bytes: u64,
    separate_frames: bool,
    chunk_size: u64,
}

impl FlightWriter {
    /// Creates `path.part` with default options and writes the metadata records.
    pub fn create(path: &Path, metadata: &FlightMetadata) -> Result<Self> {
        Self::create_with(path, metadata, &WriterOptions::default())
    }

    /// Creates `path.part` with `options` and writes the metadata records.
    pub fn create_with(
        path: &Path,
        metadata: &FlightMetadata,
        options: &WriterOptions,
    ) -> Result<Self> {
        let (part, file) = PartFile::create(path)?;
        let part_path = part.part_path().to_path_buf();
        let mcap_err = |source| Error::mcap(&part_path, source);
        let mut mcap = options.mcap().create(file).map_err(mcap_err)?;
        for (name, map) in metadata.records() {
            mcap.write_metadata(&mcap::records::Metadata {
                name,
                metadata: map,
            })
            .map_err(mcap_err)?;
        }
        let mut channel_ids = [None; TOPICS.len()];
        for (slot, (topic, type_name)) in channel_ids.iter_mut().zip(TOPICS) {
            if !OPTIONAL_TOPICS.contains(topic) {
                *slot = Some(add_channel(&mut mcap, topic, type_name, &part_path)?);
            }
        }
        mcap.flush().map_err(mcap_err)?;
        Ok(Self {
            mcap,
            part,
            channel_ids,
            counters: [0; TOPICS.len()],
            scratch: Vec::with_capacity(64 * 1024),
            held: Vec::new(),
            held_bytes: 0,
            separate_frames: options.separate_frames,
            chunk_size: options.chunk_size,
        })
    }

    /// Where the file is being written (`PATH.part` until finished).
    pub fn part_path(&self) -> &Path {
        self.part.part_path()
    }

    /// The index of `topic` in [`TOPICS`] (every `FlightMessage` topic is there).
    fn slot(topic: &'static str) -> Result<usize> {
        TOPICS
            .iter()
            .position(|(t, _)| *t == topic)
            .ok_or(Error::Encode {
                type_name: topic,
                reason: "its topic is not one of the flight log's".to_string(),
            })
    }

    /// The channel of a topic slot, added on first use for an optional topic.
    fn channel_id(&mut self, slot: usize) -> Result<u16> {
        if let Some(Some(id)) = self.channel_ids.get(slot) {
            return Ok(*id);
        }
        let (topic, type_name) = TOPICS.get(slot).copied().ok_or(Error::Encode {
            type_name: "topic",
            reason: format!("no topic slot {slot}"),
        })?;
        let path = self.part.part_path().to_path_buf();
        let id = add_channel(&mut self.mcap, topic, type_name, &path)?;
        if let Some(entry) = self.channel_ids.get_mut(slot) {
            *entry = Some(id);
        }
        Ok(id)
    }

    fn mcap_err(&self) -> impl Fn(mcap::McapError) -> Error + '_ {
        move |source| Error::mcap(self.part.part_path(), source)
    }

    fn write_slot(
        &mut self,
        slot: usize,
        log_time_ns: u64,
        publish_time_ns: u64,
        sequence: u32,
    ) -> Result<()> {
        let header = mcap::records::MessageHeader {
            channel_id: self.channel_id(slot)?,
            sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        let data = std::mem::take(&mut self.scratch);
        let result = self.mcap.write_to_known_channel(&header, &data);
        self.scratch = data;
        result.map_err(self.mcap_err())
    }

    /// Writes `msg` on its topic at `log_time_ns` (flight clock). The MCAP sequence number is
    /// the message's `frame_seq` when it has one (low 32 bits), else a per-topic counter; the
    /// publish time is the header stamp.
    pub fn write<M: FlightMessage + FrameNumbered>(
        &mut self,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<()> {
        let slot = Self::slot(M::TOPIC)?;
        let sequence = match msg.frame_seq() {
            Some(seq) => seq as u32,
            None => match self.counters.get_mut(slot) {
                Some(counter) => {
                    *counter = counter.wrapping_add(1);
                    *counter
                }
                None => 0,
            },
        };
        self.scratch.clear();
        messages::encode_into(msg, &mut self.scratch)?;
        if !self.separate_frames {
            return self.write_slot(slot, log_time_ns, msg.header().stamp.as_ns(), sequence);
        }
        let header = mcap::records::MessageHeader {
            channel_id: self.channel_id(slot)?,
            sequence,
            log_time: log_time_ns,
            publish_time: msg.header().stamp.as_ns(),
        };
        self.held_bytes += self.scratch.len() as u64 + 32;
        self.held.push((header, self.scratch.clone()));
        if self.held_bytes >= self.chunk_size {
            self.write_held()?;
        }
        Ok(())
    }

    /// Closes the current (frame) chunk, then writes the held telemetry as chunks of its own.
    fn write_held(&mut self) -> Result<()> {
        if self.held.is_empty() {
            return Ok(());
        }
        self.mcap.flush().map_err(self.mcap_err())?;
        let held = std::mem::take(&mut self.held);
        self.held_bytes = 0;
        for (header, data) in &held {
            self.mcap
                .write_to_known_channel(header, data)
                .map_err(self.mcap_err())?;
        }
        self.mcap.flush().map_err(self.mcap_err())
    }

    /// Writes a camera frame; its MCAP sequence number is `frame_seq` (low 32 bits), which is
    /// how images join the other topics.
    pub fn write_image(
        &mut self,
        log_time_ns: u64,
        frame_seq: u64,
        image: &CompressedImage,
    ) -> Result<()> {
        let slot = Self::slot(CompressedImage::TOPIC)?;
        self.scratch.clear();
        messages::encode_into(image, &mut self.scratch)?;
        self.write_slot(
            slot,
            log_time_ns,
            image.header.stamp.as_ns(),
            frame_seq as u32,
        )
    }

    /// Closes the current chunk and hands everything written so far to the OS, so it survives
    /// the process being killed.
    pub fn flush(&mut self) -> Result<()> {
        if self.held.is_empty() {
            return self.mcap.flush().map_err(self.mcap_err());
        }
        self.write_held()
    }

    /// Writes the summary, syncs the file and renames it to its final name.
    pub fn finish(mut self) -> Result<WriteSummary> {
        self.write_held()?;
        let summary = self.mcap.finish().map_err(self.mcap_err())?;
        let stats = summary.stats.unwrap_or_default();
        let Self { mcap, part, .. } = self;
        let file = mcap.into_inner();
        let path = part.commit(file)?;
        let file_bytes = std::fs::metadata(&path)
            .map(|m| m.len())
            .map_err(|source| Error::Io {
                path: path.clone(),
                source,
            })?;
        Ok(WriteSummary {
            path,
            message_count: stats.message_count,
            chunk_count: stats.chunk_count,
            file_bytes,
        })
    }
}

/// Adds `topic`'s schema (its full `ros2msg` definition) and channel to `mcap`.
fn add_channel(
    mcap: &mut mcap::Writer<BufWriter<File>>,
    topic: &str,
    type_name: &str,
    part_path: &Path,
) -> Result<u16> {
    let mcap_err = |source| Error::mcap(part_path, source);
    let text = schema::full_definition(type_name).ok_or_else(|| Error::Unreadable {
        path: part_path.to_path_buf(),
        reason: format!("no schema for {type_name}"),
    })?;
    let schema_id = mcap
        .add_schema(type_name, SCHEMA_ENCODING, text.as_bytes())
        .map_err(mcap_err)?;
    mcap.add_channel(schema_id, topic, "cdr", &BTreeMap::new())
        .map_err(mcap_err)
}

/// Messages that belong to one camera frame say which.
pub trait FrameNumbered {
    /// The frame's sequence number, if the message has one.
    fn frame_seq(&self) -> Option<u64>;
}

macro_rules! frame_numbered {
    ($($ty:ty),*) => {$(
        impl FrameNumbered for $ty {
            fn frame_seq(&self) -> Option<u64> {
                Some(self.frame_seq)
            }
        }
    )*};
}
frame_numbered!(
    messages::CblEstimate,
    messages::ControlCommand,
    messages::StageTiming,
    messages::TruthState
);

// Several flown commands may follow one frame: numbered by their own counter.
impl FrameNumbered for messages::FlownCommand {
    fn frame_seq(&self) -> Option<u64> {
        None
    }
}

impl FrameNumbered for messages::FlightEvent {
    fn frame_seq(&self) -> Option<u64> {
        self.has_frame_seq.then_some(self.frame_seq)
    }
}
