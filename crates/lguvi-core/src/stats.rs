//! Split aggregates with 95% bootstrap intervals, per-type breakdowns, and the paired
//! comparison of two runs on the same episodes (paired bootstrap of the difference, a
//! map-cluster bootstrap of it, McNemar's exact test on the discordant pairs).
//!
//! The map-cluster interval resamples *maps* with replacement and keeps each map's episodes
//! together (the replicate is the mean difference over the episodes of the drawn maps): episodes
//! share maps and repeated targets, so the episode bootstrap understates the uncertainty of a
//! claim about new maps. With few maps (test_unseen has 6) it rests on few clusters.
//!
//! Bootstrap replicates are drawn in parallel, each from its own generator seeded by
//! `(seed, replicate index)`, and reduced in replicate order: the same seed gives the same
//! intervals at any thread count.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::metrics::{EpisodeMetrics, METRICS, is_binary, value};
use crate::model::ObjectType;
use crate::rng::Rng;

/// Bootstrap settings, recorded in result files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Bootstrap {
    pub samples: usize,
    pub seed: u64,
}

impl Default for Bootstrap {
    fn default() -> Self {
        Bootstrap {
            samples: 1000,
            seed: 0,
        }
    }
}

/// Mean of a metric with its 95% percentile bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub mean: f64,
    pub ci95: [f64; 2],
}

fn replicate_rng(seed: u64, r: usize) -> Rng {
    Rng::new(seed ^ (r as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03))
}

fn percentile_interval(mut reps: Vec<f64>) -> [f64; 2] {
    if reps.is_empty() {
        return [f64::NAN, f64::NAN];
    }
    reps.sort_by(f64::total_cmp);
    let n = reps.len();
    let lo = ((n as f64) * 0.025).floor() as usize;
    let hi = (((n as f64) * 0.975).ceil() as usize).saturating_sub(1);
    [reps[lo.min(n - 1)], reps[hi.min(n - 1)]]
}

