//! Finding and loading the ONNX Runtime library.
//!
//! `ort` is built with `load-dynamic`: nothing is downloaded at build time, and the library is
//! opened when the first model loads. When `ORT_DYLIB_PATH` is set, that file is used and
//! nothing else. Otherwise it is looked for in a `.ort/lib/` directory beside the binary or in
//! one of its parents, in the current directory or one of its parents, and in the workspace the
//! binary was built from. `scripts/setup.sh` puts it in `.ort/lib/` from the `onnxruntime` wheel
//! on PyPI.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::{Error, Result};

/// The ONNX Runtime release whose API level `ort` is built for.
pub const ONNXRUNTIME_VERSION: &str = "1.31.1";

const LIB_NAME: &str = "libonnxruntime.so";

/// A loaded ONNX Runtime.
#[derive(Debug)]
pub struct Runtime {
    environment: ort::environment::Environment,
    library: PathBuf,
    version: String,
}

static RUNTIME: OnceLock<std::result::Result<Runtime, Error>> = OnceLock::new();

fn ort_dir_candidates(start: &Path) -> impl Iterator<Item = PathBuf> + '_ {
    start
        .ancestors()
        .map(|dir| dir.join(".ort").join("lib").join(LIB_NAME))
}

/// Where the library is looked for, in order (only `ORT_DYLIB_PATH` when it is set).
pub fn search_path() -> Vec<PathBuf> {
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH") {
        return vec![PathBuf::from(path)];
    }
    let mut paths = Vec::new();
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        paths.extend(ort_dir_candidates(dir));
    }
    if let Ok(cwd) = std::env::current_dir() {
        paths.extend(ort_dir_candidates(&cwd));
    }
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    paths.push(workspace.join(".ort").join("lib").join(LIB_NAME));
    let mut seen = std::collections::BTreeSet::new();
    paths.retain(|p| seen.insert(p.clone()));
    paths
}

fn how_to_get_it() -> String {
    format!(
        "run `scripts/setup.sh` from the cbl repository (it fetches the onnxruntime=={ONNXRUNTIME_VERSION} \
         wheel from PyPI into .ort/lib/), or set ORT_DYLIB_PATH to a libonnxruntime.so of version \
         1.{} or newer",
        ort::MINOR_VERSION
    )
}

impl Runtime {
    /// The process's ONNX Runtime, loaded on first use.
    pub fn get() -> Result<&'static Runtime> {
        RUNTIME
            .get_or_init(Self::load)
            .as_ref()
            .map_err(Clone::clone)
    }

    fn load() -> Result<Runtime> {
        let candidates = search_path();
        let Some(library) = candidates.iter().find(|p| p.is_file()).cloned() else {
            if let Some(set) = std::env::var_os("ORT_DYLIB_PATH") {
                return Err(Error::Runtime(format!(
                    "ORT_DYLIB_PATH={}: no such file; {}",
                    PathBuf::from(set).display(),
                    how_to_get_it()
                )));
            }
            return Err(Error::Runtime(format!(
                "ONNX Runtime library not found ({} places looked at, first {}); {}",
                candidates.len(),
                candidates
                    .first()
                    .map(|p| p.display().to_string())
                    .unwrap_or_default(),
                how_to_get_it()
            )));
        };
        let builder = ort::init_from(&library).map_err(|e| {
            Error::Runtime(format!("{}: {e}; {}", library.display(), how_to_get_it()))
        })?;
        let environment = builder
            .with_name("cbl")
            .build()
            .map_err(|e| Error::Runtime(format!("{}: {e}", library.display())))?;
        let resolved = library.canonicalize().unwrap_or_else(|_| library.clone());
        let version = resolved
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.split(".so.").nth(1))
            .map(str::to_string)
            .unwrap_or_else(|| "unknown".to_string());
        Ok(Runtime {
            environment,
            library,
            version,
        })
    }

    /// The environment sessions are built in.
    pub fn environment(&self) -> &ort::environment::Environment {
        &self.environment
    }

    /// The library file that was loaded.
    pub fn library(&self) -> &Path {
        &self.library
    }

    /// Its version, from the file name (e.g. `1.31.1`).
    pub fn version(&self) -> &str {
        &self.version
    }
}
