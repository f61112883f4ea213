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
    /// Feeds the file's bytes to `h`, `Ok(false)` when it does not exist: what the loader does
    /// with a file it hashes but does not parse. A directory streams it in 1 MB pieces rather
    /// than holding it whole; the default reads it.
    fn hash_into(&self, rel_path: &str, h: &mut crate::hash::Sha256Hex) -> std::io::Result<bool> {
        Ok(self.read(rel_path)?.map(|b| h.update(&b)).is_some())
    }
    /// How to name a file in messages (a full path for directories).
    fn display(&self, rel_path: &str) -> String;
    /// How to name the dataset in result files.
    fn describe(&self) -> String;
}

/// The kinds of input files, each with a size cap (docs/bad-input.md, "Limits"). Inputs are read
/// only from regular files: a FIFO would block the run forever and `/dev/zero` would grow
/// memory without end, so both are refused by their type before they are opened, and a file
/// over its kind's cap is refused before it is read. `RACO_MAX_<KIND>_MB` raises (or lowers) a cap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    /// A file of the dataset folder (`objects.json`, a split file, the generator's files).
    DatasetFile,
    /// `score --trajectories` (JSONL, CityNav result JSON or MCAP).
    Trajectories,
    /// A result file `compare` reads, or a cached run of `reproduce`.
    ResultFile,
    /// `--config FILE`.
    Config,
    /// A bundle's `manifest.json`.
    BundleManifest,
    /// An ONNX model of a bundle (hashed streaming, never read whole by the tool).
    Model,
    /// `--backbone replay:FILE`.
    Replay,
    /// An `eval --checkpoint` journal.
    Checkpoint,
}

impl InputKind {
    pub const ALL: [InputKind; 8] = [
        InputKind::DatasetFile,
        InputKind::Trajectories,
        InputKind::ResultFile,
        InputKind::Config,
        InputKind::BundleManifest,
        InputKind::Model,
        InputKind::Replay,
        InputKind::Checkpoint,
    ];

    /// How messages name the kind.
    pub fn name(self) -> &'static str {
        match self {
            InputKind::DatasetFile => "dataset file",
            InputKind::Trajectories => "trajectory file",
            InputKind::ResultFile => "result file",
            InputKind::Config => "config file",
            InputKind::BundleManifest => "bundle manifest",
            InputKind::Model => "model file",
            InputKind::Replay => "backbone replay file",
            InputKind::Checkpoint => "checkpoint journal",
        }
    }

    /// The environment variable that overrides the cap (in MB, 10^6 bytes).
    pub fn env_var(self) -> &'static str {
        match self {
            InputKind::DatasetFile => "RACO_MAX_DATASET_FILE_MB",
            InputKind::Trajectories => "RACO_MAX_TRAJECTORIES_MB",
            InputKind::ResultFile => "RACO_MAX_RESULT_FILE_MB",
            InputKind::Config => "RACO_MAX_CONFIG_MB",
            InputKind::BundleManifest => "RACO_MAX_BUNDLE_MANIFEST_MB",
            InputKind::Model => "RACO_MAX_MODEL_MB",
            InputKind::Replay => "RACO_MAX_REPLAY_MB",
            InputKind::Checkpoint => "RACO_MAX_CHECKPOINT_MB",
        }
    }

    /// The default cap in MB: well above the real data (the largest CityNav split file is
    /// about 0.4 GB), well below what would exhaust memory.
    pub fn default_mb(self) -> u64 {
        match self {
            InputKind::DatasetFile | InputKind::Trajectories | InputKind::Replay => 4000,
            InputKind::ResultFile | InputKind::Checkpoint => 2000,
            InputKind::Config => 1,
            InputKind::BundleManifest => 16,
            InputKind::Model => 1000,
        }
    }

    /// The cap in bytes: the environment variable's value, or the default.
    pub fn limit_bytes(self) -> std::io::Result<u64> {
        match std::env::var(self.env_var()) {
            Ok(v) => v
                .trim()
                .parse::<u64>()
                .ok()
                .and_then(|mb| mb.checked_mul(1_000_000))
                .ok_or_else(|| {
                    std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        format!(
                            "{}={v:?} is not a whole number of megabytes",
                            self.env_var()
                        ),
                    )
                }),
            Err(_) => Ok(self.default_mb() * 1_000_000),
        }
    }
}

/// What a file that is not a regular file is, for messages.
fn file_type_name(t: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// Opens an input file of `kind`: refused, without opening it, when it is not a regular file
/// (symbolic links followed) or is over the kind's cap. Returns the file and its length.
pub fn open_input(path: &Path, kind: InputKind) -> std::io::Result<(std::fs::File, u64)> {
    let m = std::fs::metadata(path)?;
    if !m.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "{} must be a regular file, this is {}",
                kind.name(),
                file_type_name(m.file_type())
            ),
        ));
    }
    let limit = kind.limit_bytes()?;
    if m.len() > limit {
        return Err(too_large(kind, m.len(), limit));
    }
    Ok((std::fs::File::open(path)?, m.len()))
}