/// Columns of per-episode values; `None` for metrics the profile does not define.
fn columns(eps: &[EpisodeMetrics]) -> Vec<(&'static str, Option<Vec<f64>>)> {
    METRICS
        .iter()
        .map(|&m| {
            let col: Option<Vec<f64>> = eps.iter().map(|e| value(e, m)).collect();
            (m, col)
        })
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Whether every value of `c` is a whole number small enough that any sum of `n` of them is
/// exact in f64 (|partial sum| < 2^53). Such a column's sums do not depend on the order of the
/// additions, so they can be taken in integers with the same bits as the f64 sum in draw order.
fn whole_column(c: &[f64], n: usize) -> bool {
    const LIMIT: f64 = (1u64 << 31) as f64;
    let exact = (1u64 << 53) as f64;
    c.iter().all(|v| v.fract() == 0.0 && v.abs() < LIMIT) && (n as f64) * LIMIT < exact
}

/// Bootstrap means of several columns at once (the same resampled indices for all columns).
///
/// Each replicate draws `n` indices and sums every column over them. Columns of whole numbers
/// (indicators and their paired differences) are summed in integers, the others in f64 in draw
/// order, both from one row-major table so a draw reads one or two cache lines: the result is
/// bit-identical to summing every column in f64 in draw order (integer sums below 2^53 are exact
/// in any order; +0.0 and −0.0 only meet in an all-zero sum, which both give as +0.0).
fn bootstrap_means(cols: &[&[f64]], n: usize, b: Bootstrap) -> Vec<Vec<f64>> {
    let (whole, general): (Vec<usize>, Vec<usize>) =
        (0..cols.len()).partition(|&k| whole_column(&cols[k][..n], n));
    let (whole, general) = (whole.as_slice(), general.as_slice());
    if let Some(reps) = bootstrap_lanes(cols, n, b, whole, general) {
        return reps;
    }
    let (nw, ng) = (whole.len(), general.len());
    let mut wrows = vec![0i32; n * nw];
    let mut grows = vec![0.0f64; n * ng];
    for i in 0..n {
        for (j, &k) in whole.iter().enumerate() {
            wrows[i * nw + j] = cols[k][i] as i32;
        }
        for (j, &k) in general.iter().enumerate() {
            grows[i * ng + j] = cols[k][i];
        }
    }
    let reps: Vec<Vec<f64>> = (0..b.samples)
        .into_par_iter()
        .map(|r| {
            let mut rng = replicate_rng(b.seed, r);
            let mut wsums = vec![0i64; nw];
            let mut gsums = vec![0.0f64; ng];
            for _ in 0..n {
                let i = rng.below(n);
                let w = &wrows[i * nw..(i + 1) * nw];
                for (s, &x) in wsums.iter_mut().zip(w) {
                    *s += i64::from(x);
                }
                let g = &grows[i * ng..(i + 1) * ng];
                for (s, &x) in gsums.iter_mut().zip(g) {
                    *s += x;
                }
            }
            replicate_means(cols.len(), n, whole, &wsums, general, &gsums)
        })
        .collect();
    transpose(reps, cols.len())
}

/// General columns one row of fixed width holds; whole-number columns, 8 or 16 (the paired
/// comparison has 8 indicator metrics and 2 real ones).
const GENERAL_LANES: usize = 4;

/// Replicates drawn side by side in one pass: each keeps its own generator and its own sums in
/// its own draw order, so its bits are those of a replicate drawn alone, while the work of the
/// two, which does not depend on each other, overlaps in the CPU.
const GROUP: usize = 2;

/// [`bootstrap_means`] with rows of fixed width, which the compiler vectorises: the padding
/// lanes are zero and never read back. Whole columns are summed in `i32` when no sum of `n` of
/// their values can leave it (indicators and their differences), else in `i64`. `None` when
/// the columns do not fit. One replicate of 5,281 draws of 8 indicator and 2 real columns, one
/// thread, on the 2-core AVX-512 VM of docs/performance.md: 32 µs with 16 whole lanes summed in
/// `i64`, one replicate at a time; 11.7 µs as now (`i32`, 8 lanes, two replicates side by side).
fn bootstrap_lanes(
    cols: &[&[f64]],
    n: usize,
    b: Bootstrap,
    whole: &[usize],
    general: &[usize],
) -> Option<Vec<Vec<f64>>> {
    if general.len() > GENERAL_LANES {
        return None;
    }
    match whole.len() {
        0..=8 => Some(lanes::<8>(cols, n, b, whole, general)),
        9..=16 => Some(lanes::<16>(cols, n, b, whole, general)),
        _ => None,
    }
}

fn lanes<const W: usize>(
    cols: &[&[f64]],
    n: usize,
    b: Bootstrap,
    whole: &[usize],
    general: &[usize],
) -> Vec<Vec<f64>> {
    let mut wrows = vec![[0i32; W]; n];
    let mut grows = vec![[0.0f64; GENERAL_LANES]; n];
    let mut max_abs = 0i64;
    for i in 0..n {
        for (j, &k) in whole.iter().enumerate() {
            wrows[i][j] = cols[k][i] as i32;
            max_abs = max_abs.max(i64::from(wrows[i][j]).abs());
        }
        for (j, &k) in general.iter().enumerate() {
            grows[i][j] = cols[k][i];
        }
    }
    let fits_i32 = i64::try_from(n)
        .ok()
        .and_then(|n| max_abs.checked_mul(n))
        .is_some_and(|m| m <= i64::from(i32::MAX));
    let rows = Rows {
        whole: &wrows,
        general: &grows,
    };
    let groups = b.samples.div_ceil(GROUP);
    let reps: Vec<Vec<f64>> = (0..groups)
        .into_par_iter()
        .flat_map_iter(|g| {
            let first = g * GROUP;
            let (wsums, gsums) = if fits_i32 {
                draw_group::<i32, W>(&rows, n, b.seed, first)
            } else {
                draw_group::<i64, W>(&rows, n, b.seed, first)
            };
            (0..GROUP.min(b.samples - first))
                .map(move |j| replicate_means(cols.len(), n, whole, &wsums[j], general, &gsums[j]))
        })
        .collect();
    transpose(reps, cols.len())
}

/// The fixed-width rows of [`lanes`].
struct Rows<'a, const W: usize> {
    whole: &'a [[i32; W]],
    general: &'a [[f64; GENERAL_LANES]],
}

