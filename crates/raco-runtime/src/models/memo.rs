//! What a bundle's models answered, kept by their input, for a session that flies the same
//! inputs more than once ([`crate::session::Session::keep_model_outputs`]): `reproduce` flies up
//! to eight variants of a split with models, and `seeds` the variant and each `--also` variant
//! with models. Every variant with the type filter (all but `full-no-type-filter`, whose anchor
//! sets differ) asks the pre-stage the same rows, since the backbone's coarse goal and the
//! anchors do not depend on the variant, and asks the boundary gate, the selector, the terminal
//! scorer and the verifier the same rows wherever no correction before them moved the flight.
//!
//! A kept output is the one the model would give again, because each output is a function of
//! its input alone: the selector shares a call only where each episode gets the bytes of a call
//! of its own ([`super::SELECTOR_BATCH_MULTIPLE`]), and a classifier scores each row on its own.
//! The latter holds for tree ensembles, the classifiers `raco_training` writes (the committed
//! bundles' chunk-size test checks it), and the runtime's batching of a chunk's rows into one
//! call already assumes it; a classifier whose rows depend on each other would break both. With
//! that, a run reads the same bytes as with a fresh session
//! (`kept_model_outputs_give_the_bytes_of_a_fresh_session` in tests/runtime.rs).
//!
//! The key is the SHA-256 of the model's name, the input's shape and every input value's bits
//! (one episode's rows, or one episode's tokens), so two inputs share an output only if they
//! are the same bits or their digests collide. The inputs themselves are not kept: an
//! episode's selector tokens are about 19 KB at k = 32. The memo belongs to one loaded bundle
//! (`LoadedModels`), so it never answers for another bundle's model of the same name.

use std::collections::HashMap;
use std::sync::{Mutex, PoisonError};

use lguvi_core::hash::Sha256Hex;

/// How many outputs the memo holds before it starts again. Each costs its values plus about
/// 100 bytes of key, box and table (a cold scale-1 `reproduce` kept 154,811 outputs, mostly of
/// 1 or 32 values, for about 25 MiB more peak RSS), so some 170 MiB at the cap.
const OUTPUT_CAP: usize = 1 << 20;
/// How many output values it holds before it starts again (64 MiB of `f32`): a selector output
/// has one value per anchor, a classifier's one per row.
const VALUE_CAP: usize = 1 << 24;

/// The digest that names one input.
pub type InputKey = [u8; 32];

/// What the memo did, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OutputMemoStats {
    /// Inputs looked up and found.
    pub hits: usize,
    /// Inputs looked up and not found (then asked of the model).
    pub misses: usize,
    /// Outputs held now.
    pub held: usize,
}

#[derive(Default)]
struct Kept {
    outputs: HashMap<InputKey, Box<[f32]>>,
    values: usize,
    hits: usize,
    misses: usize,
}

/// A bundle's outputs by input (see the module docs).
#[derive(Default)]
pub struct OutputMemo {
    table: Mutex<Kept>,
}

impl std::fmt::Debug for OutputMemo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OutputMemo")
            .field("stats", &self.stats())
            .finish()
    }
}

/// The key of one input: `model`'s name, the input's shape and its values' bits.
pub fn input_key(model: &str, shape: &[usize], values: &[f32]) -> InputKey {
    let mut h = Sha256Hex::new();
    h.update(&(model.len() as u64).to_le_bytes());
    h.update(model.as_bytes());
    h.update(&(shape.len() as u64).to_le_bytes());
    for &n in shape {
        h.update(&(n as u64).to_le_bytes());
    }
    h.update(&(values.len() as u64).to_le_bytes());
    // In blocks, so the hasher sees whole buffers rather than four bytes at a time.
    let mut buf = [0u8; 1024];
    for block in values.chunks(buf.len() / 4) {
        for (b, x) in buf.chunks_exact_mut(4).zip(block) {
            b.copy_from_slice(&x.to_bits().to_le_bytes());
        }
        h.update(&buf[..block.len() * 4]);
    }
    h.finish_bytes()
}

impl OutputMemo {
    fn lock(&self) -> std::sync::MutexGuard<'_, Kept> {
        self.table.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The kept output of each key (`None`: not kept, or no key), under one lock.
    pub fn get_all(&self, keys: &[Option<InputKey>]) -> Vec<Option<Vec<f32>>> {
        let mut t = self.lock();
        let out: Vec<Option<Vec<f32>>> = keys
            .iter()
            .map(|k| k.and_then(|k| t.outputs.get(&k).map(|v| v.to_vec())))
            .collect();
        let asked = keys.iter().filter(|k| k.is_some()).count();
        let hits = out.iter().filter(|o| o.is_some()).count();
        t.hits += hits;
        t.misses += asked - hits;
        out
    }

