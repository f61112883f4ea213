//! `raco-cli calibrate-sim`: sets the simulated backbone's fitted parameters from Train Seen
//! and the paper's published figures, and writes the parameter file.
//!
//! It reads only Train Seen: every other split is dropped from the dataset before the
//! simulator is built (the simulator then cannot fly them), and it never loads a bundle or
//! runs a RACO variant: only the backbone's own (`base`) flights are flown and scored. The
//! parameters it sets are those whose `fit` the file states; every other value is copied.
//!
//! Targets (`../shared/notes/PUBLISHED-FIGURES.md`, the paper's line numbers):
//! - Train Seen SR of the backbone = 42.3 % (the keep share of the pre-stage labels, l. 546–547)
//!   → `p_close_stop[seen]`;
//! - unseen maps: `p_close_stop[unseen]` = seen × mean(HETT SR Val Unseen, Test Unseen) / HETT
//!   SR Val Seen (Table 2: (18.06 + 25.73) / 2 / 29.92).
//!
//! The value is found by bisection (SR is monotone in it for fixed noise streams) and rounded
//! to 4 decimals. The file also records, as a check, the share of Train Seen stops 20–35 m from
//! the target against the paper's terminal-eligible share (33.5 %, l. 688, measured there from
//! the runtime anchor): no free parameter is fitted to it, as it was out of reach (docs/raco.md).

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use lguvi_core::metrics::{Association, Profile};
use lguvi_core::model::Split;
use lguvi_core::score::ScoreOptions;
use lguvi_core::stats::Bootstrap;
use raco_runtime::backbone::Backbone;
use raco_runtime::session::{RunRequest, Session, SessionOptions};
use raco_runtime::variant::Variant;
use raco_runtime::view::load_appearance;
use raco_runtime::world::{SimParamFile, SimParams, SimulatedBackbone, load_world_files};

use crate::args::DataArgs;

/// HETT SR in % (paper Table 2): Val Seen, Val Unseen, Test Unseen.
pub const HETT_SR_PCT: [f64; 3] = [29.92, 18.06, 25.73];
/// The paper's Train Seen keep share (l. 546–547): 9,255 of 21,860.
pub const TRAIN_SEEN_SR: f64 = 0.423;
/// The paper's terminal-eligible share (l. 688): 7,326 of 21,878.
pub const TRAIN_SEEN_STOP_20_35: f64 = 0.335;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    #[command(flatten)]
    pub data: DataArgs,
    /// Seed of the simulated backbone's noise during the fit.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub sim_seed: u64,
    /// The simulated backbone's parameter file to start from (its sources and free values are
    /// kept). Default: the compiled-in crates/raco-runtime/data/sim_hett_camera.toml.
    #[arg(long, value_name = "FILE")]
    pub sim_params: Option<PathBuf>,
    /// Where to write the calibrated file.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Train Seen SR and the share of stops 20–35 m from the target, of the backbone's flights.
struct Stats {
    sr: f64,
    stop_20_35: f64,
}

struct Fit<'a> {
    session: &'a Session,
    ds: &'a lguvi_core::model::Dataset,
    scenes: lguvi_core::lguvi::PreparedScenes,
    world: Option<(raco_runtime::world::AttributeTable, u64)>,
    seed: u64,
    /// Stage 2's perception, as the template file says (calibrate-sim sets values, not it).
    view: raco_runtime::world::Stage2View,
    runs: usize,
}

impl Fit<'_> {
    fn stats(&mut self, p: &SimParams) -> anyhow::Result<Stats> {
        self.runs += 1;
        let sim = SimulatedBackbone::new(self.ds, self.world.clone(), self.seed)
            .with_params(*p, "calibration candidate".into())
            .with_view(self.view);
        let req = RunRequest {
            backbone: Some(&sim as &dyn Backbone),
            ..RunRequest::result(Variant::Base)
        };
        let runs = self
            .session
            .run_split(self.ds, Split::TrainSeen, &req, &|| {})?;
        let opts = ScoreOptions {
            profile: Profile::Hett2d,
            build: lguvi_core::lguvi::BuildConfig::default(),
            bootstrap: Bootstrap {
                samples: 1,
                seed: 0,
            },
            allow_missing: false,
            association: Association::Claim,
        };
        let file = self.session.score(
            self.ds,
            &self.scenes,
            Split::TrainSeen,
            &runs,
            "raco-base",
            &opts,
        )?;
        let n = file.episodes.len().max(1) as f64;
        let ne = |e: &lguvi_core::metrics::EpisodeMetrics| e.ne_m;
        Ok(Stats {
            sr: file.episodes.iter().filter(|e| e.sr).count() as f64 / n,
            stop_20_35: file
                .episodes
                .iter()
                .filter(|e| (20.0..=35.0).contains(&ne(e)))
                .count() as f64
                / n,
        })
    }

    /// The smallest value in [0, 1] (to 2⁻¹²) whose statistic reaches `target`.
    fn bisect(
        &mut self,
        p: &mut SimParams,
        name: &str,
        set: fn(&mut SimParams, f64),
        stat: fn(&Stats) -> f64,
        target: f64,
    ) -> anyhow::Result<()> {
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..12 {
            let mid = 0.5 * (lo + hi);
            set(p, mid);
            if stat(&self.stats(p)?) < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        if lo > 0.999 {
            set(p, 1.0);
            let best = stat(&self.stats(p)?);
            anyhow::bail!(
                "{name}: the target {:.1} % is out of reach: at {name} = 1 the statistic is {:.1} % (the file's other parameters rule it out)",
                100.0 * target,
                100.0 * best
            );
        }
        set(p, round4(0.5 * (lo + hi)));
        Ok(())
    }
}

fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// The unseen-to-seen ratio of HETT's published SR.
pub fn unseen_ratio() -> f64 {
    0.5 * (HETT_SR_PCT[1] + HETT_SR_PCT[2]) / HETT_SR_PCT[0]
}

fn set_close(p: &mut SimParams, x: f64) {
    p.p_close_stop = [x, round4(x * unseen_ratio())];
}

pub fn calibrate(a: &CalibrateArgs) -> anyhow::Result<()> {
    let mut plan = crate::paths::Plan::new();
    plan.dataset(a.data.data.as_deref()).output("--out", &a.out);
    if let Some(f) = &a.sim_params {
        plan.input("--sim-params", f);
    }
    plan.check()?;
    let (template_text, template_name) = match &a.sim_params {
        Some(f) => (
            std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?,
            f.display().to_string(),
        ),
        None => (
            raco_runtime::world::params::DEFAULT_FILE_TEXT.to_string(),
            raco_runtime::world::params::DEFAULT_FILE_NAME.to_string(),
        ),
    };
    let mut file = SimParamFile::parse(&template_text, &template_name)?;
    let (mut ds, src) = crate::data::open_with_source(&a.data, None)?;
    // Train Seen only, before anything is built from the dataset.
    ds.splits.retain(|s, _| *s == Split::TrainSeen);
    let episodes = ds
        .splits
        .get(&Split::TrainSeen)
        .map_or(0, |e| e.episodes.len());
    anyhow::ensure!(
        episodes > 0,
        "the dataset has no train_seen episodes to calibrate on"
    );
    let src: &dyn lguvi_core::source::FileSource = src.as_ref();
    let appearance = load_appearance(src).map_err(anyhow::Error::msg)?;
    let world = load_world_files(src)?;
    let session = Session::open(
        &ds,
        appearance.as_ref(),
        || Ok(world.clone()),
        SessionOptions {
            backbone: raco_runtime::session::BackboneSpec::Simulated {
                seed: a.sim_seed,
                params: None,
            },
            perturb: "none".into(),
            perturb_seed: 0,
            bundle: None,
            require_all_models: false,
            allow_backbone_mismatch: false,
            chunk: raco_runtime::eval::DEFAULT_CHUNK,
        },
    )?;
    let mut fit = Fit {
        session: &session,
        ds: &ds,
        scenes: lguvi_core::lguvi::PreparedScenes::new(&ds),
        world,
        seed: a.sim_seed,
        view: file.view(),
        runs: 0,
    };
    let mut p = file.params.values();
    fit.bisect(&mut p, "p_close_stop", set_close, |s| s.sr, TRAIN_SEEN_SR)?;
    let reached = fit.stats(&p)?;
    file.params.set_values(&p);
    file.calibration = Some(raco_runtime::world::params::Calibration {
        // The file it started from, always named (the compiled-in one by its repository path),
        // so that a record stays true when the default changes.
        command: format!(
            "raco-cli calibrate-sim --embedded-seed {} --embedded-scale {} --sim-seed {} --sim-params {}",
            a.data.embedded_seed, a.data.embedded_scale, a.sim_seed, template_name
        ),
        data: format!("{} train_seen", ds.source),
        episodes,
        seed: a.sim_seed,
        targets: BTreeMap::from([
            (
                "train_seen_sr".to_string(),
                [TRAIN_SEEN_SR, round4(reached.sr)],
            ),
            (
                "train_seen_stop_20_35m".to_string(),
                [TRAIN_SEEN_STOP_20_35, round4(reached.stop_20_35)],
            ),
        ]),
    });
    let text = file.to_toml();
    lguvi_core::source::write_atomic(&a.out, text.as_bytes())
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    outln!(
        "calibrated on {episodes} train_seen episodes in {} runs: p_close_stop {:?} (p_near_miss {:?}, not fitted); Train Seen SR {:.1} % (target {:.1} %), stops 20-35 m {:.1} % (paper {:.1} %, not fitted); wrote {} (sha256 {})",
        fit.runs,
        p.p_close_stop,
        p.p_near_miss,
        100.0 * reached.sr,
        100.0 * TRAIN_SEEN_SR,
        100.0 * reached.stop_20_35,
        100.0 * TRAIN_SEEN_STOP_20_35,
        a.out.display(),
        SimParamFile::sha256(&text)
    )?;
    Ok(())
}