/// The sums of replicates `first .. first + GROUP`, whole columns summed in `T`.
fn draw_group<T, const W: usize>(
    rows: &Rows<'_, W>,
    n: usize,
    seed: u64,
    first: usize,
) -> ([[i64; W]; GROUP], [[f64; GENERAL_LANES]; GROUP])
where
    T: Copy + Default + std::ops::AddAssign + From<i32> + Into<i64>,
{
    let mut rngs: [Rng; GROUP] = std::array::from_fn(|j| replicate_rng(seed, first + j));
    let mut wsums = [[T::default(); W]; GROUP];
    let mut gsums = [[0.0f64; GENERAL_LANES]; GROUP];
    for _ in 0..n {
        for ((rng, ws), gs) in rngs.iter_mut().zip(&mut wsums).zip(&mut gsums) {
            let i = rng.below(n);
            for (s, &x) in ws.iter_mut().zip(&rows.whole[i]) {
                *s += T::from(x);
            }
            for (s, &x) in gs.iter_mut().zip(&rows.general[i]) {
                *s += x;
            }
        }
    }
    (wsums.map(|w| w.map(Into::into)), gsums)
}

/// One replicate's means, in column order, from the sums of its whole and general columns.
fn replicate_means(
    cols: usize,
    n: usize,
    whole: &[usize],
    wsums: &[i64],
    general: &[usize],
    gsums: &[f64],
) -> Vec<f64> {
    let mut sums = vec![0.0; cols];
    for (&k, &s) in whole.iter().zip(wsums) {
        sums[k] = s as f64;
    }
    for (&k, &s) in general.iter().zip(gsums) {
        sums[k] = s;
    }
    sums.into_iter().map(|s| s / n as f64).collect()
}

/// One vector of replicates per column.
fn transpose(reps: Vec<Vec<f64>>, cols: usize) -> Vec<Vec<f64>> {
    (0..cols)
        .map(|k| reps.iter().map(|r| r[k]).collect())
        .collect()
}

/// Map-cluster bootstrap means of several columns: `groups` holds, per map, the indices of its
/// episodes; each replicate draws as many maps as there are, with replacement, and takes the
/// mean over all their episodes. Seeded apart from the episode bootstrap.
fn cluster_bootstrap_means(cols: &[&[f64]], groups: &[Vec<usize>], b: Bootstrap) -> Vec<Vec<f64>> {
    // Per map: the sum of each column and the episode count.
    let sums: Vec<(Vec<f64>, usize)> = groups
        .iter()
        .map(|g| {
            let s = cols.iter().map(|c| g.iter().map(|&i| c[i]).sum()).collect();
            (s, g.len())
        })
        .collect();
    let g = groups.len();
    let reps: Vec<Vec<f64>> = (0..b.samples)
        .into_par_iter()
        .map(|r| {
            let mut rng = replicate_rng(b.seed ^ 0x6d61_702d_636c_7573, r);
            let mut total = vec![0.0; cols.len()];
            let mut n = 0usize;
            for _ in 0..g {
                let (s, k) = &sums[rng.below(g)];
                total.iter_mut().zip(s).for_each(|(t, x)| *t += x);
                n += k;
            }
            total.into_iter().map(|t| t / n.max(1) as f64).collect()
        })
        .collect();
    transpose(reps, cols.len())
}

/// The episodes of each map, maps in name order.
fn map_groups(eps: &[EpisodeMetrics]) -> Vec<Vec<usize>> {
    let mut by: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for (i, e) in eps.iter().enumerate() {
        by.entry(e.episode_id.map_name.as_str())
            .or_default()
            .push(i);
    }
    by.into_values().collect()
}

