//! Which episodes each split gets: sizes from the paper (`Split::paper_episodes`), the type mix of
//! the paper's Table 1, episodes spread over the split's maps in proportion to their objects of
//! each type, ~3% extra records that CityNav's marker filter drops, and the marker-error class of
//! every kept episode (89% within 20 m, as CityNav's human row).

use crate::model::{ObjectType, Split};
use crate::rng::Rng;

use super::layout::MapLayout;
use super::teacher::MarkerClass;

/// Episodes per type in the paper's Table 1, in [`ObjectType::ALL`] order
/// (Building, Car, Ground, Parking).
pub fn table1(split: Split) -> [usize; 4] {
    match split {
        Split::TrainSeen => [8268, 11641, 1226, 743],
        Split::ValSeen => [1057, 1226, 131, 56],
        Split::ValUnseen => [1141, 1026, 392, 138],
        Split::TestUnseen => [2750, 1693, 631, 207],
    }
}

/// Share of kept episodes whose marker lands within 20 m of the target.
pub const HUMAN_SUCCESS: f64 = 0.89;
/// Extra records (beyond the kept ones) whose marker is farther than 30 m.
pub const FILTERED_SHARE: f64 = 0.03;
/// Share of descriptions that name no category word.
pub const NO_CATEGORY_SHARE: f64 = 0.10;

/// Integers summing to `total`, each the floor or ceiling of its quota (largest remainder;
/// ties to the lower index).
pub fn apportion(total: usize, quotas: &[f64]) -> Vec<usize> {
    let mut out: Vec<usize> = quotas.iter().map(|q| q.max(0.0).floor() as usize).collect();
    let assigned: usize = out.iter().sum();
    let mut order: Vec<usize> = (0..quotas.len()).collect();
    let frac = |i: usize| quotas[i].max(0.0) - quotas[i].max(0.0).floor();
    if assigned <= total {
        order.sort_by(|&a, &b| frac(b).total_cmp(&frac(a)).then(a.cmp(&b)));
        let mut need = total - assigned;
        while need > 0 && !order.is_empty() {
            for &i in &order {
                if need == 0 {
                    break;
                }
                out[i] += 1;
                need -= 1;
            }
        }
    } else {
        order.sort_by(|&a, &b| frac(a).total_cmp(&frac(b)).then(a.cmp(&b)));
        let mut extra = assigned - total;
        while extra > 0 {
            let mut changed = false;
            for &i in &order {
                if extra > 0 && out[i] > 0 {
                    out[i] -= 1;
                    extra -= 1;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
    }
    out
}

/// Kept episodes of `split` at `scale`.
pub fn kept_total(split: Split, scale: f64) -> usize {
    (scale * split.paper_episodes() as f64).round() as usize
}

/// Kept episodes per type (each within ±1 of `scale` × Table 1).
pub fn kept_per_type(split: Split, scale: f64) -> [usize; 4] {
    let t = table1(split);
    let q: Vec<f64> = t.iter().map(|&n| scale * n as f64).collect();
    let v = apportion(kept_total(split, scale), &q);
    [v[0], v[1], v[2], v[3]]
}

/// One planned episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpSpec {
    pub split: Split,
    /// Index into the layouts.
    pub map: usize,
    pub obj: usize,
    pub class: MarkerClass,
    pub no_category: bool,
    /// Filled in once all splits are planned.
    pub desc_id: usize,
}

fn shuffle<T>(v: &mut [T], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i + 1);
        v.swap(i, j);
    }
}

