//! The hostile-file set (`tests/hostile/`): small files, each wrong in one way, that every
//! command reading a flight is run on with its expected result committed beside it.
//!
//! Every file is made here from a small flight our writer produces, so the set regenerates
//! byte for byte (`tests/cli/hostile.rs` checks it does).

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use flightlog::messages::{self, *};
use flightlog::metadata::{FlightInfo, FlightMetadata, RecorderInfo};
use flightlog::{FlightLog, FlightWriter, WriterOptions, synthetic};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One file of the set.
#[derive(Debug, Clone)]
pub struct HostileFile {
    /// File name.
    pub name: String,
    /// What is wrong with it, in words.
    pub what: String,
    /// Image topic to fly it from as a bag.
    pub image_topic: &'static str,
    /// Its bytes.
    pub bytes: Vec<u8>,
}

fn file(name: &str, what: &str, bytes: Vec<u8>) -> HostileFile {
    HostileFile {
        name: name.to_string(),
        what: what.to_string(),
        image_topic: TOPIC_IMAGE,
        bytes,
    }
}

/// A 32×24 grey-gradient JPEG: small, and decodes.
fn tiny_jpeg(seq: u64) -> Vec<u8> {
    let pixels: Vec<u8> = (0..32 * 24)
        .map(|i| ((i % 32) as u64 * 8 + seq * 3) as u8)
        .collect();
    let mut out = Vec::new();
    let mut encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 60);
    encoder
        .encode(&pixels, 32, 24, image::ExtendedColorType::L8)
        .expect("a 32x24 grey image encodes as JPEG");
    out
}

/// The base: 12 frames of the synthetic flight with real tiny JPEGs, small chunks.
fn base_flight(
    dir: &Path,
    name: &str,
    image: impl FnMut(&TruthState) -> Vec<u8>,
) -> anyhow::Result<Vec<u8>> {
    let path = dir.join(name);
    let options = WriterOptions {
        chunk_size: 4096,
        zstd: true,
        separate_frames: true,
    };
    synthetic::write_flight(&path, 12, 4, &options, image)?;
    Ok(std::fs::read(&path)?)
}

/// Top-level records of an MCAP file: (offset, opcode, body length).
fn top_level(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while let Some(head) = bytes.get(at..at + 9) {
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8])) as usize;
        if at + 9 + len > bytes.len() {
            break;
        }
        out.push((at, head[0], len));
        at += 9 + len;
    }
    out
}

fn opcode_slug(opcode: u8) -> &'static str {
    match opcode {
        0x01 => "header",
        0x02 => "footer",
        0x03 => "schema",
        0x04 => "channel",
        0x05 => "message",
        0x06 => "chunk",
        0x07 => "message-index",
        0x08 => "chunk-index",
        0x09 => "attachment",
        0x0a => "attachment-index",
        0x0b => "statistics",
        0x0c => "metadata",
        0x0d => "metadata-index",
        0x0e => "summary-offset",
        0x0f => "data-end",
        _ => "other",
    }
}

/// Rewrites the messages of `bytes` through `edit` (topic, data → the messages to write in its
/// place), keeping channels, schemas and metadata, uncompressed.
fn rewrite(
    dir: &Path,
    bytes: &[u8],
    edit: impl FnMut(&str, u32, &[u8]) -> Vec<Vec<u8>>,
) -> anyhow::Result<Vec<u8>> {
    rewrite_with(dir, bytes, |_, _| {}, edit)
}

/// A copy of the flight log `bytes` (uncompressed) whose metadata records went through
/// `edit_metadata` (record name, its map, changed in place), every message kept: for a flight
/// whose metadata holds hostile strings (`tests/cli/untrusted.rs`).
pub fn with_metadata(
    dir: &Path,
    bytes: &[u8],
    edit_metadata: impl FnMut(&str, &mut BTreeMap<String, String>),
) -> anyhow::Result<Vec<u8>> {
    rewrite_with(dir, bytes, edit_metadata, |_, _, data| vec![data.to_vec()])
}

