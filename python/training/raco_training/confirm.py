"""The confirmation verifier (issue 16): `confirm.onnx` and its thresholds, added to a bundle.

1. Table: `full` runs of Train Seen with the finished bundle (frozen backbone), one row per
   object visible from x_T after the terminal step, through `raco_py`
   (`Runtime.confirm_table`: the runtime's own rows; labels — the candidate is the target —
   from ground truth after the runs).
2. Verifier: an HGB classifier on the fit part's rows (the same calibration part as the rest of
   the bundle, by hashed episode id), exported with skl2onnx, parity-checked.
3. τ_confirm, swept offline on the calibration part: the stage confirms its top candidate when
   its score ≥ τ, else abstains (ô by the post-hoc rule). The per-episode outcomes of `full`
   under the claim protocol and under the rule come from one `Runtime.evaluate` of `full`, so
   OSA(τ) = [top ≥ τ]·[top is the target] + [top < τ]·OSA_rule. The chosen τ maximises
   OSA + ISR on the calibration part under the no-harm constraint OSA ≥ OSA_full and
   ISR ≥ ISR_full (claim); the stop is unchanged, so SR and Zone-SR are too. None passing:
   τ = 1 (the stage then abstains nearly always; reported as a fallback).
4. τ_reapproach, measured: `full+confirm` runs (online, `Runtime.evaluate`) at each candidate
   τ_r with the chosen τ_confirm; kept is the one with the highest calibration ISR whose SR and
   Zone-SR are not below `full`'s there (no harm), else 1 (no re-approach).

Val and test splits are never read.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from . import hgb
from .bundle import model_entry, sha256_file, write_json
from .tables import DataArgs, calibration_mask, clean, runtime

CONFIRM_FILE = "confirm.onnx"
TAU_CONFIRM_GRID = tuple(round(x, 2) for x in np.arange(0.0, 1.0001, 0.05))
TAU_REAPPROACH_GRID = (1.0, 0.8, 0.6, 0.5, 0.4, 0.3)
POSITIVE_WEIGHT = 3.0


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def confirm_model():
    return hgb.HistGradientBoostingClassifier(
        max_iter=160, learning_rate=0.06, l2_regularization=0.02, min_samples_leaf=25,
        random_state=29, early_stopping=False,
    )


def _per_episode(doc: dict, key: str, ids: list[str]) -> dict[str, np.ndarray]:
    by = {e["episode_id"]: e for e in doc["scores"][key]["episodes"]}
    out = {}
    for m, k in (("sr", "sr"), ("zone_sr", "zone"), ("osa", "osa"), ("isr", "isr"), ("fvr", "fvr")):
        out[m] = np.array([float(bool(by[i][k])) for i in ids])
    return out


def top_candidates(p: np.ndarray, group: np.ndarray, label: np.ndarray, n: int):
    """Per episode: the top candidate's score (-1 without candidates) and whether it is the
    target (ties to the first row, the smaller object id, as the runtime breaks them).

    >>> s, ok = top_candidates(np.array([0.2, 0.7, 0.7, 0.1]), np.array([0, 0, 0, 2]), np.array([0, 0, 1, 1]), 3)
    >>> s.tolist(), ok.tolist()
    ([0.699999988079071, -1.0, 0.10000000149011612], [False, False, True])
    """
    score = np.full(n, -1.0)
    ok = np.zeros(n, dtype=bool)
    p = np.asarray(p, dtype=np.float32)
    for r in range(p.size):
        e = int(group[r])
        if float(p[r]) > score[e]:
            score[e] = float(p[r])
            ok[e] = bool(label[r])
    return score, ok


def sweep_confirm(score: np.ndarray, ok: np.ndarray, full: dict, rule: dict) -> dict:
    """τ_confirm on the calibration episodes (see the module docs)."""
    zone = full["zone_sr"]
    base = {"osa": float(full["osa"].mean()), "isr": float(full["isr"].mean())}
    rows = []
    for tau in TAU_CONFIRM_GRID:
        confirm = score >= tau
        osa = np.where(confirm, ok, rule["osa"].astype(bool))
        isr = osa & zone.astype(bool)
        rows.append(
            {
                "tau": tau,
                "confirmed": int(confirm.sum()),
                "osa": float(osa.mean()),
                "isr": float(isr.mean()),
                "no_harm": bool(osa.mean() >= base["osa"] and isr.mean() >= base["isr"]),
            }
        )
    ok_rows = [r for r in rows if r["no_harm"]]
    fallback = None
    if ok_rows:
        chosen = max(ok_rows, key=lambda r: (r["osa"] + r["isr"], r["tau"]))
    else:
        chosen = next(r for r in rows if r["tau"] == 1.0)
        fallback = "no τ_confirm keeps OSA and ISR at full's on the calibration part: τ = 1"
    return {"full_claim": base, "rows": rows, "chosen": chosen, "fallback": fallback}


def _write_bundle(src: Path, dst: Path, manifest: dict, tau_c: float, tau_r: float) -> None:
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for name, m in manifest["models"].items():
        shutil.copyfile(src / m["file"], dst / m["file"])
    doc = dict(manifest)
    doc["thresholds"] = {**manifest["thresholds"], "confirm": float(tau_c), "confirm_reapproach": float(tau_r)}
    write_json(dst / "manifest.json", doc)


def fit_confirm(bundle: Path, data: DataArgs, seed: int = 17, work: Path | None = None) -> dict:
    """Fits the verifier for the finished bundle `bundle` (its other models unchanged), writes
    `confirm.onnx` and the two thresholds into it and returns the report."""
    import json
    import tempfile

    bundle = Path(bundle)
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["models"].pop("confirm", None)
    for k in ("confirm", "confirm_reapproach"):
        manifest["thresholds"].pop(k, None)
    own = work is None
    work = Path(tempfile.mkdtemp(prefix="raco-confirm-")) if own else Path(work)
    work.mkdir(parents=True, exist_ok=True)
    try:
        # The bundle without any verifier: the five models `full` flies with.
        base_bundle = work / "five"
        if base_bundle.exists():
            shutil.rmtree(base_bundle)
        base_bundle.mkdir(parents=True)
        for m in manifest["models"].values():
            shutil.copyfile(bundle / m["file"], base_bundle / m["file"])
        write_json(base_bundle / "manifest.json", manifest)
        rt = runtime(data, base_bundle)
        t = rt.confirm_table("train_seen", "full")
        ids = list(t["episode_ids"])
        n = len(ids)
        cal = calibration_mask(ids, seed)
        x, group, label = clean(t["confirm"]), t["confirm_group"], t["confirm_label"]
        row_cal = cal[group]
        fit_rows = ~row_cal
        w = np.where(label[fit_rows] == 1, POSITIVE_WEIGHT, 1.0)
        model = hgb.fit(confirm_model(), x[fit_rows], label[fit_rows] == 1, w)
        path = hgb.export(model, x.shape[1], work / CONFIRM_FILE, "raco_confirm")
        parity = hgb.parity(model, path, x[row_cal], "confirm")
        log(f"confirm: {int(fit_rows.sum())} training rows ({int(label[fit_rows].sum())} targets) of {int((~cal).sum())} episodes")

        # τ_confirm offline on the calibration episodes, against full's own outcomes.
        doc = rt.evaluate("train_seen", "full", bootstrap=1)
        cal_ids = [i for i, c in zip(ids, cal) if c]
        full = _per_episode(doc, "variant", cal_ids)
        rule = _per_episode(doc, "variant_rule", cal_ids)
        p = hgb.onnx_proba(path, x[row_cal])
        local = np.full(n, -1)
        local[np.flatnonzero(cal)] = np.arange(int(cal.sum()))
        score, ok = top_candidates(p, local[group[row_cal]], label[row_cal], int(cal.sum()))
        sweep = sweep_confirm(score, ok, full, rule)
        tau_c = float(sweep["chosen"]["tau"])
        log(
            f"confirm: τ_confirm {tau_c}: calibration OSA {sweep['chosen']['osa']:.4f} (full {sweep['full_claim']['osa']:.4f}), "
            f"ISR {sweep['chosen']['isr']:.4f} (full {sweep['full_claim']['isr']:.4f})"
            + (f" [FALLBACK: {sweep['fallback']}]" if sweep["fallback"] else "")
        )

        # τ_reapproach measured by online probes on Train Seen, kept on the calibration part.
        entry = model_entry(work, CONFIRM_FILE, "classifier", list(t["features"]))
        probe_manifest = dict(manifest, models={**manifest["models"], "confirm": entry})
        shutil.copyfile(path, base_bundle / CONFIRM_FILE)
        ref = {m: float(full[m].mean()) for m in ("sr", "zone_sr", "osa", "isr", "fvr")}
        probes = []
        # τ_r < τ_confirm would act like τ_confirm (only a confirmed object is re-approached).
        for tau_r in [r for r in TAU_REAPPROACH_GRID if r >= tau_c or r == 1.0]:
            probe = work / f"probe_{tau_r}"
            _write_bundle(base_bundle, probe, probe_manifest, tau_c, tau_r)
            d = runtime(data, probe).evaluate("train_seen", "full+confirm", bootstrap=1)
            m = _per_episode(d, "variant", cal_ids)
            row = {"tau_reapproach": tau_r, **{k: float(v.mean()) for k, v in m.items()}}
            row["no_harm"] = bool(row["sr"] >= ref["sr"] and row["zone_sr"] >= ref["zone_sr"])
            probes.append(row)
            log(
                f"confirm: τ_reapproach {tau_r}: SR {row['sr']:.4f} (full {ref['sr']:.4f}), Zone-SR {row['zone_sr']:.4f} "
                f"({ref['zone_sr']:.4f}), OSA {row['osa']:.4f}, ISR {row['isr']:.4f}, FVR {row['fvr']:.4f}"
            )
        passing = [r for r in probes if r["no_harm"]]
        chosen_r = max(passing, key=lambda r: (r["isr"], r["osa"], r["tau_reapproach"])) if passing else probes[0]
        tau_r = float(chosen_r["tau_reapproach"]) if passing else 1.0

        # Into the bundle: confirm.onnx, its manifest entry, the two thresholds.
        shutil.copyfile(path, bundle / CONFIRM_FILE)
        entry = model_entry(bundle, CONFIRM_FILE, "classifier", list(t["features"]))
        out = json.loads((bundle / "manifest.json").read_text())
        out["models"]["confirm"] = entry
        out["thresholds"]["confirm"] = tau_c
        out["thresholds"]["confirm_reapproach"] = tau_r
        prov = out.setdefault("provenance", {})
        if isinstance(prov.get("calibration"), dict):
            prov["calibration"]["confirm"] = {"tau_confirm": sweep["chosen"], "tau_reapproach": chosen_r}
        if isinstance(prov.get("training_rows"), dict):
            prov["training_rows"]["confirm"] = int(fit_rows.sum())
        if isinstance(prov.get("parity_max_abs_diff"), dict):
            prov["parity_max_abs_diff"]["confirm"] = parity
        write_json(bundle / "manifest.json", out)
        report = {
            "table": "full runs of train_seen with the bundle's five models (Runtime.confirm_table)",
            "features": list(t["features"]),
            "training_rows": int(fit_rows.sum()),
            "training_targets": int(label[fit_rows].sum()),
            "training_episodes": int((~cal).sum()),
            "calibration_episodes": int(cal.sum()),
            "calibration_target_visible": int(t["target_visible"][cal].sum()),
            "calibration_top_is_target": int(ok.sum()),
            "tau_confirm_sweep": sweep,
            "tau_reapproach_probes": {"full_calibration": ref, "rows": probes, "chosen": chosen_r, "fallback": None if passing else "no τ_reapproach keeps SR and Zone-SR: 1 (none)"},
            "thresholds": {"confirm": tau_c, "confirm_reapproach": tau_r},
            "parity": parity,
            "sha256": sha256_file(bundle / CONFIRM_FILE),
        }
        rep = bundle / "training_report.json"
        if rep.exists():
            r = json.loads(rep.read_text())
            r["confirm"] = report
            r.setdefault("thresholds", {}).update(report["thresholds"])
            write_json(rep, r)
        log(f"confirm: τ_confirm {tau_c}, τ_reapproach {tau_r}; wrote {bundle / CONFIRM_FILE}")
        return report
    finally:
        if own:
            shutil.rmtree(work, ignore_errors=True)