/// The records of one split, in file order. `maps` are indices into `layouts`.
pub fn plan_split(
    seed: u64,
    split: Split,
    scale: f64,
    layouts: &[MapLayout],
    maps: &[usize],
) -> Vec<EpSpec> {
    let kept = kept_per_type(split, scale);
    let k_total: usize = kept.iter().sum();
    let n_extra = (FILTERED_SHARE * k_total as f64).round() as usize;
    let w = table1(split);
    let wsum: f64 = w.iter().map(|&x| x as f64).sum();
    let extra = apportion(
        n_extra,
        &w.iter()
            .map(|&x| n_extra as f64 * x as f64 / wsum)
            .collect::<Vec<_>>(),
    );
    let sp = split.as_str();
    // (map, obj, filtered?)
    let mut all: Vec<(usize, usize, bool)> = Vec::new();
    for (ti, kind) in ObjectType::ALL.into_iter().enumerate() {
        let n = kept[ti] + extra[ti];
        let counts: Vec<usize> = maps.iter().map(|&m| layouts[m].count(kind)).collect();
        let csum: usize = counts.iter().sum();
        if n == 0 || csum == 0 {
            continue;
        }
        let quotas: Vec<f64> = counts
            .iter()
            .map(|&c| n as f64 * c as f64 / csum as f64)
            .collect();
        let per_map = apportion(n, &quotas);
        let mut picks: Vec<(usize, usize)> = Vec::with_capacity(n);
        for (&m, &k) in maps.iter().zip(&per_map) {
            let lay = &layouts[m];
            let mut ids: Vec<usize> = (0..lay.objects.len())
                .filter(|&i| lay.objects[i].kind == kind)
                .collect();
            let mut rng = Rng::derive(seed, &format!("alloc/{sp}/{}/{kind}", lay.map));
            shuffle(&mut ids, &mut rng);
            if ids.is_empty() {
                continue;
            }
            picks.extend((0..k).map(|i| (m, ids[i % ids.len()])));
        }
        let mut idx: Vec<usize> = (0..picks.len()).collect();
        shuffle(
            &mut idx,
            &mut Rng::derive(seed, &format!("filtered/{sp}/{kind}")),
        );
        let mut filtered = vec![false; picks.len()];
        for &i in idx.iter().take(extra[ti]) {
            filtered[i] = true;
        }
        all.extend(picks.into_iter().zip(filtered).map(|((m, o), f)| (m, o, f)));
    }
    shuffle(&mut all, &mut Rng::derive(seed, &format!("order/{sp}")));
    // Marker classes among the kept records.
    let kept_idx: Vec<usize> = (0..all.len()).filter(|&i| !all[i].2).collect();
    let mut order = kept_idx.clone();
    shuffle(&mut order, &mut Rng::derive(seed, &format!("marker/{sp}")));
    let n_close = (HUMAN_SUCCESS * kept_idx.len() as f64).round() as usize;
    let mut class = vec![MarkerClass::Filtered; all.len()];
    for (r, &i) in order.iter().enumerate() {
        class[i] = if r < n_close {
            MarkerClass::Close
        } else {
            MarkerClass::Band
        };
    }
    let mut nc: Vec<usize> = (0..all.len()).collect();
    shuffle(
        &mut nc,
        &mut Rng::derive(seed, &format!("no-category/{sp}")),
    );
    let mut no_cat = vec![false; all.len()];
    for &i in nc
        .iter()
        .take((NO_CATEGORY_SHARE * all.len() as f64).round() as usize)
    {
        no_cat[i] = true;
    }
    all.iter()
        .enumerate()
        .map(|(i, &(map, obj, _))| EpSpec {
            split,
            map,
            obj,
            class: class[i],
            no_category: no_cat[i],
            desc_id: 0,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apportion_sums_and_bounds() {
        assert_eq!(apportion(10, &[3.3, 3.3, 3.4]), vec![3, 3, 4]);
        assert_eq!(apportion(7, &[0.5, 0.5, 6.0]), vec![1, 0, 6]);
        assert_eq!(apportion(3, &[1.9, 1.9]), vec![2, 1]);
        for scale in [0.01, 0.1, 0.37, 1.0, 2.5] {
            for sp in Split::ALL {
                let v = kept_per_type(sp, scale);
                assert_eq!(v.iter().sum::<usize>(), kept_total(sp, scale));
                for (n, t) in v.iter().zip(table1(sp)) {
                    assert!((*n as f64 - scale * t as f64).abs() <= 1.0, "{sp} {scale}");
                }
            }
        }
        for sp in Split::ALL {
            assert_eq!(table1(sp).iter().sum::<usize>(), sp.paper_episodes());
        }
    }
}
