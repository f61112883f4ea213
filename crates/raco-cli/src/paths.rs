//! Output safety, in one place (docs/cli.md, "Output safety"): before a command reads or writes
//! anything, every path it will write is compared with every file it reads and with every other
//! path it writes. A collision is an error naming both options, so `--json` naming the
//! `--trajectories` file, `--checkpoint` equal to `--json` (which `eval` would then delete as a
//! finished journal) or `--runs X --json X` (only the last writer would survive) is refused
//! before any work, and nothing is written.
//!
//! Two paths are the same file when
//! - both exist and have the same device and inode (symbolic links followed, hard links caught),
//! - or, for a path that does not exist yet, the same canonical location: its nearest existing
//!   ancestor canonicalised (symbolic links resolved) with the rest appended, `.` and `..`
//!   resolved. A dangling symbolic link stands for the path it points to.
//!
//! Character devices (`/dev/null`, `/dev/stdout`, `/dev/full`) are exempt: they are written in
//! place, nothing is replaced, and `--json /dev/null --runs /dev/null` is a normal way to discard.

use std::os::unix::fs::{FileTypeExt as _, MetadataExt as _};
use std::path::{Component, Path, PathBuf};
use std::sync::OnceLock;

use anyhow::bail;

use lguvi_core::model::Split;
use lguvi_core::source::paths as layout;

/// What a path is compared by.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Identity {
    /// An existing file: device and inode.
    Inode(u64, u64),
    /// A path that does not exist yet: its canonical location.
    Location(PathBuf),
    /// A character device: never a collision.
    Device,
}

fn identity(p: &Path) -> Identity {
    identity_depth(p, 0)
}

fn identity_depth(p: &Path, depth: usize) -> Identity {
    if let Ok(m) = std::fs::metadata(p) {
        if m.file_type().is_char_device() {
            return Identity::Device;
        }
        return Identity::Inode(m.dev(), m.ino());
    }
    // A dangling symbolic link: a write creates its target.
    if depth < 40
        && let Ok(target) = std::fs::read_link(p)
    {
        let base = p.parent().unwrap_or(Path::new("."));
        return identity_depth(&base.join(target), depth + 1);
    }
    Identity::Location(location(p))
}

/// The canonical location of a path that need not exist.
fn location(p: &Path) -> PathBuf {
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(p)
    };
    // Resolve `.` and `..` lexically first, then canonicalise the longest existing prefix.
    let mut lexical = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                lexical.pop();
            }
            other => lexical.push(other),
        }
    }
    let mut rest = Vec::new();
    let mut head = lexical.as_path();
    loop {
        if let Ok(canon) = head.canonicalize() {
            let mut out = canon;
            for part in rest.iter().rev() {
                out.push(part);
            }
            return out;
        }
        match (head.file_name(), head.parent()) {
            (Some(name), Some(parent)) => {
                rest.push(name.to_os_string());
                head = parent;
            }
            _ => return lexical,
        }
    }
}

/// The files one run reads and writes, each with the option that names it.
#[derive(Default, Debug)]
pub struct Plan {
    inputs: Vec<(String, PathBuf)>,
    outputs: Vec<(String, PathBuf)>,
}

static CONFIG_FILE: OnceLock<PathBuf> = OnceLock::new();

/// `main` records `--config FILE`, an input of every command.
pub fn set_config_file(p: &Path) {
    let _ = CONFIG_FILE.set(p.to_path_buf());
}

impl Plan {
    pub fn new() -> Plan {
        let mut plan = Plan::default();
        if let Some(c) = CONFIG_FILE.get() {
            plan.inputs.push(("--config".into(), c.clone()));
        }
        plan
    }

    /// A file the run reads.
    pub fn input(&mut self, role: impl Into<String>, p: &Path) -> &mut Plan {
        self.inputs.push((role.into(), p.to_path_buf()));
        self
    }

    /// A file the run writes (a `--checkpoint` journal is one too: it is read and written).
    pub fn output(&mut self, role: impl Into<String>, p: &Path) -> &mut Plan {
        self.outputs.push((role.into(), p.to_path_buf()));
        self
    }

    pub fn output_opt(&mut self, role: &str, p: Option<&Path>) -> &mut Plan {
        if let Some(p) = p {
            self.output(role, p);
        }
        self
    }

    /// The files of a dataset folder (`--data DIR`) that the loader reads.
    pub fn dataset(&mut self, dir: Option<&Path>) -> &mut Plan {
        if let Some(dir) = dir {
            let mut rel: Vec<String> = vec![
                layout::OBJECTS.into(),
                layout::PROCESSED_DESCRIPTIONS.into(),
                layout::APPEARANCE.into(),
                layout::SYNTH_MANIFEST.into(),
            ];
            rel.extend(Split::ALL.into_iter().map(layout::split_file));
            for r in rel {
                let p = dir.join(&r);
                if p.exists() {
                    self.input(format!("--data file {r}"), &p);
                }
            }
        }
        self
    }

    /// The files of a bundle folder: its manifest and every file beside it (the models).
    pub fn bundle(&mut self, dir: Option<&Path>) -> &mut Plan {
        if let Some(dir) = dir
            && let Ok(entries) = std::fs::read_dir(dir)
        {
            let mut files: Vec<PathBuf> = entries
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .collect();
            files.sort();
            for p in files {
                let name = p
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                self.input(format!("--bundle file {name}"), &p);
            }
        }
        self
    }