fn too_large(kind: InputKind, len: u64, limit: u64) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!(
            "{} of {len} bytes is over the {} MB limit (set {} to raise it)",
            kind.name(),
            limit / 1_000_000,
            kind.env_var()
        ),
    )
}

/// Reads an input file of `kind` whole, after the checks of [`open_input`]; a file that grows
/// past the cap while it is read is refused too.
pub fn read_input(path: &Path, kind: InputKind) -> std::io::Result<Vec<u8>> {
    use std::io::Read as _;
    let (f, len) = open_input(path, kind)?;
    let limit = kind.limit_bytes()?;
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    f.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(kind, bytes.len() as u64, limit));
    }
    Ok(bytes)
}

/// sha256 of an input file of `kind`, read in 1 MB pieces (a model is never held whole).
pub fn sha256_input(path: &Path, kind: InputKind) -> std::io::Result<String> {
    let mut h = crate::hash::Sha256Hex::new();
    hash_input_into(path, kind, &mut h)?;
    Ok(h.finish())
}

/// Feeds an input file of `kind` to `h` in 1 MB pieces, under the kind's size cap.
fn hash_input_into(
    path: &Path,
    kind: InputKind,
    h: &mut crate::hash::Sha256Hex,
) -> std::io::Result<()> {
    use std::io::Read as _;
    let (mut f, _) = open_input(path, kind)?;
    let limit = kind.limit_bytes()?;
    let mut buf = vec![0u8; 1 << 20];
    let mut total = 0u64;
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        total += n as u64;
        if total > limit {
            return Err(too_large(kind, total, limit));
        }
        h.update(&buf[..n]);
    }
    Ok(())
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
        match read_input(&self.root.join(rel_path), InputKind::DatasetFile) {
            Ok(b) => Ok(Some(b)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }

    fn hash_into(&self, rel_path: &str, h: &mut crate::hash::Sha256Hex) -> std::io::Result<bool> {
        let path = self.root.join(rel_path);
        match hash_input_into(&path, InputKind::DatasetFile, h) {
            Ok(()) => Ok(true),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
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

    fn hash_into(&self, rel_path: &str, h: &mut crate::hash::Sha256Hex) -> std::io::Result<bool> {
        Ok(self.files.get(rel_path).map(|b| h.update(b)).is_some())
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
///
/// A destination that exists and is not a regular file (`/dev/stdout`, a FIFO, `/dev/full`) is
/// written in place instead: renaming over it would replace the device with a plain file. A
/// symbolic link is followed, so the file it points to is replaced, not the link.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, bytes, |p| std::fs::File::create(p))
}

/// [`write_atomic`] of what `fill` writes, in as many pieces as it likes (a large output need
/// not be held whole); an error from `fill`, or a panic in it, leaves a regular file at `path`
/// as it was and no temporary, like a failed write (a device is written in place, as by
/// [`write_atomic`], so what was written before the error stays written there).
pub fn write_atomic_stream(
    path: &Path,
    fill: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    write_stream_with(path, fill, |p| std::fs::File::create(p))
}

/// A temporary file [`write_atomic_with`] can flush to disk before the rename.
pub trait DurableWrite: std::io::Write {
    fn sync(&mut self) -> std::io::Result<()>;
}

impl DurableWrite for std::fs::File {
    fn sync(&mut self) -> std::io::Result<()> {
        self.sync_all()
    }
}

/// [`write_atomic`] with the temporary file opened by `create` (tests pass a writer that fails
/// part-way, as a full disk does).
pub fn write_atomic_with<W: DurableWrite>(
    path: &Path,
    bytes: &[u8],
    create: impl FnOnce(&Path) -> std::io::Result<W>,
) -> std::io::Result<()> {
    write_stream_with(path, |f| f.write_all(bytes), create)
}

fn write_stream_with<W: DurableWrite>(
    path: &Path,
    fill: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
    create: impl FnOnce(&Path) -> std::io::Result<W>,
) -> std::io::Result<()> {
    use std::io::Write;
    let resolved;
    let path = match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => {
            resolved = std::fs::canonicalize(path)?;
            resolved.as_path()
        }
        _ => path,
    };
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::IsADirectory,
                "is a directory",
            ));
        }
        Ok(m) if !m.is_file() => {
            let mut f = std::fs::OpenOptions::new().write(true).open(path)?;
            fill(&mut f)?;
            return f.flush();
        }
        _ => {}
    }
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    // create_dir_all on a path through a plain file fails with a bare "File exists": name it.
    if let Some(file) = dir.ancestors().find(|a| a.is_file()) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotADirectory,
            format!("{} is a file, not a folder", file.display()),
        ));
    }
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    // Removes the temporary unless the rename succeeded, also when `fill` panics.
    let mut leftover = RemoveOnDrop(Some(&tmp));
    let result = (|| {
        let mut f = create(&tmp)?;
        fill(&mut f)?;
        f.sync()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if result.is_ok() {
        leftover.0 = None;
    }
    result
}

/// A temporary file to remove when this goes out of scope (`None`: nothing to remove).
struct RemoveOnDrop<'a>(Option<&'a Path>);

