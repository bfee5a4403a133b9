//! What commands read: flight files named on the command line, the `samples/` directory, and
//! file names made from untrusted strings.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

/// Which files of a directory a command takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Take {
    /// Every `*.mcap` file (analysis: replays and re-flies are flights too).
    AllFlights,
    /// Source flights only: not the outputs earlier replays and re-flies left beside them under
    /// their default names ([`EARLIER_OUTPUTS`]), so running a command twice does not replay
    /// the replays.
    Sources,
}

/// The default names of replay and re-fly outputs beside their sources.
pub const EARLIER_OUTPUTS: [&str; 3] = [".replay.mcap", ".controller.mcap", ".refly.mcap"];

/// Every flight file named: files as given; for a directory, its regular `*.mcap` files in name
/// order (not `*.mcap.part`, not subdirectories), which `take` may narrow. A directory with no
/// `*.mcap` file is an error naming it; so is taking no source flight at all.
pub fn flight_files(paths: &[PathBuf], take: Take) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for path in paths {
        if !path.is_dir() {
            out.push(path.clone());
            continue;
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("{}: cannot list", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "mcap") && p.is_file())
            .collect();
        files.sort();
        if files.is_empty() {
            bail!("{}: no .mcap files in this directory", path.display());
        }
        if take == Take::Sources {
            files.retain(|f| {
                let name = f
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                !EARLIER_OUTPUTS.iter().any(|s| name.ends_with(s))
            });
        }
        out.extend(files);
    }
    if out.is_empty() {
        bail!(
            "no source flights among {}",
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(out)
}

/// `samples/` of the cbl source tree: beside the current directory, the binary, or where it was
/// built.
pub fn samples_dir() -> Option<PathBuf> {
    let mut starts: Vec<PathBuf> = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        starts.push(cwd);
    }
    if let Ok(exe) = std::env::current_exe() {
        starts.push(exe);
    }
    starts.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    starts
        .iter()
        .flat_map(|s| s.ancestors().map(|d| d.join("samples")).collect::<Vec<_>>())
        .find(|d| d.join("models").is_dir())
}

/// A sample model by file name (`angle_v1.onnx`), the default of commands that fly.
pub fn sample_model(name: &str) -> Result<PathBuf> {
    let Some(dir) = samples_dir() else {
        bail!(
            "no samples/models directory found for the default {name}; pass --angle-model and --distance-model"
        );
    };
    let path = dir.join("models").join(name);
    if !path.is_file() {
        bail!(
            "{}: the default sample model is missing; pass --angle-model and --distance-model",
            path.display()
        );
    }
    Ok(path)
}

pub use flightlog::safe_file_name;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directories_give_their_flights_in_name_order_with_one_rule() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "b.mcap",
            "a.mcap",
            "a.replay.mcap",
            "a.refly.mcap",
            "c.mcap.part",
            "notes.txt",
        ] {
            std::fs::write(dir.path().join(name), b"").unwrap();
        }
        std::fs::create_dir(dir.path().join("sub.mcap")).unwrap();
        let names = |take| {
            flight_files(&[dir.path().to_path_buf()], take)
                .unwrap()
                .iter()
                .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
        };
        assert_eq!(
            names(Take::AllFlights),
            ["a.mcap", "a.refly.mcap", "a.replay.mcap", "b.mcap"]
        );
        assert_eq!(names(Take::Sources), ["a.mcap", "b.mcap"]);
        // A file is taken as named, whatever its name.
        let replay = dir.path().join("a.replay.mcap");
        assert_eq!(
            flight_files(std::slice::from_ref(&replay), Take::Sources).unwrap(),
            [replay]
        );
        let empty = tempfile::tempdir().unwrap();
        let e = flight_files(&[empty.path().to_path_buf()], Take::AllFlights).unwrap_err();
        assert!(e.to_string().contains("no .mcap files"), "{e}");
        let only_outputs = tempfile::tempdir().unwrap();
        std::fs::write(only_outputs.path().join("x.replay.mcap"), b"").unwrap();
        let e = flight_files(&[only_outputs.path().to_path_buf()], Take::Sources).unwrap_err();
        assert!(e.to_string().starts_with("no source flights among"), "{e}");
    }
}