    /// Refuses a run whose outputs collide with an input or with each other.
    pub fn check(&self) -> anyhow::Result<()> {
        let ids_out: Vec<Identity> = self.outputs.iter().map(|(_, p)| identity(p)).collect();
        for (i, (role, p)) in self.outputs.iter().enumerate() {
            if ids_out[i] == Identity::Device {
                continue;
            }
            for (j, (role2, p2)) in self.outputs.iter().enumerate().skip(i + 1) {
                if ids_out[i] == ids_out[j] {
                    bail!(
                        "{role} {} and {role2} {} are the same file: each output needs a path of its own",
                        p.display(),
                        p2.display()
                    );
                }
            }
            for (role2, p2) in &self.inputs {
                if ids_out[i] == identity(p2) {
                    bail!(
                        "{role} {} is the same file as the input {role2} {}: refusing to overwrite an input",
                        p.display(),
                        p2.display()
                    );
                }
            }
        }
        Ok(())
    }
}

/// The inputs of the runtime commands (`eval`, `features`, `reproduce`): the dataset, the
/// bundle (the default one when it is used), a `replay:FILE` backbone, `--sim-params`.
pub fn runtime_inputs(rt: &crate::args::RuntimeArgs) -> Plan {
    let mut plan = Plan::new();
    plan.dataset(rt.data.data.as_deref());
    if !rt.no_bundle {
        // The default bundle as `eval` resolves it; a bad $RACO_BUNDLE is reported by setup.
        let dir = rt.bundle.clone().or_else(|| {
            crate::setup::default_bundle_for(&rt.backbone)
                .ok()
                .flatten()
                .map(|(d, _)| d)
        });
        if let Some(dir) = dir {
            plan.bundle(Some(&dir));
        }
    }
    if let Some(f) = rt.backbone.strip_prefix("replay:") {
        plan.input("--backbone replay:", Path::new(f));
    }
    if let Some(d) = rt.backbone.strip_prefix("learned:") {
        plan.input("--backbone learned:", &Path::new(d).join("backbone.json"));
    }
    if let Some(f) = &rt.sim_params {
        plan.input("--sim-params", f);
    }
    plan
}

/// `eval`'s files: its inputs, and `--json`, `--runs`, `--record`, `--record-backbone`,
/// `--checkpoint` (never a result path: it is deleted when the run finishes).
pub fn check_eval(a: &crate::args::EvalArgs) -> anyhow::Result<()> {
    runtime_inputs(&a.rt)
        .output_opt("--json", a.json.as_deref())
        .output_opt("--runs", a.runs.as_deref())
        .output_opt("--record", a.record.as_deref())
        .output_opt("--record-backbone", a.record_backbone.as_deref())
        .output_opt("--checkpoint", a.checkpoint.as_deref())
        .check()
}

/// `features`' files: its inputs and the tables it writes into `--out`.
pub fn check_features(a: &crate::args::FeaturesArgs) -> anyhow::Result<()> {
    let mut plan = runtime_inputs(&a.rt);
    out_files(&mut plan, &a.out, FEATURE_FILES);
    plan.check()
}

/// What `raco_runtime::offline::write_tables` writes.
const FEATURE_FILES: &[&str] = &[
    "tables.json",
    "pre_gate.npy",
    "pre_ranker.npy",
    "boundary_gate.npy",
    "terminal.npy",
    "selector_tokens.npy",
    "selector_mask.npy",
    "selector_target.npy",
    "ne.npy",
    "s0.npy",
    "c0.npy",
    "teacher_class.npy",
    "y_boundary.npy",
    "ranker_group.npy",
    "ranker_class.npy",
    "terminal_group.npy",
    "terminal_outcome.npy",
];

/// `reproduce`'s files: its inputs (`rt`) and the reports it writes into `out`.
pub fn check_reproduce(rt: &crate::args::RuntimeArgs, out: &Path) -> anyhow::Result<()> {
    let mut plan = runtime_inputs(rt);
    out_files(
        &mut plan,
        out,
        &["report.md", "report.json", "report.html", "timing.json"],
    );
    plan.check()
}

/// Output files a command writes into an `--out` folder.
pub fn out_files(plan: &mut Plan, dir: &Path, names: &[&str]) {
    for n in names {
        plan.output(format!("--out file {n}"), &dir.join(n));
    }
}

/// `synth --out DIR`: a folder that holds anything is only written with `--force` (it may be
/// a dataset someone edited).
pub fn check_synth_out(out: &Path, force: bool) -> anyhow::Result<()> {
    if force {
        return Ok(());
    }
    if let Ok(mut entries) = std::fs::read_dir(out)
        && entries.next().is_some()
    {
        bail!(
            "synth --out: the folder is not empty (pass --force to overwrite the dataset files in it): {}",
            out.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn spellings_of_one_file_have_one_identity() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        std::fs::create_dir(d.join("sub")).unwrap();
        std::fs::write(d.join("a.json"), b"x").unwrap();
        std::fs::hard_link(d.join("a.json"), d.join("hard.json")).unwrap();
        std::os::unix::fs::symlink(d.join("a.json"), d.join("soft.json")).unwrap();
        std::os::unix::fs::symlink(d.join("sub"), d.join("subl")).unwrap();
        std::os::unix::fs::symlink(d.join("new.json"), d.join("dangling.json")).unwrap();
        let a = identity(&d.join("a.json"));
        assert_eq!(a, identity(&d.join("hard.json")));
        assert_eq!(a, identity(&d.join("soft.json")));
        assert_eq!(a, identity(&d.join("sub/../a.json")));
        let n = identity(&d.join("sub/new.json"));
        assert_eq!(n, identity(&d.join("subl/new.json")));
        assert_eq!(n, identity(&d.join("subl/./x/../new.json")));
        assert_eq!(
            identity(&d.join("new.json")),
            identity(&d.join("dangling.json"))
        );
        assert_ne!(a, n);
        assert_eq!(identity(Path::new("/dev/null")), Identity::Device);
    }
}
