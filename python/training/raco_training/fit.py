"""`python -m raco_training fit`: the whole bundle from one command.

1. Stage-A tables: frozen-backbone runs on Train Seen without models, the runtime's own feature
   rows and offline labels through `raco_py` (`Runtime.feature_tables`, the code `raco-cli
   features` runs too).
2. A calibration part (~20% of Train Seen episodes, by hashed episode id); the rest is fitted.
3. Candidate selector (torch) → `selector.onnx`.
4. Pre-stage gate and ranker (HGB) → `pre_gate.onnx`, `pre_ranker.onnx`.
5. Pre-stage thresholds swept on the calibration part.
6. A partial bundle (selector + pre-stage) drives `pre-only` runs for the Stage-B tables, so the
   boundary rows come from flights where the pre-stage acts, as in a full run.
7. Boundary gate (median imputation + HGB) and its threshold.
8. A second partial bundle (+ boundary gate) drives `pre+boundary` runs for the Stage-C tables;
   the terminal scorer (HGB) and its probability threshold are fitted on their terminal rows,
   which thus see the endpoints a full run reaches before its terminal step.
9. The bundle: five ONNX files, `manifest.json`, `training_report.json`, each ONNX model
   checked against its scikit-learn / torch original on the calibration rows.
10. An online check: the bundle runs on the calibration episodes (`raco_py`
    `Runtime.evaluate("train_seen")`), and the report sets the online SR beside the offline proxies.
11. The confirmation verifier (`confirm.py`): its table from `full` runs of the finished five
    models, `confirm.onnx` and the thresholds `confirm` / `confirm_reapproach` calibrated on the
    calibration part (no harm to SR and Zone-SR).

Val and test splits are never read.
"""

from __future__ import annotations

import platform
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, hgb, sweeps
from .bundle import code_revision, model_entry, publish, write_json, write_manifest
from .tables import REPO_ROOT, DataArgs, Tables, calibration_mask, clean, compute_tables

CALIBRATION_FRACTION = 0.2
PRE_GATE_WEIGHTS = {0: 2.5, 1: 1.0, 2: 1.2}  # teacher class keep / positive correction / ambiguous
RANKER_WEIGHTS = {0: 4.0, 1: 2.0, 2: 0.5}  # exact object / within 20 m / negative
TERMINAL_WEIGHTS = {0: 6.0, 1: 9.0, 2: 0.7, 3: 0.4}  # rescue / hurt / no-rescue / unneeded-safe
QUICK_SELECTOR_EPOCHS = 2
MODEL_FILES = {
    "selector": "selector.onnx",
    "pre_gate": "pre_gate.onnx",
    "pre_ranker": "pre_ranker.onnx",
    "boundary_gate": "boundary_gate.onnx",
    "terminal": "terminal.onnx",
}


SELECTOR_EXTRA_INSTALL = "pip install './python/training[selector]'"


class MissingExtra(RuntimeError):
    """An optional dependency of the step asked for is not installed (the CLI: exit 1)."""


