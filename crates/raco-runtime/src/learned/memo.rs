//! What a [`super::LearnedBackbone`] instance has computed, by input. Its outputs are functions of
//! their inputs (the episode, the map it sees and, in Stage 2, the state), whatever else shares
//! a call (the module doc of `learned`), so a second flight over the same inputs reads them here
//! instead of running the models again: eval's variant pass, after its base pass, asks Stage 1
//! the same coarse goals, and Stage 2 the same actions wherever nothing was corrected before it.
//! What is flown is the same bytes either way (`a_memo_gives_the_bytes_of_a_fresh_backbone` in
//! tests/runtime.rs).
//!
//! The episode is compared by every field (its key, map name, instruction and start pose, bit
//! for bit) and a Stage-2 state by its bits; a hash only finds the episode's slot. The map is
//! named by its address, object count and name, not by its contents, as the simulated
//! backbone's plan memo names it: like the backbone's perception cache, an instance assumes one
//! true scene per map for its whole life. A caller that changes a [`SceneView`] in place, or
//! flies the same instance over another world (whose maps could come at the same addresses),
//! must open a new instance, or turn the memo off ([`super::LearnedBackbone::without_memo`]).

use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError};

use crate::backbone::{CoarseOutput, Stage2Action};
use crate::view::{RuntimeEpisode, SceneView};

/// How many (episode, map) slots the memo holds before it starts again: test_unseen at
/// `--scale 10` (52,810 episodes) fits.
const EPISODE_CAP: usize = 1 << 17;
/// How many Stage-2 actions it holds before it starts again: 88 bytes each, 88 MiB at the cap,
/// beside the vectors' spare room and each slot's copy of its episode and Stage-1 output.
const STEP_CAP: usize = 1 << 20;

/// A Stage-2 state's bits, every field of it (`Stage2State::bits` in `learned`).
pub(super) type StateBits = [u64; 8];

/// A map as the memo names it: its address and object count.
fn scene_ids(scene: &SceneView) -> [usize; 2] {
    [std::ptr::from_ref(scene) as usize, scene.objects.len()]
}

/// One episode over one map: what Stage 1 gave and each Stage-2 state's action.
struct Slot {
    scene: [usize; 2],
    map: String,
    ep: RuntimeEpisode,
    coarse: Option<CoarseOutput>,
    stage2: Vec<(StateBits, Stage2Action)>,
}

fn same_episode(a: &RuntimeEpisode, b: &RuntimeEpisode) -> bool {
    let pose = |e: &RuntimeEpisode| {
        let p = e.start_pose;
        [p.xyz[0], p.xyz[1], p.xyz[2], p.yaw_rad, p.pitch_rad].map(f64::to_bits)
    };
    a.key() == b.key()
        && a.map_name == b.map_name
        && a.instruction == b.instruction
        && pose(a) == pose(b)
}

impl Slot {
    fn matches(&self, ep: &RuntimeEpisode, scene: &SceneView) -> bool {
        self.scene == scene_ids(scene) && self.map == scene.map_name && same_episode(&self.ep, ep)
    }
}

#[derive(Default)]
struct Table {
    /// Slots by a hash of what names them; equal hashes share the list.
    slots: HashMap<u64, Vec<Slot>>,
    episodes: usize,
    steps: usize,
}

fn slot_hash(ep: &RuntimeEpisode, scene: &SceneView) -> u64 {
    // Fixed keys: only finds a slot (compared field by field), never reaches an output.
    let mut h = std::collections::hash_map::DefaultHasher::new();
    scene_ids(scene).hash(&mut h);
    scene.map_name.hash(&mut h);
    ep.key().hash(&mut h);
    ep.instruction.hash(&mut h);
    h.finish()
}

impl Table {
    fn find(&self, ep: &RuntimeEpisode, scene: &SceneView) -> Option<&Slot> {
        self.slots
            .get(&slot_hash(ep, scene))?
            .iter()
            .find(|s| s.matches(ep, scene))
    }

    /// The episode's slot, made when it has none, for an insert; the table is emptied first when
    /// it is full.
    fn slot(&mut self, ep: &RuntimeEpisode, scene: &SceneView) -> &mut Slot {
        if self.episodes >= EPISODE_CAP || self.steps >= STEP_CAP {
            self.slots.clear();
            self.episodes = 0;
            self.steps = 0;
        }
        let h = slot_hash(ep, scene);
        let found = self
            .slots
            .get(&h)
            .and_then(|v| v.iter().position(|s| s.matches(ep, scene)));
        let list = self.slots.entry(h).or_default();
        let i = match found {
            Some(i) => i,
            None => {
                list.push(Slot {
                    scene: scene_ids(scene),
                    map: scene.map_name.clone(),
                    ep: ep.clone(),
                    coarse: None,
                    stage2: Vec::new(),
                });
                self.episodes += 1;
                list.len() - 1
            }
        };
        &mut list[i]
    }
}