impl Drop for RemoveOnDrop<'_> {
    fn drop(&mut self) {
        if let Some(p) = self.0 {
            let _ = std::fs::remove_file(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// A file that takes `left` more bytes and then fails as a full disk does (ENOSPC).
    struct FailAfter {
        file: std::fs::File,
        left: usize,
    }

    impl Write for FailAfter {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.left == 0 {
                return Err(std::io::Error::from_raw_os_error(28));
            }
            let n = buf.len().min(self.left).min(7);
            self.left -= n;
            self.file.write(&buf[..n])
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.file.flush()
        }
    }

    impl DurableWrite for FailAfter {
        fn sync(&mut self) -> std::io::Result<()> {
            self.file.sync_all()
        }
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_full_disk_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out.json");
        std::fs::write(&dest, b"old contents").unwrap();
        for limit in [0, 1, 100, 4095] {
            let err = write_atomic_with(&dest, &[b'x'; 4096], |p| {
                Ok(FailAfter {
                    file: std::fs::File::create(p)?,
                    left: limit,
                })
            })
            .unwrap_err();
            assert_eq!(err.raw_os_error(), Some(28), "{err}");
            assert_eq!(std::fs::read(&dest).unwrap(), b"old contents");
            assert_eq!(
                names(dir.path()),
                ["out.json"],
                "temporary left after {limit} bytes"
            );
        }
        // Without a previous file the destination does not appear at all.
        let fresh = dir.path().join("new.json");
        assert!(
            write_atomic_with(&fresh, b"abcdefghijk", |p| Ok(FailAfter {
                file: std::fs::File::create(p)?,
                left: 3,
            }))
            .is_err()
        );
        assert!(!fresh.exists());
        assert_eq!(names(dir.path()), ["out.json"]);
        // A writer with room enough replaces the file.
        write_atomic_with(&dest, b"new", |p| {
            Ok(FailAfter {
                file: std::fs::File::create(p)?,
                left: 3,
            })
        })
        .unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"new");
    }

    #[test]
    fn a_stream_is_written_in_order_and_a_failure_midway_leaves_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out.jsonl");
        write_atomic_stream(&dest, |w| {
            for part in [&b"ab\n"[..], b"", b"cde\n"] {
                w.write_all(part)?;
            }
            Ok(())
        })
        .unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"ab\ncde\n");
        // The disk fills in the second piece: the first file stays, no temporary is left.
        let two = |w: &mut dyn std::io::Write| {
            w.write_all(b"xyz")?;
            w.write_all(b"uvw")
        };
        let err = write_stream_with(&dest, two, |p| {
            Ok(FailAfter {
                file: std::fs::File::create(p)?,
                left: 4,
            })
        })
        .unwrap_err();
        assert_eq!(err.raw_os_error(), Some(28), "{err}");
        assert_eq!(std::fs::read(&dest).unwrap(), b"ab\ncde\n");
        // `fill`'s own error is a failed write too.
        let err = write_atomic_stream(&dest, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("no more records"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "no more records");
        assert_eq!(std::fs::read(&dest).unwrap(), b"ab\ncde\n");
        assert_eq!(names(dir.path()), ["out.jsonl"]);
        // A panic in `fill` too.
        let panicked = std::panic::catch_unwind(|| {
            write_atomic_stream(&dest, |w| {
                w.write_all(b"half")?;
                panic!("a bug while writing")
            })
        });
        assert!(panicked.is_err());
        assert_eq!(std::fs::read(&dest).unwrap(), b"ab\ncde\n");
        assert_eq!(names(dir.path()), ["out.jsonl"]);
    }

    #[test]
    fn a_failing_create_or_rename_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let err = write_atomic_with(
            &dir.path().join("a"),
            b"x",
            |_| -> std::io::Result<std::fs::File> { Err(std::io::Error::from_raw_os_error(28)) },
        )
        .unwrap_err();
        assert_eq!(err.raw_os_error(), Some(28));
        assert!(names(dir.path()).is_empty());
        // The destination is a directory: refused, nothing written inside or beside it.
        std::fs::create_dir(dir.path().join("d")).unwrap();
        assert!(write_atomic(&dir.path().join("d"), b"x").is_err());
        assert_eq!(names(dir.path()), ["d"]);
        assert!(names(&dir.path().join("d")).is_empty());
    }

    #[cfg(unix)]
    #[test]
    fn a_symlink_is_followed_and_a_device_is_written_in_place() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("target.json");
        std::fs::write(&target, b"old").unwrap();
        let link = dir.path().join("link.json");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        // /dev/null takes the bytes and stays a device.
        write_atomic(Path::new("/dev/null"), b"discarded").unwrap();
        assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
        // /dev/full fails as a full disk and stays a device.
        if std::fs::metadata("/dev/full").is_ok_and(|m| !m.is_file()) {
            let err = write_atomic(Path::new("/dev/full"), b"x").unwrap_err();
            assert_eq!(err.raw_os_error(), Some(28), "{err}");
            assert!(!std::fs::metadata("/dev/full").unwrap().is_file());
        }
    }
}
