//! The MCAP conformance inputs of the upstream `foxglove/mcap` repository
//! (`tests/conformance/data`, regenerated with its generator and checked against its published
//! sha256: tests/conformance/README.md). Every file is valid MCAP; the reader must read each one
//! as complete, through the index where the summary covers the data and front to back always,
//! with exactly the schemas, channels, messages, metadata and attachments of the upstream
//! record list, as the upstream indexed and streamed reader runners check. And each file cut at
//! every record boundary still gives every record that was complete before the cut.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use flightlog::{FlightLog, Integrity};
use serde_json::Value;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/conformance/data")
}

fn inputs() -> Vec<PathBuf> {
    let mut files = Vec::new();
    for group in std::fs::read_dir(data_dir()).unwrap() {
        for entry in std::fs::read_dir(group.unwrap().path()).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "mcap") {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

type Message = (u16, u32, u64, u64, Vec<u8>);
type Attachment = (String, String, u64, u64, Vec<u8>);

/// What a reader must give for a file: the upstream indexed-reader expectations (schemas and
/// channels deduplicated by id, messages in log-time order) plus metadata and attachments.
#[derive(Debug, Default, PartialEq)]
struct Content {
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    channels: BTreeMap<u16, (String, String, BTreeMap<String, String>, u16)>,
    messages: Vec<Message>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    attachments: Vec<Attachment>,
}

fn field<'a>(record: &'a Value, name: &str) -> &'a Value {
    record["fields"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f[0] == name)
        .map(|f| &f[1])
        .unwrap_or_else(|| panic!("no field {name} in {record}"))
}

fn number<T: std::str::FromStr>(record: &Value, name: &str) -> T
where
    T::Err: std::fmt::Debug,
{
    field(record, name).as_str().unwrap().parse().unwrap()
}

fn text(record: &Value, name: &str) -> String {
    field(record, name).as_str().unwrap().to_string()
}

fn bytes(record: &Value, name: &str) -> Vec<u8> {
    field(record, name)
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_str().unwrap().parse().unwrap())
        .collect()
}

fn map(record: &Value, name: &str) -> BTreeMap<String, String> {
    field(record, name)
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
        .collect()
}

fn expected(mcap: &Path) -> Content {
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(mcap.with_extension("json")).unwrap())
            .unwrap();
    let mut c = Content::default();
    let mut in_data = true;
    for r in json["records"].as_array().unwrap() {
        match r["type"].as_str().unwrap() {
            "DataEnd" => in_data = false,
            "Schema" => {
                c.schemas.entry(number(r, "id")).or_insert((
                    text(r, "name"),
                    text(r, "encoding"),
                    bytes(r, "data"),
                ));
            }
            "Channel" => {
                c.channels.entry(number(r, "id")).or_insert((
                    text(r, "topic"),
                    text(r, "message_encoding"),
                    map(r, "metadata"),
                    number(r, "schema_id"),
                ));
            }
            "Message" => c.messages.push((
                number(r, "channel_id"),
                number(r, "sequence"),
                number(r, "log_time"),
                number(r, "publish_time"),
                bytes(r, "data"),
            )),
            "Metadata" if in_data => c.metadata.push((text(r, "name"), map(r, "metadata"))),
            "Attachment" if in_data => c.attachments.push((
                text(r, "name"),
                text(r, "media_type"),
                number(r, "log_time"),
                number(r, "create_time"),
                bytes(r, "data"),
            )),
            _ => {}
        }
    }
    c.messages.sort();
    c
}

fn content(log: &FlightLog) -> Content {
    let mut c = Content::default();
    for ch in log.channels().values() {
        if ch.schema_id != 0 {
            c.schemas.insert(
                ch.schema_id,
                (
                    ch.schema_name.clone(),
                    ch.schema_encoding.clone(),
                    ch.schema_data.clone(),
                ),
            );
        }
        c.channels.insert(
            ch.id,
            (
                ch.topic.clone(),
                ch.message_encoding.clone(),
                ch.metadata.clone(),
                ch.schema_id,
            ),
        );
    }
    for m in log.messages(None).unwrap() {
        let m = m.unwrap();
        c.messages.push((
            m.channel_id,
            m.sequence,
            m.log_time_ns,
            m.publish_time_ns,
            m.data,
        ));
    }
    c.messages.sort();
    c.metadata = log.metadata_records().to_vec();
    for a in log.attachments() {
        let a = log.read_attachment(a).unwrap();
        c.attachments.push((
            a.info.name,
            a.info.media_type,
            a.info.log_time_ns,
            a.info.create_time_ns,
            a.data,
        ));
    }
    c
}