/// The memo of one instance, shared by every thread (an output is the same whichever thread
/// computed it).
#[derive(Default)]
pub(super) struct Memo {
    table: Mutex<Table>,
    /// Off: every call runs the models (the tests that compare batches need it).
    off: bool,
    stage1_hits: AtomicUsize,
    stage2_hits: AtomicUsize,
}

/// What a memo holds and how often it answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MemoStats {
    /// Episodes (each with its Stage-1 output, if it has one, and its Stage-2 actions).
    pub episodes: usize,
    /// Stage-2 actions.
    pub stage2_actions: usize,
    /// Stage-1 outputs answered from the memo since the instance was made.
    pub stage1_hits: usize,
    /// Stage-2 actions answered from the memo since the instance was made.
    pub stage2_hits: usize,
}

impl Memo {
    pub(super) fn off() -> Memo {
        Memo {
            off: true,
            ..Memo::default()
        }
    }

    fn table(&self) -> std::sync::MutexGuard<'_, Table> {
        // A poisoned lock only means another thread panicked between two complete entries.
        self.table.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Stage 1's outputs already computed for these inputs (`None` where not).
    pub(super) fn coarse(
        &self,
        items: &[(&RuntimeEpisode, &SceneView)],
    ) -> Vec<Option<CoarseOutput>> {
        if self.off {
            return vec![None; items.len()];
        }
        let t = self.table();
        let known: Vec<_> = items
            .iter()
            .map(|(ep, scene)| t.find(ep, scene).and_then(|s| s.coarse.clone()))
            .collect();
        let hits = known.iter().filter(|k| k.is_some()).count();
        self.stage1_hits.fetch_add(hits, Ordering::Relaxed);
        known
    }

    /// Keeps Stage 1's outputs of these inputs (errors are not kept).
    pub(super) fn keep_coarse<E>(
        &self,
        items: &[(&RuntimeEpisode, &SceneView)],
        outs: &[Result<CoarseOutput, E>],
    ) {
        if self.off {
            return;
        }
        let mut t = self.table();
        for ((ep, scene), out) in items.iter().zip(outs) {
            if let Ok(out) = out {
                t.slot(ep, scene).coarse = Some(out.clone());
            }
        }
    }

    /// Stage 2's actions already computed for these states (`None` where not).
    pub(super) fn stage2<'a>(
        &self,
        items: impl ExactSizeIterator<Item = (&'a RuntimeEpisode, &'a SceneView, StateBits)>,
    ) -> Vec<Option<Stage2Action>> {
        if self.off {
            return vec![None; items.len()];
        }
        let t = self.table();
        let known: Vec<_> = items
            .map(|(ep, scene, bits)| {
                let slot = t.find(ep, scene)?;
                slot.stage2
                    .iter()
                    .find(|(b, _)| *b == bits)
                    .map(|(_, a)| *a)
            })
            .collect();
        let hits = known.iter().filter(|k| k.is_some()).count();
        self.stage2_hits.fetch_add(hits, Ordering::Relaxed);
        known
    }

    /// Keeps Stage 2's actions at these states (errors are not kept).
    pub(super) fn keep_stage2<'a, E>(
        &self,
        items: impl Iterator<Item = (&'a RuntimeEpisode, &'a SceneView, StateBits)>,
        outs: &[Result<Stage2Action, E>],
    ) {
        if self.off {
            return;
        }
        let mut t = self.table();
        for ((ep, scene, bits), out) in items.zip(outs) {
            if let Ok(a) = out {
                let slot = t.slot(ep, scene);
                if slot.stage2.iter().all(|(b, _)| *b != bits) {
                    slot.stage2.push((bits, *a));
                    t.steps += 1;
                }
            }
        }
    }

    pub(super) fn stats(&self) -> MemoStats {
        let t = self.table();
        MemoStats {
            episodes: t.episodes,
            stage2_actions: t.steps,
            stage1_hits: self.stage1_hits.load(Ordering::Relaxed),
            stage2_hits: self.stage2_hits.load(Ordering::Relaxed),
        }
    }
}