fn rewrite_with(
    dir: &Path,
    bytes: &[u8],
    mut edit_metadata: impl FnMut(&str, &mut BTreeMap<String, String>),
    mut edit: impl FnMut(&str, u32, &[u8]) -> Vec<Vec<u8>>,
) -> anyhow::Result<Vec<u8>> {
    let path = dir.join("rewrite-input.mcap");
    std::fs::write(&path, bytes)?;
    let log = FlightLog::open(&path)?;
    let mut out = Cursor::new(Vec::new());
    {
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library("cbl hostile-set generator")
            .compression(None)
            .chunk_size(Some(4096))
            .create(&mut out)?;
        let mut ids = BTreeMap::new();
        for channel in log.channels().values() {
            let schema = writer.add_schema(
                &channel.schema_name,
                &channel.schema_encoding,
                &channel.schema_data,
            )?;
            let id = writer.add_channel(
                schema,
                &channel.topic,
                &channel.message_encoding,
                &channel.metadata,
            )?;
            ids.insert(channel.id, (id, channel.topic.clone()));
        }
        for (name, map) in log.metadata_records() {
            let mut map = map.clone();
            edit_metadata(name, &mut map);
            writer.write_metadata(&mcap::records::Metadata {
                name: name.clone(),
                metadata: map,
            })?;
        }
        for raw in log.messages(None)? {
            let raw = raw?;
            let Some((id, topic)) = ids.get(&raw.channel_id) else {
                continue;
            };
            for data in edit(topic, raw.sequence, &raw.data) {
                writer.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: *id,
                        sequence: raw.sequence,
                        log_time: raw.log_time_ns,
                        publish_time: raw.publish_time_ns,
                    },
                    &data,
                )?;
            }
        }
        writer.finish()?;
    }
    Ok(out.into_inner())
}

/// An MCAP file written with the `mcap` crate alone: channels (topic, schema name, schema
/// encoding, message encoding) and messages (channel index, data).
fn foreign(
    channels: &[(&str, &str, &str, &str)],
    messages: &[(usize, Vec<u8>)],
) -> anyhow::Result<Vec<u8>> {
    let mut out = Cursor::new(Vec::new());
    {
        let mut writer = mcap::WriteOptions::new()
            .profile("")
            .library("cbl hostile-set generator")
            .compression(None)
            .create(&mut out)?;
        let mut ids = Vec::new();
        for (topic, schema, schema_encoding, encoding) in channels {
            let schema = writer.add_schema(schema, schema_encoding, b"{}")?;
            ids.push(writer.add_channel(schema, topic, encoding, &BTreeMap::new())?);
        }
        for (n, (channel, data)) in messages.iter().enumerate() {
            let t = 1_000_000_000 + n as u64 * 33_333_333;
            writer.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ids[*channel],
                    sequence: n as u32,
                    log_time: t,
                    publish_time: t,
                },
                data,
            )?;
        }
        writer.finish()?;
    }
    Ok(out.into_inner())
}