def require_selector_extra() -> None:
    """Refuses, before any work, when the candidate selector cannot be trained here.

    The selector needs torch and onnxscript (the ``selector`` extra); everything else in the
    package runs without them. ``fit`` checks first because a bundle without a selector would
    be a different runtime: the boundary correction picks its anchor from the selector's
    scores, so without one it never acts.

    >>> import sys
    >>> real = sys.modules.get("torch")
    >>> sys.modules["torch"] = None  # as if torch were not installed
    >>> try:
    ...     require_selector_extra()
    ... except MissingExtra as e:
    ...     print(e)
    the candidate selector needs torch and onnxscript (missing: torch); install the selector extra: pip install './python/training[selector]'
    >>> if real is None:
    ...     del sys.modules["torch"]
    ... else:
    ...     sys.modules["torch"] = real
    """
    missing = []
    for module in ("torch", "onnxscript"):
        try:
            __import__(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise MissingExtra(
            f"the candidate selector needs torch and onnxscript (missing: {', '.join(missing)}); "
            f"install the selector extra: {SELECTOR_EXTRA_INSTALL}"
        )


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _weights(labels: np.ndarray, table: dict) -> np.ndarray:
    return np.array([table[int(c)] for c in labels], dtype=np.float64)


def _counts(values: np.ndarray, names: dict) -> dict:
    return {name: int((values == k).sum()) for k, name in names.items()}


def versions() -> dict:
    import onnx
    import onnxruntime
    import skl2onnx
    import sklearn

    v = {
        "raco_training": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "sklearn": sklearn.__version__,
        "skl2onnx": skl2onnx.__version__,
        "onnx": onnx.__version__,
        "onnxruntime": onnxruntime.__version__,
    }
    try:
        import onnxscript
        import torch

        v["torch"] = torch.__version__
        v["onnxscript"] = onnxscript.__version__
    except ImportError:
        pass
    return v


TEACHER = {0: "keep", 1: "positive_correction", 2: "ambiguous"}
RANKER = {0: "exact_object", 1: "within_20m", 2: "negative"}
OUTCOME = {0: "rescue", 1: "hurt", 2: "no_rescue", 3: "unneeded_safe"}


def fit_selector(a: Tables, cal: np.ndarray, folder: Path, seed: int, quick: bool) -> dict:
    from . import selector as sel

    cfg = sel.SelectorConfig()
    if quick:
        cfg = replace(cfg, epochs=QUICK_SELECTOR_EPOCHS)
    tok, mask, target = a["selector"], a["selector_mask"].astype(bool), a["selector_target"]
    feats = a.features["selector"]
    t0 = time.time()
    model, info = sel.train(tok[~cal], mask[~cal], target[~cal], feats, seed, cfg)
    log(f"selector: {info['parameters']} parameters, trained in {time.time() - t0:.1f} s")
    path = sel.export(model, tok[cal][:2], mask[cal][:2], folder / MODEL_FILES["selector"])
    par = sel.parity(model, path, tok[cal], mask[cal])

    # Calibration-part accuracy, against the plain "highest sim" rule as a reference.
    s = sel.onnx_scores(path, tok[cal], mask[cal])
    pred = sel.top1(s, mask[cal])
    by_sim = sel.top1(tok[cal][:, :, feats.index("sim")], mask[cal])
    tc = target[cal]
    present = tc >= 0
    # Whether the picked anchor lies within 20 m of the target: the ranker class of the same
    # anchor (tokens and ranker rows list the anchors in the same order).
    ok20 = _anchor_within_20m(a, np.flatnonzero(cal))

    def acc(p):
        return {
            "top1_target_present": float((p[present] == tc[present]).mean()) if present.any() else 0.0,
            "top1_all": float((p == tc).mean()) if tc.size else 0.0,
            "pick_within_20m": float(np.mean([ok20[i][p[i]] for i in range(p.size)])) if p.size else 0.0,
        }

    info.update(
        {
            "calibration_episodes": int(cal.sum()),
            "calibration_target_present": int(present.sum()),
            "calibration": acc(pred),
            "calibration_highest_sim": acc(by_sim),
            "parity": par,
        }
    )
    log(
        "selector: calibration top-1 {:.3f} (highest sim {:.3f}) on {} episodes with the target among the anchors".format(
            info["calibration"]["top1_target_present"], info["calibration_highest_sim"]["top1_target_present"], int(present.sum())
        )
    )
    return info


def _anchor_within_20m(a: Tables, episodes: np.ndarray) -> list[np.ndarray]:
    group, cls = a["ranker_group"], a["ranker_class"]
    k = a["selector_mask"].shape[1]
    out = []
    for e in episodes:
        c = cls[group == e]
        v = np.zeros(k, dtype=bool)
        v[: c.size] = c <= 1
        out.append(v)
    return out


def fit_pre_stage(a: Tables, cal: np.ndarray, folder: Path) -> dict:
    n = a.n_episodes
    teacher = a["teacher_class"]
    # Gate: one row per episode, y_pre = positive correction.
    xg = clean(a["pre_gate"])
    gate = hgb.fit(hgb.pre_gate_model(), xg[~cal], teacher[~cal] == 1, _weights(teacher[~cal], PRE_GATE_WEIGHTS))
    gpath = hgb.export(gate, xg.shape[1], folder / MODEL_FILES["pre_gate"], "raco_pre_gate")
    # Ranker: rows of the fit part's positive-correction episodes; positive = within 20 m.
    xr = clean(a["pre_ranker"])
    group, cls = a["ranker_group"], a["ranker_class"]
    row_cal = cal[group]
    fit_rows = ~row_cal & (teacher[group] == 1)
    ranker = hgb.fit(hgb.pre_ranker_model(), xr[fit_rows], cls[fit_rows] <= 1, _weights(cls[fit_rows], RANKER_WEIGHTS))
    rpath = hgb.export(ranker, xr.shape[1], folder / MODEL_FILES["pre_ranker"], "raco_pre_ranker")
    parity = {
        "pre_gate": hgb.parity(gate, gpath, xg[cal], "pre_gate"),
        "pre_ranker": hgb.parity(ranker, rpath, xr[row_cal], "pre_ranker"),
    }

    # Sweep on the calibration part with the ONNX outputs, as the runtime sees them.
    cal_idx = np.flatnonzero(cal)
    local = np.full(n, -1)
    local[cal_idx] = np.arange(cal_idx.size)
    rho = hgb.onnx_proba(gpath, xg[cal])
    u = hgb.onnx_proba(rpath, xr[row_cal])
    d_goal = a["pre_ranker"][row_cal][:, a.features["pre_ranker"].index("d_goal_m")]
    summary = sweeps.pre_episode_summary(u, local[group[row_cal]], cal_idx.size, d_goal, cls[row_cal] <= 1)
    s0 = a["s0"][cal]
    sweep = sweeps.pre_stage_sweep(rho, summary, s0)
    paper = sweeps.pre_stage_point(rho, summary, s0, 0.55, 0.05, 0.0)
    c = sweep["chosen"]
    log(
        f"pre-stage: τρ {c['pre_gate']}, τu {c['pre_rank']}, τΔ {c['pre_margin']}: {c['accepted']} accepted, "
        f"{c['proxy_rescues']} proxy rescues, {c['proxy_hurts']} proxy hurts, proxy SR {c['proxy_success_rate']:.3f} "
        f"(base {sweep['base']['proxy_success_rate']:.3f}), no-harm {c['no_harm']:.4f}"
    )
    return {
        "thresholds": sweep["thresholds"],
        "sweep_inputs": (rho, summary, s0),
        "report": {
            "gate_training_rows": int((~cal).sum()),
            "gate_training_positives": int((teacher[~cal] == 1).sum()),
            "ranker_training_rows": int(fit_rows.sum()),
            "ranker_training_classes": _counts(cls[fit_rows], RANKER),
            "calibration_episodes": int(cal.sum()),
            "sweep": sweep,
            "paper_thresholds_on_calibration": paper,
            "parity": parity,
        },
        "parity": parity,
    }


def fit_boundary(b: Tables, cal: np.ndarray, folder: Path) -> dict:
    x = b["boundary_gate"].astype(np.float32)  # NaN (none expected) goes to the median imputer
    y = b["y_boundary"]
    model = hgb.fit(hgb.boundary_gate_model(), x[~cal], y[~cal], np.ones(int((~cal).sum())))
    path = hgb.export(model, x.shape[1], folder / MODEL_FILES["boundary_gate"], "raco_boundary_gate")
    parity = hgb.parity(model, path, x[cal], "boundary_gate")
    p = hgb.onnx_proba(path, x[cal])
    sweep = sweeps.boundary_sweep(p, y[cal], b["s0"][cal])
    c = sweep["chosen"]
    log(
        f"boundary: τB {c['threshold']:.10f}: {c['flagged']} flagged, precision {c['precision']:.4f}, "
        f"no-harm {c['no_harm']:.4f}, coverage {c['coverage']:.4f}"
        + (f" [FALLBACK: {sweep['fallback']}]" if sweep["fallback"] else "")
    )
    return {
        "threshold": sweep["threshold"],
        "report": {
            "model": "Pipeline(SimpleImputer(median), HistGradientBoostingClassifier)",
            "training_rows": int((~cal).sum()),
            "training_positives": int(y[~cal].sum()),
            "sweep": sweep,
            "parity": parity,
        },
        "parity": parity,
    }


def fit_terminal(b: Tables, cal: np.ndarray, folder: Path) -> dict:
    x = clean(b["terminal"])
    group, outcome = b["terminal_group"], b["terminal_outcome"]
    if x.shape[0] == 0:
        raise ValueError(f"{b.folder}: no terminal rows (was the partial bundle loaded?)")
    row_cal = cal[group]
    model = hgb.fit(hgb.terminal_model(), x[~row_cal], outcome[~row_cal] == 0, _weights(outcome[~row_cal], TERMINAL_WEIGHTS))
    path = hgb.export(model, x.shape[1], folder / MODEL_FILES["terminal"], "raco_terminal")
    parity = hgb.parity(model, path, x[row_cal], "terminal")
    p = hgb.onnx_proba(path, x[row_cal])
    alpha = x[row_cal][:, b.features["terminal"].index("alpha")]
    ch = sweeps.terminal_choices(p, group[row_cal], alpha, outcome[row_cal], n_episodes=int(cal.sum()))
    sweep = sweeps.terminal_sweep(ch)
    c = sweep["chosen"]
    log(
        f"terminal: τT {c['terminal_prob']}: {c['applied']} of {c['eligible']} eligible applied "
        f"({c['application_rate']:.3f} of {c['episodes']} episodes), "
        f"{c['rescues']} rescues, {c['hurts']} hurts, no-harm {c['no_harm']:.4f}"
        + (f" [FALLBACK: {sweep['fallback']}]" if sweep["fallback"] else "")
    )
    return {
        "threshold": sweep["threshold"],
        "report": {
            "training_rows": int((~row_cal).sum()),
            "training_episodes": int(np.unique(group[~row_cal]).size),
            "training_outcomes": _counts(outcome[~row_cal], OUTCOME),
            "calibration_rows": int(row_cal.sum()),
            "sweep": sweep,
            "parity": parity,
        },
        "parity": parity,
    }


def _label_summary(t: Tables, cal: np.ndarray) -> dict:
    def part(m):
        rows = m[t["ranker_group"]]
        trow = m[t["terminal_group"]]
        return {
            "episodes": int(m.sum()),
            "teacher_class": _counts(t["teacher_class"][m], TEACHER),
            "y_boundary_positive": int(t["y_boundary"][m].sum()),
            "ranker_rows": _counts(t["ranker_class"][rows], RANKER),
            "selector_target_present": int((t["selector_target"][m] >= 0).sum()),
            "terminal_rows": _counts(t["terminal_outcome"][trow], OUTCOME),
        }

    return {"fit": part(~cal), "calibration": part(cal)}


def fit(
    out: Path,
    data: DataArgs,
    seed: int = 17,
    work: Path | None = None,
    quick: bool = False,
    backbone: Any = None,
) -> dict:
    """Trains the bundle for ``data``'s backbone (``backbone``, when given, replaces it: a
    Python object following ``raco_py.Backbone``, ``"replay:FILE"`` or ``"simulated"``)."""
    if backbone is not None:
        data = replace(data, backbone=backbone)
    require_selector_extra()
    out = Path(out)
    own_work = work is None
    work = Path(tempfile.mkdtemp(prefix="raco-training-")) if own_work else Path(work)
    work.mkdir(parents=True, exist_ok=True)
    # The bundle is assembled beside OUT and moved into place only when complete.
    staging = out.with_name(out.name + ".partial")
    try:
        return _fit(out, staging, data, seed, work, quick)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        if own_work:
            shutil.rmtree(work, ignore_errors=True)


def _fresh(folder: Path) -> Path:
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    return folder


def _fit(out: Path, staging: Path, data: DataArgs, seed: int, work: Path, quick: bool) -> dict:
    t_start = time.time()
    # 1. Stage-A tables.
    a = compute_tables(data, None)
    # 2. Calibration part.
    cal = calibration_mask(a.episode_ids, seed, CALIBRATION_FRACTION)
    log(f"train_seen: {a.n_episodes} episodes, {int(cal.sum())} calibration, {int((~cal).sum())} fit")
    if cal.sum() == 0 or (~cal).sum() == 0:
        raise ValueError(f"train_seen has {a.n_episodes} episodes: too few for a calibration part")
    if not any(f.startswith("txt_") for f in a.features["selector"]):
        # Real CityNav has no per-object image features: the selector's tokens are then geometry
        # only, with no text feature to cross-attend, and the bundle's schema would not match.
        raise ValueError(
            f"{a.meta.get('data', data.data)}: the dataset has no image features "
            "(lguvi_synth/object_appearance.json), which the candidate selector needs; "
            "see docs/tasks/real-citynav.md"
        )

    # The backbone every later table is flown with, recorded in every manifest (the partial
    # ones included: the runtime checks each against the backbone it flies).
    backbone = a.meta.get("backbone_identity")
    if not backbone:
        raise ValueError("raco_py did not report the backbone's identity (meta.backbone_identity)")
    partial = _fresh(work / "partial")
    revision = code_revision(REPO_ROOT)
    lib = versions()
    # 3. Selector, 4.–5. pre-stage.
    selector = fit_selector(a, cal, partial, seed, quick)
    pre = fit_pre_stage(a, cal, partial)
    thresholds = dict(pre["thresholds"])
    # 6. Partial bundle and Stage-B tables.
    k = a["selector_mask"].shape[1]
    models = {
        "selector": model_entry(partial, MODEL_FILES["selector"], "token_scorer", a.features["selector"], max_candidates=k),
        "pre_gate": model_entry(partial, MODEL_FILES["pre_gate"], "classifier", a.features["pre_gate"]),
        "pre_ranker": model_entry(partial, MODEL_FILES["pre_ranker"], "classifier", a.features["pre_ranker"]),
    }
    provenance = {
        "data_hash": a.meta.get("data_hash"),
        "data": a.meta.get("data"),
        "seed": seed,
        "sim_seed": data.sim_seed,
        "code_revision": revision,
        "created_by": "python -m raco_training fit (partial: selector + pre-stage)",
    }
    # 5b. The proxy (an accepted anchor within 20 m of the target is a success) assumes Stage 2
    # finishes the job from a good handoff. Measure instead: with thresholds that accept every
    # admissible a*, `pre-only` runs give each calibration episode's real outcome when accepted,
    # and the sweep is repeated on those outcomes (the choice used), the proxy kept in the report.
    probe = _fresh(work / "probe")
    for name in ("selector", "pre_gate", "pre_ranker"):
        shutil.copyfile(partial / MODEL_FILES[name], probe / MODEL_FILES[name])
    # All three at 0 accept everything: ρ and u are probabilities, and the margin u1 − u2 of the
    # ranker's two best anchors is never negative (the runtime refuses thresholds outside [0, 1]).
    write_manifest(probe, models, {"pre_gate": 0.0, "pre_rank": 0.0, "pre_margin": 0.0}, provenance, backbone)
    pr = compute_tables(data, probe, "pre-only")
    rho, summary, s0_cal = pre["sweep_inputs"]
    measured = dict(summary, ok_top=pr["s0"][cal].astype(bool))
    online_sweep = sweeps.pre_stage_sweep(rho, measured, s0_cal)
    pre["report"]["proxy_sweep"] = pre["report"].pop("sweep")
    pre["report"]["sweep"] = online_sweep
    pre["report"]["sweep_outcome"] = "measured: pre-only runs accepting every admissible anchor"
    thresholds = dict(online_sweep["thresholds"])
    c = online_sweep["chosen"]
    log(
        f"pre-stage (measured outcomes): τρ {c['pre_gate']}, τu {c['pre_rank']}, τΔ {c['pre_margin']}: "
        f"{c['accepted']} accepted, {c['proxy_rescues']} rescues, {c['proxy_hurts']} hurts, "
        f"SR {c['proxy_success_rate']:.3f}, no-harm {c['no_harm']:.4f}"
    )
    write_manifest(partial, models, thresholds, provenance, backbone)
    b = compute_tables(data, partial, "pre-only")
    if b.episode_ids != a.episode_ids:
        raise ValueError(f"{b.folder}: the Stage-B episodes differ from Stage A")
    # Features computed before Stage 1 cannot depend on what the pre-stage then does.
    for name in ("pre_gate", "pre_ranker"):
        if not np.array_equal(a[name], b[name]):
            raise ValueError(f"{b.folder}: the {name} features changed with the partial bundle")

    # 7. Boundary gate, into the staging folder.
    _fresh(staging)
    for name in ("selector", "pre_gate", "pre_ranker"):
        shutil.copyfile(partial / MODEL_FILES[name], staging / MODEL_FILES[name])
    boundary = fit_boundary(b, cal, staging)

    # 8. Stage-C tables from pre+boundary runs, then the terminal scorer.
    partial_c = _fresh(work / "partial_c")
    for name in ("selector", "pre_gate", "pre_ranker", "boundary_gate"):
        shutil.copyfile(staging / MODEL_FILES[name], partial_c / MODEL_FILES[name])
    models_c = dict(models)
    models_c["boundary_gate"] = model_entry(partial_c, MODEL_FILES["boundary_gate"], "classifier", b.features["boundary_gate"])
    write_manifest(partial_c, models_c, {**thresholds, "boundary_gate": boundary["threshold"]}, provenance, backbone)
    c_tables = compute_tables(data, partial_c, "pre+boundary")
    if c_tables.episode_ids != a.episode_ids:
        raise ValueError(f"{c_tables.folder}: the Stage-C episodes differ from Stage A")
    terminal = fit_terminal(c_tables, cal, staging)
    thresholds.update(
        {
            "boundary_gate": boundary["threshold"],
            "terminal_prob": terminal["threshold"],
            "terminal_score": 0.0,
        }
    )

    # 9. The bundle.
    models["boundary_gate"] = model_entry(staging, MODEL_FILES["boundary_gate"], "classifier", b.features["boundary_gate"])
    models["terminal"] = model_entry(staging, MODEL_FILES["terminal"], "classifier", c_tables.features["terminal"])
    models = {name: models[name] for name in ("pre_gate", "pre_ranker", "boundary_gate", "terminal", "selector")}
    parity = {
        "pre_gate": pre["parity"]["pre_gate"],
        "pre_ranker": pre["parity"]["pre_ranker"],
        "boundary_gate": boundary["parity"],
        "terminal": terminal["parity"],
        "selector": selector["parity"]["max_abs_diff_probabilities"],
    }
    calibration = {
        "pre_stage": pre["report"]["sweep"]["chosen"],
        "boundary_gate": boundary["report"]["sweep"]["chosen"],
        "terminal": terminal["report"]["sweep"]["chosen"],
        "fallbacks": {
            k: v
            for k, v in {
                "pre_stage": pre["report"]["sweep"]["fallback"],
                "boundary_gate": boundary["report"]["sweep"]["fallback"],
                "terminal": terminal["report"]["sweep"]["fallback"],
            }.items()
            if v
        },
    }
    rows = {
        "selector_episodes": selector["train_episodes"],
        "pre_gate": pre["report"]["gate_training_rows"],
        "pre_ranker": pre["report"]["ranker_training_rows"],
        "boundary_gate": boundary["report"]["training_rows"],
        "terminal": terminal["report"]["training_rows"],
        "calibration_episodes": int(cal.sum()),
    }
    provenance = {
        "data_hash": a.meta.get("data_hash"),
        "data": a.meta.get("data"),
        "split": "train_seen",
        "backbone": a.meta.get("backbone"),
        "seed": seed,
        "sim_seed": data.sim_seed,
        "quick": quick,
        "code_revision": revision,
        "created_by": "python -m raco_training fit",
        "versions": lib,
        "calibration": calibration,
        "training_rows": rows,
        "parity_max_abs_diff": parity,
    }
    report = {
        "format": "raco-training-report/1",
        "provenance": {k: v for k, v in provenance.items() if k not in ("calibration", "training_rows", "parity_max_abs_diff")},
        "thresholds": thresholds,
        "labels": {
            "stage_a": _label_summary(a, cal),
            "stage_b": _label_summary(b, cal),
            "stage_c": _label_summary(c_tables, cal),
        },
        "selector": selector,
        "pre_stage": pre["report"],
        "boundary_gate": boundary["report"],
        "terminal": terminal["report"],
        "training_rows": rows,
        "parity_max_abs_diff": parity,
    }
    write_manifest(staging, models, thresholds, provenance, backbone)
    # 10. Online check on the calibration episodes (report only; the bundle is final).
    from .online import online_check

    cal_ids = {eid for eid, c in zip(a.episode_ids, cal) if c}
    online = online_check(staging, data, cal_ids)
    report["online_check_calibration"] = online
    log(
        f"online on {online['episodes']} calibration episodes: base SR {online['base_sr']:.3f}; "
        + ", ".join(
            f"{v} {r['sr']:.3f} (+{r['rescued']}/-{r['hurt']})" for v, r in online["variants"].items()
        )
    )
    write_json(staging / "training_report.json", report)
    # 11. The confirmation verifier (issue 16) on `full` runs of the finished five models.
    from .confirm import fit_confirm

    report["confirm"] = fit_confirm(staging, data, seed, work / "confirm")
    publish(staging, out)
    log(f"wrote {out} in {time.time() - t_start:.1f} s; parity (max |ONNX − original|): "
        + ", ".join(f"{k} {v:.2g}" for k, v in parity.items()))
    return report