/// Aggregates with intervals, keyed by metric column name. Metrics the profile lacks are absent.
pub fn aggregate(eps: &[EpisodeMetrics], b: Bootstrap) -> BTreeMap<String, Summary> {
    let cols = columns(eps);
    let present: Vec<(&str, &Vec<f64>)> = cols
        .iter()
        .filter_map(|(m, c)| c.as_ref().map(|c| (*m, c)))
        .collect();
    let slices: Vec<&[f64]> = present.iter().map(|(_, c)| c.as_slice()).collect();
    let reps = if eps.is_empty() {
        vec![vec![]; slices.len()]
    } else {
        bootstrap_means(&slices, eps.len(), b)
    };
    present
        .iter()
        .zip(reps)
        .map(|((m, c), r)| {
            (
                m.to_string(),
                Summary {
                    mean: mean(c),
                    ci95: percentile_interval(r),
                },
            )
        })
        .collect()
}

/// Per object type: episode count and metric means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TypeBreakdown {
    pub episodes: usize,
    pub means: BTreeMap<String, f64>,
}

pub fn per_type(eps: &[EpisodeMetrics]) -> BTreeMap<String, TypeBreakdown> {
    let mut out = BTreeMap::new();
    for t in ObjectType::ALL {
        let sub: Vec<EpisodeMetrics> = eps.iter().filter(|e| e.object_type == t).cloned().collect();
        if sub.is_empty() {
            continue;
        }
        let means = columns(&sub)
            .into_iter()
            .filter_map(|(m, c)| c.map(|c| (m.to_string(), mean(&c))))
            .collect();
        out.insert(
            t.to_string(),
            TypeBreakdown {
                episodes: sub.len(),
                means,
            },
        );
    }
    out
}

/// One metric of a paired comparison, B − A.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedDelta {
    pub a: f64,
    pub b: f64,
    pub delta: f64,
    /// Paired bootstrap over episodes.
    pub ci95: [f64; 2],
    /// Paired bootstrap over maps (each map's episodes kept together), and the map count.
    pub ci95_maps: [f64; 2],
    pub maps: usize,
    /// Indicator metrics only: episodes where A succeeded and B failed, and the reverse.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub a_only: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub b_only: Option<usize>,
    /// McNemar's exact two-sided p-value (indicator metrics only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mcnemar_p: Option<f64>,
}

/// McNemar's exact test: two-sided binomial p-value of `min(b, c)` successes in `b + c` fair
/// coin flips, computed in log space so large counts do not underflow.
pub fn mcnemar_exact_p(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let k = b.min(c);
    let ln_half_n = -(n as f64) * std::f64::consts::LN_2;
    let mut ln_choose = 0.0f64; // ln C(n, 0)
    let mut terms = Vec::with_capacity(k + 1);
    for i in 0..=k {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        terms.push(ln_choose + ln_half_n);
    }
    let max = terms.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let tail = max.exp() * terms.iter().map(|t| (t - max).exp()).sum::<f64>();
    (2.0 * tail).min(1.0)
}

