//! `raco-cli doctor`: can `raco-cli eval` run here? One line per check on stdout
//! (`ok` or `FAIL`, the check, where the thing was found or why not), exit 0 when every check
//! passed, 1 otherwise (with one `error:` line naming the failed checks).
//!
//! The checks are the ones `eval` itself makes, in its order and with its resolution rules:
//! the dataset (`--data DIR` or the embedded generator), ONNX Runtime (`ORT_DYLIB_PATH`, else
//! the onnxruntime wheel of `$PYTHON`, default `python3`), the model bundle (`--bundle DIR`,
//! else `models/embedded` in the current directory) opened with every model, and the worker
//! threads.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;

use raco_runtime::eval::{Perturbation, runtime_scenes};
use raco_runtime::runner::LoadedModels;
use raco_runtime::view::{load_appearance, scene_views};

use crate::args::DataArgs;
use crate::setup::{BUNDLE_ENV, default_bundle};

#[derive(Args, Debug)]
pub struct DoctorArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Model bundle folder to check (default: as `eval` resolves it: $RACO_BUNDLE, else the
    /// committed models/embedded of the repository this binary was built from).
    #[arg(long, value_name = "DIR")]
    bundle: Option<PathBuf>,
}

struct Check {
    name: &'static str,
    result: Result<String, String>,
}

impl Check {
    fn line(&self) -> String {
        match &self.result {
            Ok(found) => format!("ok    {:<12} {found}", self.name),
            Err(why) => format!("FAIL  {:<12} {why}", self.name),
        }
    }
}

fn binary() -> Check {
    let at = std::env::current_exe()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|e| format!("(path unknown: {e})"));
    Check {
        name: "raco-cli",
        result: Ok(format!("{} at {at}", env!("RACO_VERSION_TEXT"))),
    }
}

fn onnxruntime() -> Check {
    let via = match std::env::var("ORT_DYLIB_PATH") {
        Ok(v) if !v.is_empty() => "ORT_DYLIB_PATH".to_string(),
        _ => {
            let python = std::env::var("PYTHON")
                .ok()
                .filter(|p| !p.is_empty())
                .unwrap_or_else(|| "python3".into());
            format!("the onnxruntime wheel of {python}")
        }
    };
    Check {
        name: "onnxruntime",
        result: raco_runtime::onnx::init()
            .map(|p| format!("{} (via {via}), loaded", p.display()))
            .map_err(|e| format!("{e}")),
    }
}

fn threads() -> Check {
    let n = rayon::current_num_threads();
    let why = match std::env::var("RAYON_NUM_THREADS") {
        Ok(v) if !v.is_empty() => format!("RAYON_NUM_THREADS={v} or --threads"),
        _ => "--threads, else one per core".to_string(),
    };
    Check {
        name: "threads",
        result: Ok(format!("{n} worker threads ({why})")),
    }
}

pub fn doctor(a: &DoctorArgs) -> anyhow::Result<()> {
    let mut checks = vec![binary()];
    // The dataset first: the bundle's image features are checked against its width.
    let (dataset, image_dim) = match crate::data::open_with_source(&a.data, None) {
        Ok((ds, src)) => {
            let episodes: usize = ds.splits.values().map(|s| s.episodes.len()).sum();
            let splits: Vec<String> = ds.splits.keys().map(|s| s.to_string()).collect();
            let from = match &a.data.data {
                Some(d) => format!("--data {}", d.display()),
                None => "in memory, no --data".to_string(),
            };
            let dim = load_appearance(src.as_ref()).map(|app| {
                let world = scene_views(&ds, app.as_ref());
                let maps = runtime_scenes(&world, &Perturbation::default());
                maps.values().map(|m| m.image_dim).max().unwrap_or(0)
            });
            match dim {
                Ok(dim) => (
                    Ok(format!(
                        "{}: {episodes} episodes in {} ({from})",
                        ds.source,
                        splits.join(", ")
                    )),
                    Some(dim),
                ),
                Err(e) => (Err(e.to_string()), None),
            }
        }
        Err(e) => (Err(format!("{e:#}")), None),
    };
    checks.push(Check {
        name: "dataset",
        result: dataset,
    });
    let ort = onnxruntime();
    let ort_ok = ort.result.is_ok();
    checks.push(ort);
    let bundle = match &a.bundle {
        Some(d) => Ok(d.clone()),
        None => match default_bundle() {
            Ok(Some((d, _))) => Ok(d),
            Ok(None) => Err(format!(
                "none found: no --bundle, {BUNDLE_ENV} unset, and no models/embedded in the \
                 repository this binary was built from (pass --bundle DIR or set {BUNDLE_ENV}; \
                 without a bundle eval runs only the model-free variants, named explicitly)"
            )),
            Err(e) => Err(e.to_string()),
        },
    };
    let bundle = bundle.and_then(|d| match (image_dim, ort_ok) {
        (_, false) => Err(format!(
            "{} not opened: ONNX Runtime is not usable",
            d.display()
        )),
        (None, _) => Err(format!(
            "{} not opened: the dataset is not usable",
            d.display()
        )),
        (Some(dim), true) => LoadedModels::open(&d, dim, true)
            .map(|m| {
                format!(
                    "{} ({} models, manifest sha256 {})",
                    d.display(),
                    m.present().len(),
                    m.bundle.manifest_sha256().get(..12).unwrap_or("")
                )
            })
            .map_err(|e| e.to_string()),
    });
    checks.push(Check {
        name: "bundle",
        result: bundle,
    });
    checks.push(threads());
    for c in &checks {
        outln!("{}", c.line())?;
    }
    let failed: Vec<&str> = checks
        .iter()
        .filter(|c| c.result.is_err())
        .map(|c| c.name)
        .collect();
    if !failed.is_empty() {
        bail!(
            "{} of {} checks failed: {}",
            failed.len(),
            checks.len(),
            failed.join(", ")
        );
    }
    Ok(())
}