#[test]
fn every_conformance_input_reads_complete_with_its_records() {
    let files = inputs();
    assert_eq!(files.len(), 416, "the upstream suite has 416 inputs");
    let mut indexed = 0;
    for path in &files {
        let want = expected(path);
        for (how, log) in [
            ("indexed", FlightLog::open(path)),
            ("linear", FlightLog::open_linear(path)),
        ] {
            let name = path.file_name().unwrap().to_string_lossy();
            let log = log.unwrap_or_else(|e| panic!("{name} ({how}): {e}"));
            assert_eq!(log.integrity(), &Integrity::Complete, "{name} ({how})");
            assert!(
                log.problems().is_empty(),
                "{name} ({how}): {:?}",
                log.problems()
            );
            assert_eq!(content(&log), want, "{name} ({how})");
            assert_eq!(
                log.message_count(),
                want.messages.len() as u64,
                "{name} ({how})"
            );
            if how == "indexed" {
                assert_eq!(log.is_indexed(), summary_covers(path), "{name}");
                indexed += usize::from(log.is_indexed());
            }
        }
    }
    assert!(indexed > 30, "only {indexed} files read through the index");
}

/// Whether a variant's summary says where everything is (from the upstream feature codes in
/// its name): statistics, and for messages chunks with a chunk index and the channels (and
/// their schemas) repeated, for metadata a metadata index, for attachments an attachment index.
fn summary_covers(path: &Path) -> bool {
    let stem = path.file_stem().unwrap().to_string_lossy();
    let mut parts = stem.split('-');
    let group = parts.next().unwrap();
    let features: Vec<&str> = parts.collect();
    let has = |f: &str| features.contains(&f);
    has("st")
        && match group {
            "OneMessage" | "TenMessages" => has("ch") && has("chx") && has("rch") && has("rsh"),
            "OneSchemalessMessage" => has("ch") && has("chx") && has("rch"),
            "OneMetadata" => has("mdx"),
            "OneAttachment" => has("ax"),
            _ => true,
        }
}

/// Top-level record boundaries of a file: (offset, end) of each record after the magic.
fn records(bytes: &[u8]) -> Vec<(u64, u64)> {
    let mut at = 8usize;
    let mut out = Vec::new();
    while at + 9 <= bytes.len() - 8 {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((at as u64, (at + 9 + len) as u64));
        at += 9 + len;
    }
    out
}

#[test]
fn cut_at_every_record_boundary_keeps_every_complete_record() {
    let dir = tempfile::tempdir().unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let mut cuts = 0;
    for path in inputs() {
        let bytes = std::fs::read(&path).unwrap();
        let spans = records(&bytes);
        let end_of = |offset: u64| {
            spans
                .iter()
                .find(|(start, _)| *start == offset)
                .map(|(_, end)| *end)
                .unwrap()
        };
        let full = FlightLog::open_linear(&path).unwrap();
        let messages: Vec<_> = full.messages(None).unwrap().map(Result::unwrap).collect();
        for &(_, boundary) in &spans {
            let boundary = boundary as usize;
            std::fs::write(&cut_path, &bytes[..boundary]).unwrap();
            cuts += 1;
            let want: Vec<_> = messages
                .iter()
                .filter(|m| end_of(m.record_offset) as usize <= boundary)
                .map(|m| (m.channel_id, m.log_time_ns, m.data.clone()))
                .collect();
            let want_attachments: Vec<_> = full
                .attachments()
                .iter()
                .filter(|a| end_of(a.offset) as usize <= boundary)
                .map(|a| a.name.clone())
                .collect();
            let name = format!("{} cut at {boundary}", path.display());
            match FlightLog::open_linear(&cut_path) {
                Ok(log) => {
                    let got: Vec<_> = log
                        .messages(None)
                        .unwrap()
                        .map(|m| {
                            let m = m.unwrap();
                            (m.channel_id, m.log_time_ns, m.data)
                        })
                        .collect();
                    assert_eq!(got, want, "{name}");
                    let got: Vec<_> = log.attachments().iter().map(|a| a.name.clone()).collect();
                    assert_eq!(got, want_attachments, "{name}");
                    if boundary < bytes.len() {
                        assert!(
                            !log.integrity().is_complete(),
                            "{name}: {:?}",
                            log.integrity()
                        );
                    }
                }
                // Nothing complete before the cut: nothing to lose.
                Err(_) => assert!(want.is_empty() && want_attachments.is_empty(), "{name}"),
            }
        }
    }
    assert!(cuts > 3000, "{cuts} cuts");
}