    /// Keeps each (key, output), starting again first when the caps would be passed. A key
    /// already kept is left as it is (two workers that missed the same input between lookup and
    /// keep computed the same output).
    pub fn keep_all<'a>(&self, items: impl IntoIterator<Item = (InputKey, &'a [f32])>) {
        self.keep_within(items, OUTPUT_CAP, VALUE_CAP);
    }

    fn keep_within<'a>(
        &self,
        items: impl IntoIterator<Item = (InputKey, &'a [f32])>,
        output_cap: usize,
        value_cap: usize,
    ) {
        let mut t = self.lock();
        for (k, v) in items {
            if t.outputs.contains_key(&k) {
                continue;
            }
            // An output longer than the value cap alone is still kept, in an emptied table.
            if t.outputs.len() >= output_cap || t.values + v.len() > value_cap {
                t.outputs.clear();
                t.values = 0;
            }
            t.outputs.insert(k, v.into());
            t.values += v.len();
        }
    }

    pub fn stats(&self) -> OutputMemoStats {
        let t = self.lock();
        OutputMemoStats {
            hits: t.hits,
            misses: t.misses,
            held: t.outputs.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_names_the_model_the_shape_and_every_bit() {
        let v = [0.5f32, 1.0, -2.0];
        let k = input_key("pre_gate", &[3], &v);
        assert_eq!(k, input_key("pre_gate", &[3], &v));
        assert_ne!(k, input_key("pre_ranker", &[3], &v));
        assert_ne!(k, input_key("pre_gate", &[1], &v));
        assert_ne!(k, input_key("pre_gate", &[3, 1], &v));
        assert_ne!(k, input_key("pre_gate", &[3], &[0.5, 1.0, -2.0000002]));
        assert_ne!(
            input_key("pre_gate", &[1], &[0.0]),
            input_key("pre_gate", &[1], &[-0.0])
        );
        // Past one block of the hasher's buffer, the last value still counts.
        let mut long = vec![1.0f32; 700];
        let a = input_key("selector", &[7, 100], &long);
        long[699] = 2.0;
        assert_ne!(a, input_key("selector", &[7, 100], &long));
    }

    #[test]
    fn the_memo_answers_what_it_kept_and_counts() {
        let m = OutputMemo::default();
        let a = input_key("terminal", &[1], &[1.0]);
        let b = input_key("terminal", &[1], &[2.0]);
        assert_eq!(m.get_all(&[Some(a), None]), vec![None, None]);
        m.keep_all([(a, &[0.25f32][..])]);
        assert_eq!(
            m.get_all(&[Some(a), Some(b), None]),
            vec![Some(vec![0.25]), None, None]
        );
        assert_eq!(
            m.stats(),
            OutputMemoStats {
                hits: 1,
                misses: 2,
                held: 1
            }
        );
    }

    #[test]
    fn the_memo_starts_again_at_its_caps() {
        let m = OutputMemo::default();
        let key = |x: f32| input_key("pre_ranker", &[1], &[x]);
        let held = |m: &OutputMemo| m.stats().held;
        // Two outputs at most.
        m.keep_within([(key(1.0), &[0.1f32][..]), (key(2.0), &[0.2][..])], 2, 100);
        assert_eq!(held(&m), 2);
        m.keep_within([(key(3.0), &[0.3f32][..])], 2, 100);
        assert_eq!(held(&m), 1);
        assert_eq!(
            m.get_all(&[Some(key(3.0)), Some(key(1.0))]),
            vec![Some(vec![0.3]), None]
        );
        // A key kept again is left as it was, and clears nothing at the cap.
        m.keep_within([(key(3.0), &[0.9f32][..])], 1, 100);
        assert_eq!(m.get_all(&[Some(key(3.0))]), vec![Some(vec![0.3])]);
        // Four values at most.
        m.keep_within([(key(4.0), &[0.4f32, 0.4][..])], 10, 4);
        m.keep_within([(key(5.0), &[0.5f32][..])], 10, 4);
        assert_eq!(held(&m), 3);
        m.keep_within([(key(6.0), &[0.6f32][..])], 10, 4);
        assert_eq!(held(&m), 1);
        assert_eq!(m.get_all(&[Some(key(6.0))]), vec![Some(vec![0.6])]);
    }
}
