//! The sample flights come out of their commands (samples/flights/generate.sh) as committed:
//! every message, byte for byte, and every metadata record but `cbl.recorder`, which names the
//! toolkit revision that wrote the file.

use std::path::Path;
use std::process::Command;

use flightlog::FlightLog;

type Messages = Vec<(String, u64, u32, Vec<u8>)>;
type Metadata = Vec<(String, Vec<(String, String)>)>;

fn contents(path: &Path) -> (Messages, Metadata) {
    let log = FlightLog::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let topic = |id: u16| log.channels().get(&id).map(|c| c.topic.clone()).unwrap();
    let messages = log
        .messages(None)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (topic(m.channel_id), m.log_time_ns, m.sequence, m.data)
        })
        .collect();
    let metadata = log
        .metadata_records()
        .iter()
        .filter(|(name, _)| name != "cbl.recorder")
        .map(|(name, map)| {
            (
                name.clone(),
                map.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
            )
        })
        .collect();
    (messages, metadata)
}

#[test]
fn the_simulated_samples_regenerate_from_their_commands() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(root.join("samples/flights/generate.sh"))
        .arg(dir.path())
        .env("CBL", env!("CARGO_BIN_EXE_cbl"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in ["clean.mcap", "windy.mcap", "crash.mcap"] {
        let (messages, metadata) = contents(&root.join("samples/flights").join(name));
        let (again, again_metadata) = contents(&dir.path().join(name));
        assert!(messages.len() > 500, "{name}: {} messages", messages.len());
        assert!(
            messages == again,
            "{name}: the messages differ from the committed sample"
        );
        assert_eq!(metadata, again_metadata, "{name}");
    }
}
