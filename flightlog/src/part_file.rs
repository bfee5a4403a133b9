//! Output files that appear under their final name only when complete.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// A file written as `NAME.part` and renamed to `NAME` by [`PartFile::commit`].
///
/// A run that fails or is killed leaves only the `.part` file, never a half file under the
/// final name. For flight logs the `.part` file is still readable (and `cbl recover` turns it
/// into a complete log).
#[derive(Debug)]
pub struct PartFile {
    final_path: PathBuf,
    part_path: PathBuf,
}

impl PartFile {
    /// The `.part` path for `final_path`.
    pub fn part_path_for(final_path: &Path) -> PathBuf {
        let mut name = final_path.as_os_str().to_owned();
        name.push(".part");
        PathBuf::from(name)
    }

    /// Creates (truncating) `final_path.part` and returns it buffered.
    pub fn create(final_path: &Path) -> Result<(Self, BufWriter<File>)> {
        if final_path.is_dir() {
            return Err(Error::IsDirectory {
                path: final_path.to_path_buf(),
            });
        }
        let part_path = Self::part_path_for(final_path);
        let file = File::create(&part_path).map_err(|source| Error::Io {
            path: part_path.clone(),
            source,
        })?;
        Ok((
            Self {
                final_path: final_path.to_path_buf(),
                part_path,
            },
            BufWriter::with_capacity(1 << 20, file),
        ))
    }

    /// Where the file is being written.
    pub fn part_path(&self) -> &Path {
        &self.part_path
    }

    /// Where it will be when committed.
    pub fn final_path(&self) -> &Path {
        &self.final_path
    }

    /// Flushes and syncs `writer`'s file, then renames it to the final name.
    pub fn commit(self, writer: BufWriter<File>) -> Result<PathBuf> {
        let io_err = |path: &Path| {
            let path = path.to_path_buf();
            move |source| Error::Io { path, source }
        };
        let mut writer = writer;
        writer.flush().map_err(io_err(&self.part_path))?;
        let file = writer
            .into_inner()
            .map_err(|e| io_err(&self.part_path)(e.into_error()))?;
        file.sync_all().map_err(io_err(&self.part_path))?;
        drop(file);
        std::fs::rename(&self.part_path, &self.final_path).map_err(io_err(&self.final_path))?;
        Ok(self.final_path)
    }
}
