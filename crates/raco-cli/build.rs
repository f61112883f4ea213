//! Records the git revision the binary is built from, for the provenance of every result file.
//!
//! `RACO_GIT_REVISION` is the commit (`git rev-parse HEAD`) or `unknown` when there is no git
//! (a source tarball, a crates.io build); `RACO_GIT_DIRTY` is `true` when tracked files had
//! uncommitted changes, `false` when clean, `unknown` without git. The script reruns when HEAD,
//! the branch's ref, packed-refs or the index change (a commit, a checkout, `git add`) and when a
//! source file of the binary changes (this crate's and the two library crates' `src/`); an edit
//! elsewhere (docs, Python) does not rerun it, so there the dirty flag is as of the last build.
//!
//! A git repository only counts when it tracks this crate's `build.rs`: a source tarball
//! unpacked inside some other repository (a `cargo install` from crates.io into a checked-out
//! home directory) must not take that repository's revision. `RACO_VERSION_TEXT` is what
//! `raco-cli --version` prints after the name: `0.1.0 (git 1cf3393e5a12)`, with `, uncommitted
//! changes` when dirty, or `0.1.0 (git revision unknown)` without git.

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    Some(String::from_utf8(out.stdout).ok()?.trim().to_string())
}

fn main() {
    let ours = git(&["ls-files", "--error-unmatch", "build.rs"]).is_some();
    let revision = git(&["rev-parse", "HEAD"]).filter(|r| ours && !r.is_empty());
    let dirty = match &revision {
        None => "unknown",
        // --no-optional-locks: `git status` would otherwise refresh the index's stat data and
        // write the index, which is watched below, so the next build (make test right after
        // make run, in a fresh clone) reran this script and recompiled the binary for nothing.
        Some(_) => match git(&[
            "--no-optional-locks",
            "status",
            "--porcelain",
            "--untracked-files=no",
        ]) {
            Some(s) if s.is_empty() => "false",
            Some(_) => "true",
            None => "unknown",
        },
    };
    println!(
        "cargo:rustc-env=RACO_GIT_REVISION={}",
        revision.as_deref().unwrap_or("unknown")
    );
    println!("cargo:rustc-env=RACO_GIT_DIRTY={dirty}");
    let version = std::env::var("CARGO_PKG_VERSION").unwrap_or_default();
    let text = match (&revision, dirty) {
        (Some(r), "true") => format!("{version} (git {}, uncommitted changes)", short(r)),
        (Some(r), _) => format!("{version} (git {})", short(r)),
        (None, _) => format!("{version} (git revision unknown)"),
    };
    println!("cargo:rustc-env=RACO_VERSION_TEXT={text}");
    println!("cargo:rerun-if-changed=build.rs");
    // Directories: cargo reruns when any file under them changes.
    for d in SOURCES {
        watch(Path::new(d));
    }
    println!("cargo:rustc-env=RACO_SOURCE_HASH={}", source_hash());
    // In a worktree `.git` is a file; ask git where HEAD and the refs live.
    let git_dir = git(&["rev-parse", "--absolute-git-dir"]).map(PathBuf::from);
    let common = git(&["rev-parse", "--git-common-dir"]).map(PathBuf::from);
    if let Some(d) = &git_dir {
        watch(&d.join("HEAD"));
        watch(&d.join("index"));
        let common = match &common {
            Some(c) if c.is_absolute() => c.clone(),
            Some(c) => std::env::current_dir()
                .map(|w| w.join(c))
                .unwrap_or_else(|_| d.clone()),
            None => d.clone(),
        };
        watch(&common.join("packed-refs"));
        if let Some(r) = git(&["symbolic-ref", "-q", "HEAD"]) {
            watch(&common.join(r));
        }
    }
}

/// The binary's sources: this crate's and the two library crates' code and embedded data.
const SOURCES: [&str; 6] = [
    "src",
    "../lguvi-core/src",
    "../lguvi-core/data",
    "../lguvi-core/schemas",
    "../raco-runtime/src",
    "../raco-runtime/data",
];

/// FNV-1a (64 bit) over the sources' relative paths and bytes, in sorted order: the reproduce
/// cache keys on it, so a code change recomputes the runs while a commit that touches only docs
/// keeps them (the git revision would invalidate the cache at every commit).
fn source_hash() -> String {
    fn files(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                files(&p, out);
            } else {
                out.push(p);
            }
        }
    }
    let mut all = Vec::new();
    for d in SOURCES {
        files(Path::new(d), &mut all);
    }
    all.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for p in &all {
        eat(p.to_string_lossy().as_bytes());
        eat(&[0]);
        eat(&std::fs::read(p).unwrap_or_default());
        eat(&[0]);
    }
    format!("{h:016x}")
}

/// The first 12 hex digits of a revision (what `git log --abbrev=12` shows).
fn short(revision: &str) -> &str {
    revision.get(..12).unwrap_or(revision)
}

fn watch(p: &Path) {
    if p.exists() {
        println!("cargo:rerun-if-changed={}", p.display());
    }
}