/// Paired comparison of runs A and B; `a` and `b` must be the same episodes in the same order
/// (the caller checks and says which differ).
pub fn paired(
    a: &[EpisodeMetrics],
    b: &[EpisodeMetrics],
    boot: Bootstrap,
) -> BTreeMap<String, PairedDelta> {
    let (ca, cb) = (columns(a), columns(b));
    let mut out = BTreeMap::new();
    let n = a.len();
    let mut names = Vec::new();
    let mut diffs: Vec<Vec<f64>> = Vec::new();
    let mut pairs = Vec::new();
    for ((m, xa), (_, xb)) in ca.iter().zip(&cb) {
        if let (Some(xa), Some(xb)) = (xa, xb) {
            names.push(*m);
            diffs.push(xa.iter().zip(xb).map(|(p, q)| q - p).collect());
            pairs.push((xa, xb));
        }
    }
    let slices: Vec<&[f64]> = diffs.iter().map(Vec::as_slice).collect();
    let reps = if n == 0 {
        vec![vec![]; slices.len()]
    } else {
        bootstrap_means(&slices, n, boot)
    };
    let groups = map_groups(a);
    let cluster_reps = if n == 0 {
        vec![vec![]; slices.len()]
    } else {
        cluster_bootstrap_means(&slices, &groups, boot)
    };
    for (((m, (xa, xb)), r), rc) in names.iter().zip(pairs).zip(reps).zip(cluster_reps) {
        let (ma, mb) = (mean(xa), mean(xb));
        let (a_only, b_only, p) = if is_binary(m) {
            let ao = xa
                .iter()
                .zip(xb)
                .filter(|(p, q)| **p > 0.5 && **q < 0.5)
                .count();
            let bo = xa
                .iter()
                .zip(xb)
                .filter(|(p, q)| **p < 0.5 && **q > 0.5)
                .count();
            (Some(ao), Some(bo), Some(mcnemar_exact_p(ao, bo)))
        } else {
            (None, None, None)
        };
        out.insert(
            m.to_string(),
            PairedDelta {
                a: ma,
                b: mb,
                delta: mb - ma,
                ci95: percentile_interval(r),
                ci95_maps: percentile_interval(rc),
                maps: groups.len(),
                a_only,
                b_only,
                mcnemar_p: p,
            },
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mcnemar_matches_binomial_tables() {
        // b=0, c=6: p = 2 * 0.5^6 = 0.03125.
        assert!((mcnemar_exact_p(0, 6) - 0.03125).abs() < 1e-12);
        // b=2, c=8: 2 * (1 + 10 + 45) / 1024.
        assert!((mcnemar_exact_p(2, 8) - 112.0 / 1024.0).abs() < 1e-12);
        assert_eq!(mcnemar_exact_p(5, 5), 1.0);
        assert_eq!(mcnemar_exact_p(0, 0), 1.0);
        let big = mcnemar_exact_p(4000, 4300);
        assert!(big > 0.0 && big < 0.05, "{big}");
    }

    #[test]
    fn the_map_cluster_interval_keeps_a_maps_episodes_together() {
        // Two maps: every episode of one gains 1, of the other 0. Resampling episodes gives a
        // tight interval around 0.5; resampling maps sees only 0, 0.5 or 1.
        let cols: Vec<f64> = (0..100).map(|i| if i < 50 { 1.0 } else { 0.0 }).collect();
        let groups = vec![(0..50).collect::<Vec<_>>(), (50..100).collect()];
        let b = Bootstrap::default();
        let reps = cluster_bootstrap_means(&[&cols], &groups, b).remove(0);
        assert!(reps.iter().all(|r| [0.0, 0.5, 1.0].contains(r)), "{reps:?}");
        assert_eq!(percentile_interval(reps), [0.0, 1.0]);
        let ep = percentile_interval(bootstrap_means(&[&cols], 100, b).remove(0));
        assert!(ep[0] > 0.3 && ep[1] < 0.7, "{ep:?}");
    }

    /// The plain definition: every column summed in f64 in draw order.
    fn bootstrap_means_in_draw_order(cols: &[&[f64]], n: usize, b: Bootstrap) -> Vec<Vec<f64>> {
        let reps: Vec<Vec<f64>> = (0..b.samples)
            .map(|r| {
                let mut rng = replicate_rng(b.seed, r);
                let mut sums = vec![0.0; cols.len()];
                for _ in 0..n {
                    let i = rng.below(n);
                    for (s, c) in sums.iter_mut().zip(cols) {
                        *s += c[i];
                    }
                }
                sums.into_iter().map(|s| s / n as f64).collect()
            })
            .collect();
        (0..cols.len())
            .map(|k| reps.iter().map(|r| r[k]).collect())
            .collect()
    }

    #[test]
    fn integer_sums_give_the_bits_of_the_sums_in_draw_order() {
        let mut rng = Rng::new(7);
        let n = 997;
        let indicator: Vec<f64> = (0..n)
            .map(|_| f64::from(u8::from(rng.bernoulli(0.3))))
            .collect();
        let diff: Vec<f64> = (0..n).map(|_| rng.below(3) as f64 - 1.0).collect();
        let zeros: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { -0.0 } else { 0.0 })
            .collect();
        let big: Vec<f64> = (0..n)
            .map(|_| rng.below(1 << 30) as f64 - (1 << 29) as f64)
            .collect();
        let real: Vec<f64> = (0..n).map(|_| rng.range(-50.0, 150.0)).collect();
        let mut with_nan = indicator.clone();
        with_nan[5] = f64::NAN;
        let mut too_big = indicator.clone();
        too_big[9] = 1e12;
        let mut half = indicator.clone();
        half[3] = 0.5;
        // 2^31 is beyond i32 (and so summed as f64); -(2^31 - 1) is within.
        let mut edge = indicator.clone();
        edge[2] = 2147483648.0;
        edge[4] = -2147483647.0;
        let real2: Vec<f64> = (0..n).map(|_| rng.range(0.0, 1.0)).collect();
        let cols: Vec<&[f64]> = vec![
            &indicator, &real, &diff, &zeros, &big, &with_nan, &too_big, &half,
        ];
        assert!(whole_column(&indicator, n) && whole_column(&zeros, n) && whole_column(&big, n));
        assert!(
            !whole_column(&with_nan, n) && !whole_column(&too_big, n) && !whole_column(&half, n)
        );
        assert!(!whole_column(&edge, n));
        let b = Bootstrap {
            samples: 64,
            seed: 3,
        };
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        // Rows of fixed width (4 whole, 4 general columns; and the edge column among them),
        // then the general layout (6 general columns).
        assert!(bootstrap_lanes(&cols, n, b, &[0, 2, 3, 4], &[1, 5, 6, 7]).is_some());
        let small: Vec<&[f64]> = vec![&indicator, &edge, &diff];
        let mut wide = cols.clone();
        wide.extend([&edge[..], &real2[..]]);
        assert!(bootstrap_lanes(&wide, n, b, &[0, 2, 3, 4], &[1, 5, 6, 7, 8, 9]).is_none());
        // `k` whole columns cycled from `from`, then the real one.
        fn cycled<'a>(from: &[&'a [f64]], k: usize, real: &'a [f64]) -> Vec<&'a [f64]> {
            let whole = from.iter().copied().cycle().take(k);
            whole.chain([real]).collect()
        }
        // More than 8 whole columns take the 16-lane rows, more than 16 the general layout.
        let many = cycled(&[&indicator, &diff, &zeros, &big], 12, &real);
        let whole12: Vec<usize> = (0..12).collect();
        assert!(bootstrap_lanes(&many, n, b, &whole12, &[12]).is_some());
        let too_many: Vec<&[f64]> = std::iter::repeat_n(&indicator[..], 17).collect();
        let whole17: Vec<usize> = (0..17).collect();
        assert!(bootstrap_lanes(&too_many, n, b, &whole17, &[]).is_none());
        // 9 to 16 whole columns whose sums fit in i32 (as the teacher's, whose SPL is 0 or 1).
        let many_small = cycled(&[&indicator, &diff, &zeros], 10, &real);
        // A column whose largest sum is exactly i32::MAX (summed in i32), and one past it (i64).
        let at = (i64::from(i32::MAX) / n as i64) as f64;
        let on_edge: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { at } else { -at }).collect();
        let past_edge: Vec<f64> = on_edge.iter().map(|v| v + v.signum()).collect();
        let edges: Vec<&[f64]> = vec![&on_edge, &indicator, &real];
        let past: Vec<&[f64]> = vec![&past_edge, &indicator, &real];
        // Sums of indicators fit in i32 (`small`, `many_small`), those of `big` do not (`cols`,
        // `many`); odd replicate counts leave the last pair with one replicate.
        for samples in [64, 63, 1] {
            let b = Bootstrap { samples, seed: 3 };
            for cols in [
                &cols,
                &small,
                &wide,
                &many,
                &too_many,
                &many_small,
                &edges,
                &past,
            ] {
                let fast = bootstrap_means(cols, n, b);
                let plain = bootstrap_means_in_draw_order(cols, n, b);
                assert_eq!(fast.len(), cols.len());
                for (f, p) in fast.iter().zip(&plain) {
                    assert_eq!(f.len(), samples);
                    assert_eq!(bits(f), bits(p));
                }
            }
        }
    }

    #[test]
    fn percentile_interval_brackets_the_mean() {
        let reps: Vec<f64> = (0..1000).map(|i| i as f64).collect();
        assert_eq!(percentile_interval(reps), [25.0, 974.0]);
    }
}