/// A flight with NaN and infinite estimates (and truth), written by our writer.
fn nan_flight(dir: &Path) -> anyhow::Result<Vec<u8>> {
    let path = dir.join("nan.mcap");
    let metadata = FlightMetadata {
        flight: FlightInfo {
            id: "hostile-nan".into(),
            source: "synthetic".into(),
            start_time_ns: synthetic::EPOCH_NS,
            ..FlightInfo::default()
        },
        recorder: RecorderInfo {
            toolkit_version: "hostile".into(),
            ..RecorderInfo::default()
        },
        ..FlightMetadata::default()
    };
    let mut writer = FlightWriter::create(&path, &metadata)?;
    let specials = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e308, -0.0];
    for seq in 0..10u64 {
        let t = synthetic::capture_ns(seq);
        let special = specials[seq as usize % specials.len()];
        let mut truth = synthetic::truth(seq);
        if seq % 3 == 0 {
            truth.y_m = special;
        }
        writer.write_image(
            t + 1,
            seq,
            &CompressedImage {
                header: Header::new(t, "camera"),
                format: "jpeg".into(),
                data: tiny_jpeg(seq),
            },
        )?;
        writer.write(t + 1, &truth)?;
        writer.write(
            t + 2,
            &CblEstimate {
                header: Header::new(t, "camera"),
                frame_seq: seq,
                angle_rad: special,
                distance_evaluated: true,
                distance: -special,
            },
        )?;
        writer.write(
            t + 3,
            &ControlCommand {
                header: Header::new(t + 3, "base_link"),
                frame_seq: seq,
                action: Action::Forward,
                pitch: special as f32,
                roll: 0.0,
                yaw: 0.0,
                out_of_bounds_s: special,
            },
        )?;
    }
    writer.finish()?;
    Ok(std::fs::read(&path)?)
}

/// A file holding one attachment whose record stops before its CRC.
fn short_attachment() -> Vec<u8> {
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
    let mut header = string("");
    header.extend(string("cbl hostile-set generator"));
    let mut attachment = 1u64.to_le_bytes().to_vec();
    attachment.extend_from_slice(&1u64.to_le_bytes());
    attachment.extend(string("notes.txt"));
    attachment.extend(string("text/plain"));
    attachment.extend_from_slice(&0u64.to_le_bytes()); // no data, and no CRC after it
    let mut bytes = mcap::MAGIC.to_vec();
    bytes.extend(record(0x01, &header));
    bytes.extend(record(0x09, &attachment));
    bytes.extend(record(0x0f, &0u32.to_le_bytes()));
    let mut footer = 0u64.to_le_bytes().to_vec();
    footer.extend_from_slice(&0u64.to_le_bytes());
    footer.extend_from_slice(&0u32.to_le_bytes());
    bytes.extend(record(0x02, &footer));
    bytes.extend_from_slice(mcap::MAGIC);
    bytes
}

/// A bag of raw frames on `/camera/image`: a good one, then inconsistent ones.
fn raw_bag() -> anyhow::Result<Vec<u8>> {
    let good = messages::Image {
        header: Header::new(1_000_000_000, "camera"),
        height: 24,
        width: 32,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 96,
        data: vec![128; 96 * 24],
    };
    let short_step = messages::Image {
        step: 10,
        ..good.clone()
    };
    let short_data = messages::Image {
        data: vec![1; 100],
        ..good.clone()
    };
    let huge = messages::Image {
        height: u32::MAX,
        width: u32::MAX,
        step: u32::MAX,
        ..good.clone()
    };
    let float = messages::Image {
        encoding: "32FC1".into(),
        ..good.clone()
    };
    let mut frames = Vec::new();
    for image in [&good, &short_step, &short_data, &huge, &float, &good] {
        frames.push((0, messages::encode(image)?));
    }
    frames.push((0, b"\x00\x01\x00\x00short".to_vec()));
    foreign(
        &[("/camera/image", "sensor_msgs/msg/Image", "ros2msg", "cdr")],
        &frames,
    )
}

