//! Where dataset files come from: a directory on disk (real CityNav/CityRefer data, or a
//! dataset `raco-cli synth` wrote) or the in-memory files of the embedded generator. Both go
//! through the same loader, so the embedded dataset exercises exactly the real-data path.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A read-only set of dataset files addressed by their path relative to the dataset root,
/// e.g. `cityrefer/objects.json`.
pub trait FileSource: Sync {
    /// `Ok(None)` when the file does not exist.
    fn read(&self, rel_path: &str) -> std::io::Result<Option<Vec<u8>>>;
    /// How to name a file in messages (a full path for directories).
    fn display(&self, rel_path: &str) -> String;
    /// How to name the dataset in result files.
    fn describe(&self) -> String;
}

/// Files under a directory.
#[derive(Debug, Clone)]
pub struct DirSource {
    pub root: PathBuf,
}

impl DirSource {
    pub fn new(root: impl AsRef<Path>) -> DirSource {
        DirSource {
            root: root.as_ref().to_path_buf(),
        }
    }
}

impl FileSource for DirSource {
    fn read(&self, rel_path: &str) -> std::io::Result<Option<Vec<u8>>> {
        match std::fs::read(self.root.join(rel_path)) {
            Ok(b) => Ok(Some(b)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }

    fn display(&self, rel_path: &str) -> String {
        self.root.join(rel_path).display().to_string()
    }

    fn describe(&self) -> String {
        self.root.display().to_string()
    }
}

/// Files held in memory (the embedded generator's output).
#[derive(Debug, Clone, Default)]
pub struct MemSource {
    pub files: BTreeMap<String, Vec<u8>>,
    pub label: String,
}

impl FileSource for MemSource {
    fn read(&self, rel_path: &str) -> std::io::Result<Option<Vec<u8>>> {
        Ok(self.files.get(rel_path).cloned())
    }

    fn display(&self, rel_path: &str) -> String {
        format!("{}:{rel_path}", self.label)
    }

    fn describe(&self) -> String {
        self.label.clone()
    }
}

/// Relative paths of the real layout (SPEC §2.1).
pub mod paths {
    use crate::model::Split;

    pub const OBJECTS: &str = "cityrefer/objects.json";
    pub const PROCESSED_DESCRIPTIONS: &str = "cityrefer/processed_descriptions.json";
    /// Written by the embedded generator only: per-object attributes and appearance vectors.
    pub const APPEARANCE: &str = "lguvi_synth/object_appearance.json";
    /// Written by the embedded generator only: seed, scale, generator version, counts.
    pub const SYNTH_MANIFEST: &str = "lguvi_synth/manifest.json";

    pub fn split_file(split: Split) -> String {
        format!("citynav/{}", split.file_name())
    }
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename, so a failed
/// or interrupted write never leaves a half-written file at `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