/// Writes nothing; returns every file of the set with its bytes.
pub fn make_set(scratch: &Path) -> anyhow::Result<Vec<HostileFile>> {
    let base = base_flight(scratch, "base.mcap", |t| tiny_jpeg(t.frame_seq))?;
    let records = top_level(&base);
    let mut set = vec![
        file("empty.mcap", "0 bytes", Vec::new()),
        file(
            "not-mcap.mcap",
            "a text file with an .mcap name",
            b"# notes\nthis is not a flight log\n".to_vec(),
        ),
        file(
            "magic-only.mcap",
            "the MCAP magic and nothing else",
            mcap::MAGIC.to_vec(),
        ),
        {
            let mut rng = ChaCha8Rng::seed_from_u64(12);
            let noise: Vec<u8> = (0..4096).map(|_| rng.random()).collect();
            file("noise.mcap", "4 KiB of random bytes", noise)
        },
        {
            let mut bytes = mcap::MAGIC.to_vec();
            let mut rng = ChaCha8Rng::seed_from_u64(13);
            bytes.extend((0..4096).map(|_| rng.random::<u8>()));
            file(
                "magic-then-noise.mcap",
                "the MCAP magic, then 4 KiB of random bytes",
                bytes,
            )
        },
        file(
            "good.mcap",
            "the base flight itself, undamaged (the control)",
            base.clone(),
        ),
    ];
    // A cut inside the first record of every type the base has.
    let mut seen = Vec::new();
    for &(at, opcode, len) in &records {
        if seen.contains(&opcode) {
            continue;
        }
        seen.push(opcode);
        let cut = at + 9 + len / 2;
        set.push(file(
            &format!("cut-in-{}.mcap", opcode_slug(opcode)),
            &format!(
                "cut in the middle of the first {} record (byte {cut} of {})",
                opcode_slug(opcode),
                base.len()
            ),
            base[..cut].to_vec(),
        ));
    }
    let chunks: Vec<_> = records.iter().filter(|r| r.1 == 0x06).copied().collect();
    for (k, &(at, _, _)) in chunks.iter().enumerate() {
        let mut bytes = base.clone();
        bytes[at + 9 + 24] ^= 0x01; // the chunk's uncompressed CRC
        set.push(file(
            &format!("crc-flip-chunk-{k}.mcap"),
            &format!("chunk {k} of {} (byte {at}) fails its CRC", chunks.len()),
            bytes,
        ));
    }
    if let Some(&(at, _, len)) = chunks.get(1) {
        let mut bytes = base[..at].to_vec();
        bytes.push(0x06);
        bytes.extend_from_slice(&u64::MAX.to_le_bytes());
        bytes.extend_from_slice(&base[at + 9..at + 9 + len / 2]);
        set.push(file(
            "unfinished-chunk.mcap",
            "the writer stopped inside chunk 1: its length is still the placeholder u64::MAX",
            bytes,
        ));
    }
    if let Some(&(at, _, _)) = chunks.first() {
        let mut bytes = base.clone();
        bytes[at + 1..at + 9].copy_from_slice(&(1u64 << 62).to_le_bytes());
        set.push(file(
            "absurd-chunk-length.mcap",
            "chunk 0 claims 2^62 bytes (the summary is intact)",
            bytes,
        ));
        let mut bytes = base.clone();
        bytes[at + 9 + 16..at + 9 + 24].copy_from_slice(&(4u64 << 30).to_le_bytes());
        set.push(file(
            "absurd-uncompressed-size.mcap",
            "chunk 0 claims 4 GiB uncompressed",
            bytes,
        ));
    }
    {
        let mut bytes = base.clone();
        let footer = bytes.len() - 8 - 29;
        bytes[footer + 9..footer + 17].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
        set.push(file(
            "absurd-summary-start.mcap",
            "the footer's summary start points far past the end of the file",
            bytes,
        ));
        let mut bytes = base.clone();
        let crc_at = bytes.len() - 8 - 4;
        bytes[crc_at] ^= 0x01;
        set.push(file(
            "summary-crc-flip.mcap",
            "the summary fails its CRC (the data section is intact)",
            bytes,
        ));
    }
    set.push(file(
        "zero-messages.mcap",
        "a complete flight log with metadata and no messages",
        {
            let path = scratch.join("zero.mcap");
            FlightWriter::create(&path, &FlightMetadata::default())?.finish()?;
            std::fs::read(&path)?
        },
    ));
    set.push(file(
        "foreign-schemas.mcap",
        "our topic names holding other types (std_msgs/msg/String, a protobuf image)",
        foreign(
            &[
                ("/cbl/estimate", "std_msgs/msg/String", "ros2msg", "cdr"),
                (
                    "/camera/image/compressed",
                    "foxglove.CompressedImage",
                    "protobuf",
                    "protobuf",
                ),
                ("/sim/truth", "cbl_msgs/msg/TruthState", "ros2msg", "cdr"),
            ],
            &[
                (0, b"\x00\x01\x00\x00\x06\x00\x00\x00hello\x00".to_vec()),
                (1, vec![0x0a, 0x03, 1, 2, 3]),
                (2, b"\x00\x01\x00\x00".to_vec()),
            ],
        )?,
    ));
    set.push(file(
        "json-encoded.mcap",
        "our topics and type names, JSON-encoded messages (not CDR)",
        foreign(
            &[
                (
                    "/cbl/estimate",
                    "cbl_msgs/msg/CblEstimate",
                    "jsonschema",
                    "json",
                ),
                (
                    "/camera/image/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    "jsonschema",
                    "json",
                ),
            ],
            &[
                (0, br#"{"frame_seq":0,"angle_rad":1.57}"#.to_vec()),
                (1, br#"{"format":"jpeg","data":"AAEC"}"#.to_vec()),
            ],
        )?,
    ));
    set.push(file(
        "non-jpeg-frames.mcap",
        "a flight whose camera frames are not images",
        base_flight(scratch, "nonjpeg.mcap", |t| {
            format!("not a jpeg, frame {}", t.frame_seq).into_bytes()
        })?,
    ));
    set.push(file(
        "nan-estimates.mcap",
        "estimates, commands and truth with NaN, ±inf, 1e308 and -0",
        nan_flight(scratch)?,
    ));
    set.push(file(
        "undecodable-messages.mcap",
        "one estimate, one command and one image cut short: they do not decode",
        rewrite(scratch, &base, |topic, seq, data| {
            let cut = match topic {
                TOPIC_ESTIMATE | TOPIC_COMMAND | TOPIC_IMAGE => seq == 3,
                _ => false,
            };
            vec![if cut {
                data[..data.len().min(9)].to_vec()
            } else {
                data.to_vec()
            }]
        })?,
    ));
    set.push(file(
        "duplicate-messages.mcap",
        "every estimate and truth message written twice",
        rewrite(scratch, &base, |topic, _, data| match topic {
            TOPIC_ESTIMATE | TOPIC_TRUTH => vec![data.to_vec(), data.to_vec()],
            _ => vec![data.to_vec()],
        })?,
    ));
    set.push(file(
        "short-attachment.mcap",
        "an attachment record four bytes too short to hold its CRC (found by the fuzzer: the \
         mcap crate's parser panicked on it)",
        short_attachment(),
    ));
    set.push(HostileFile {
        image_topic: "/camera/image",
        ..file(
            "raw-image-inconsistent.mcap",
            "a bag of raw frames: good, step too short, data too short, 2^32-pixel sides, an \
             unsupported encoding, good, undecodable",
            raw_bag()?,
        )
    });
    Ok(set)
}

/// The set's README: every file and what is wrong with it.
pub fn readme(set: &[HostileFile]) -> String {
    let mut out = String::from(
        "# Hostile files\n\n\
         Each file is wrong in one way. `tests/cli/hostile.rs` runs every command that reads a \
         flight on each of them and checks: no panic, one clear line naming the file when it \
         fails, the exit code in `expected/exits.tsv`, `cbl info --json` and `cbl recover \
         --json` as in `expected/`, and no output left under its final name when a command \
         fails. The files regenerate byte for byte from `fuzz/src/hostile.rs`; after a change \
         of behaviour, `CBL_BLESS=1 cargo test --release --test cli hostile` rewrites the \
         expectations (review the diff).\n\n\
         | file | what is wrong |\n|---|---|\n",
    );
    for f in set {
        out.push_str(&format!("| `{}` | {} |\n", f.name, f.what));
    }
    out
}
