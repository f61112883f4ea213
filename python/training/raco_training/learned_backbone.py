"""The learned two-stage backbone: `python -m raco_training train-backbone --out DIR`.

Stage 1 is a goal predictor over the object map (CityNav's map-based goal predictor with the map
as objects: a score per object and an offset from it); Stage 2 a local pointer policy trained by
behaviour cloning toward the Train Seen human flights' stop points (the markers) from the handoff (a score for STOP, a
free MOVE and each visible object, with an offset from the chosen token). The feature tables come
from raco_py (`learned_stage1_table`, `learned_stage2_table`: the runtime's own functions,
crates/raco-runtime/src/learned.rs), so training and flying read the same features. Both models
are exported to ONNX as token policies and checked against torch with ONNX Runtime.

Honesty: only Train Seen is read. Its episodes are split by a hash of their id into a fit part and
a hold-out part; the hold-out chooses the epoch (its own loss) and reports accuracies. The
architecture and every hyperparameter below were fixed before any val/test episode was flown with
this backbone (docs/tasks/learned-backbone.md); `backbone.json` carries the hash of the models.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

FORMAT = "raco-learned-backbone/1"
TEXT_DIM = 256
OFFSET_SCALE_M = 50.0
S2_FIXED = 19
MASKED_SCORE = -1.0e4
GOAL_TOLERANCE_M = 5.0
COARSE_STEP_M = 50.0
MAX_ACTIONS = 20


@dataclass(frozen=True)
class BackboneConfig:
    """Fixed a priori (not tuned on any split but the Train Seen hold-out's own loss, which picks
    the epoch)."""

    name: str = "learned-hett"
    hidden: int = 96
    lr: float = 2e-3
    weight_decay: float = 1e-4
    max_epochs: int = 12
    patience: int = 3
    batch_stage1: int = 32
    batch_stage2: int = 256
    offset_weight: float = 1.0
    holdout_share: float = 0.1
    max_visible: int = 40
    # The per-object observation noise (norm of the noise vector on a unit image feature): the
    # simulated backbone's seen-map value (obs_noise[0] of sim_hett_camera.toml and sim_hett.toml, "free"), so both
    # backbones that look see through the same perception noise.
    obs_noise: float = 0.25
    # Handoffs for behaviour cloning: Stage 1's own g0 on each fit episode, and the teacher's
    # stop point displaced by an isotropic Gaussian of this σ (metres) per axis, so the policy
    # also learns from handoffs Stage 1 reaches on episodes it gets less right than its own
    # fit episodes.
    handoff_sigma_m: float = 25.0
    max_teacher_steps: int = 8
    seed: int = 0


def _torch():
    import torch

    return torch


def build_model(n_obj: int, mean: np.ndarray, std: np.ndarray, hidden: int):
    torch = _torch()
    nn = torch.nn

    class TokenPolicy(nn.Module):
        """Tokens [b, k, n_obj + 256] (object features then the instruction's text features),
        mask [b, k] → scores [b, k] (masked: -1e4) and offsets [b, k, 2]."""

        def __init__(self):
            super().__init__()
            self.n_obj = n_obj
            self.register_buffer("mean", torch.as_tensor(np.asarray(mean, dtype=np.float32)))
            self.register_buffer("inv_std", torch.as_tensor((1.0 / np.asarray(std, dtype=np.float64)).astype(np.float32)))
            h = hidden
            self.obj = nn.Sequential(nn.Linear(n_obj, h), nn.ReLU(), nn.Linear(h, h))
            self.txt = nn.Linear(TEXT_DIM, h)
            self.mix = nn.Sequential(nn.Linear(3 * h, h), nn.ReLU())
            self.ctx = nn.Linear(h, h)
            self.out = nn.Sequential(nn.Linear(2 * h, h), nn.ReLU(), nn.Linear(h, 3))

        def split_forward(self, obj, text, mask):
            """obj [b, k, n_obj], text [b, 256] (one per group), mask [b, k]."""
            x = (obj - self.mean) * self.inv_std
            ho = self.obj(x)
            ht = self.txt(text).unsqueeze(1).expand_as(ho)
            z = self.mix(torch.cat([ho, ht, ho * ht], dim=-1))
            m = mask.to(z.dtype).unsqueeze(-1)
            c = (z * m).sum(1) / m.sum(1).clamp(min=1.0)
            z2 = torch.cat([z, self.ctx(c).unsqueeze(1).expand_as(z)], dim=-1)
            y = self.out(z2)
            s = torch.where(mask, y[..., 0], torch.full_like(y[..., 0], MASKED_SCORE))
            return s, y[..., 1:3]

        def forward(self, tokens, mask):
            obj = tokens[:, :, : self.n_obj]
            text = tokens[:, 0, self.n_obj :]
            return self.split_forward(obj, text, mask)

    return TokenPolicy()


def _standardisation(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = rows.mean(axis=0, dtype=np.float64)
    std = rows.std(axis=0, dtype=np.float64)
    std = np.where(std > 1e-6, std, 1.0)
    return mean.astype(np.float32), std


def _holdout(episode_ids: list[str], share: float) -> np.ndarray:
    """True for hold-out episodes: sha256 of the id below `share` (deterministic, no RNG)."""
    h = [int.from_bytes(hashlib.sha256(e.encode()).digest()[:8], "big") / 2.0**64 for e in episode_ids]
    return np.asarray(h) < share


@dataclass
class Groups:
    """Token groups: rows [n_tok, w] with group g at offsets[g]:offsets[g+1], one text per group,
    a label token per group and its offset target."""

    rows: np.ndarray
    text: np.ndarray
    offsets: np.ndarray
    label: np.ndarray
    target: np.ndarray

    def take(self, idx: np.ndarray) -> "Groups":
        parts = [np.arange(self.offsets[g], self.offsets[g + 1]) for g in idx]
        lens = np.array([len(p) for p in parts], dtype=np.int64)
        offs = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
        rows = self.rows[np.concatenate(parts)] if parts else self.rows[:0]
        return Groups(rows, self.text[idx], offs, self.label[idx], self.target[idx])

    def __len__(self) -> int:
        return len(self.label)


def _batch(g: Groups, idx: np.ndarray):
    torch = _torch()
    lens = g.offsets[idx + 1] - g.offsets[idx]
    k = int(lens.max())
    w = g.rows.shape[1]
    obj = np.zeros((len(idx), k, w), dtype=np.float32)
    mask = np.zeros((len(idx), k), dtype=bool)
    for b, gi in enumerate(idx):
        n = int(lens[b])
        obj[b, :n] = g.rows[g.offsets[gi] : g.offsets[gi] + n]
        mask[b, :n] = True
    return (
        torch.from_numpy(obj),
        torch.from_numpy(np.ascontiguousarray(g.text[idx], dtype=np.float32)),
        torch.from_numpy(mask),
        torch.from_numpy(g.label[idx].astype(np.int64)),
        torch.from_numpy(g.target[idx].astype(np.float32)),
    )


def _loss(model, batch, offset_weight: float):
    torch = _torch()
    obj, text, mask, label, target = batch
    s, off = model.split_forward(obj, text, mask)
    ce = torch.nn.functional.cross_entropy(s, label, reduction="none")
    chosen = off[torch.arange(off.shape[0]), label]
    reg = torch.nn.functional.smooth_l1_loss(chosen, target, reduction="none").sum(-1)
    acc = (s.argmax(1) == label).to(torch.float32)
    return ce + offset_weight * reg, ce, acc


def _evaluate(model, g: Groups, batch: int, offset_weight: float) -> dict:
    torch = _torch()
    tot = ce_t = acc_t = 0.0
    with torch.no_grad():
        for start in range(0, len(g), batch):
            idx = np.arange(start, min(start + batch, len(g)))
            loss, ce, acc = _loss(model, _batch(g, idx), offset_weight)
            tot += float(loss.sum())
            ce_t += float(ce.sum())
            acc_t += float(acc.sum())
    n = max(len(g), 1)
    return {"loss": tot / n, "ce": ce_t / n, "top1": acc_t / n}


def fit_policy(what: str, fit: Groups, hold: Groups, cfg: BackboneConfig, batch: int, seed: int):
    """Adam on the fit groups; the epoch with the lowest hold-out loss is kept (early stopping)."""
    torch = _torch()
    torch.manual_seed(seed)
    mean, std = _standardisation(fit.rows)
    model = build_model(fit.rows.shape[1], mean, std, cfg.hidden)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = np.random.default_rng(seed)
    best, best_state, kept, history, bad = math.inf, None, 0, [], 0
    for epoch in range(cfg.max_epochs):
        model.train()
        perm = gen.permutation(len(fit))
        for start in range(0, len(fit), batch):
            loss, _, _ = _loss(model, _batch(fit, perm[start : start + batch]), cfg.offset_weight)
            opt.zero_grad(set_to_none=True)
            loss.mean().backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
        model.eval()
        h = _evaluate(model, hold, 512, cfg.offset_weight)
        history.append({k: round(v, 6) for k, v in h.items()})
        print(f"{what} epoch {epoch + 1}: hold-out loss {h['loss']:.4f}, top-1 {h['top1']:.3f}", file=sys.stderr)
        if h["loss"] < best - 1e-6:
            best, bad, kept = h["loss"], 0, epoch + 1
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            bad += 1
            if bad >= cfg.patience:
                break
    if best_state is None:
        raise ValueError(f"{what}: the hold-out loss was never finite ({history}); nothing to keep")
    model.load_state_dict(best_state)
    model.eval()
    return model, {"epochs_run": len(history), "epoch_kept": kept, "holdout_per_epoch": history,
                   "fit_groups": len(fit), "holdout_groups": len(hold)}


def predict(model, g: Groups, batch: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Argmax token index and its offset (scaled units) per group."""
    torch = _torch()
    out_i, out_o = [], []
    with torch.no_grad():
        for start in range(0, len(g), batch):
            idx = np.arange(start, min(start + batch, len(g)))
            obj, text, mask, _, _ = _batch(g, idx)
            s, off = model.split_forward(obj, text, mask)
            j = s.argmax(1)
            out_i.append(j.numpy())
            out_o.append(off[torch.arange(len(idx)), j].numpy())
    return np.concatenate(out_i), np.concatenate(out_o)


def stage1_groups(ds, episodes: list[dict]) -> tuple[Groups, np.ndarray]:
    import raco_py

    t = raco_py.learned_stage1_table(ds, "train_seen")
    offs, ids, centres = t["offsets"], t["object_ids"], t["centres"]
    label = np.zeros(len(episodes), dtype=np.int64)
    target = np.zeros((len(episodes), 2), dtype=np.float32)
    for i, e in enumerate(episodes):
        lo, hi = offs[i], offs[i + 1]
        hit = np.nonzero(ids[lo:hi] == e["object_id"])[0]
        if len(hit) != 1:
            raise ValueError(f"train_seen episode {e['episode_id']}: its target is not one object of its map")
        label[i] = hit[0]
        target[i] = (np.asarray(e["target_xyz"][:2]) - centres[lo + hit[0]]) / OFFSET_SCALE_M
    return Groups(t["objects"], t["text"], offs, label, target), centres


def _rot(v: np.ndarray, yaw: float) -> np.ndarray:
    """Map frame → body frame."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])


def teacher_states(episodes, idx, handoffs, goals, markers, cfg: BackboneConfig):
    """States along the teacher's straight coarse steps from each handoff to the human's stop
    point (≤ 50 m per step, as the executor's coarse step); rows for learned_stage2_table."""
    states, meta = [], []
    for r, i in enumerate(idx):
        e = episodes[i]
        m = markers[i]
        start = np.asarray(e["start_xyz"][:2])
        pos = np.asarray(handoffs[r], dtype=np.float64)
        d0 = pos - start
        yaw = math.atan2(d0[1], d0[0]) if np.hypot(*d0) > 1e-6 else float(e["start_yaw_rad"])
        left = max(1, MAX_ACTIONS - int(math.ceil(np.hypot(*d0) / COARSE_STEP_M)))
        for step in range(cfg.max_teacher_steps):
            states.append([i, pos[0], pos[1], yaw, goals[r][0], goals[r][1], step, left])
            meta.append((i, pos.copy(), yaw, m))
            d = m - pos
            dist = float(np.hypot(*d))
            if dist <= GOAL_TOLERANCE_M or left <= 1:
                break
            move = d * min(1.0, COARSE_STEP_M / dist)
            pos = pos + move
            yaw = math.atan2(move[1], move[0])
            left -= 1
    return np.asarray(states, dtype=np.float64), meta


def stage2_groups(ds, episodes, states, meta, cfg: BackboneConfig) -> Groups:
    import raco_py

    t = raco_py.learned_stage2_table(ds, "train_seen", states, max_visible=cfg.max_visible, obs_noise=cfg.obs_noise, seed=cfg.seed)
    offs, ids, refs = t["offsets"], t["object_ids"], t["refs"]
    label = np.zeros(len(meta), dtype=np.int64)
    target = np.zeros((len(meta), 2), dtype=np.float32)
    for g, (i, pos, yaw, m) in enumerate(meta):
        d = m - pos
        dist = float(np.hypot(*d))
        if dist <= GOAL_TOLERANCE_M:
            label[g] = 0
            continue
        lo, hi = offs[g], offs[g + 1]
        hit = np.nonzero(ids[lo:hi] == episodes[i]["object_id"])[0]
        if len(hit):
            j = int(hit[0])
            label[g] = j
            target[g] = _rot(m - refs[lo + j], yaw) / OFFSET_SCALE_M
        else:
            label[g] = 1
            target[g] = _rot(d * min(1.0, COARSE_STEP_M / dist), yaw) / OFFSET_SCALE_M
    return Groups(t["tokens"], t["text"], offs, label, target)


def export(model, g: Groups, path: Path) -> None:
    from torch.export import Dim

    from .selector import _quiet_exporter, strip_debug_metadata

    torch = _torch()
    obj, text, mask, _, _ = _batch(g, np.arange(min(4, len(g))))
    tokens = torch.cat([obj, text.unsqueeze(1).expand(-1, obj.shape[1], -1)], dim=-1)
    batch = Dim("batch", min=1, max=4096)
    k = Dim("k", min=1, max=8192)
    with _quiet_exporter():
        torch.onnx.export(
            model,
            (tokens, mask),
            str(path),
            dynamo=True,
            input_names=["tokens", "mask"],
            output_names=["scores", "offsets"],
            dynamic_shapes={"tokens": {0: batch, 1: k}, "mask": {0: batch, 1: k}},
            opset_version=18,
            external_data=False,
            verbose=False,
        )
    strip_debug_metadata(path)


def parity(model, g: Groups, path: Path, n: int = 64) -> float:
    """Max |ONNX Runtime − torch| over the scores and offsets of `n` single groups (b = 1, as the
    runtime calls the models)."""
    import onnxruntime

    torch = _torch()
    opts = onnxruntime.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_BASIC  # as the runtime
    sess = onnxruntime.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    worst = 0.0
    for gi in range(min(n, len(g))):
        obj, text, mask, _, _ = _batch(g, np.array([gi]))
        tokens = torch.cat([obj, text.unsqueeze(1).expand(-1, obj.shape[1], -1)], dim=-1)
        with torch.no_grad():
            s, off = model(tokens, mask)
        got_s, got_o = sess.run(["scores", "offsets"], {"tokens": tokens.numpy(), "mask": mask.numpy()})
        worst = max(worst, float(np.abs(got_s - s.numpy()).max()), float(np.abs(got_o - off.numpy()).max()))
    return worst


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def train(out: Path, ds, cfg: BackboneConfig = BackboneConfig(), quick: bool = False) -> dict:
    """Trains both stages on Train Seen of `ds` and writes `out/{backbone.json, stage1.onnx,
    stage2.onnx, train_log.json}`. Deterministic: the same data and config give the same bytes
    (one torch thread)."""
    torch = _torch()
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    if quick:
        cfg = BackboneConfig(**{**asdict(cfg), "max_epochs": 2, "hidden": 32})
    t0 = time.time()
    episodes = ds.episodes("train_seen")
    ep_ids = [e["episode_id"] for e in episodes]
    hold = _holdout(ep_ids, cfg.holdout_share)
    fit_idx, hold_idx = np.nonzero(~hold)[0], np.nonzero(hold)[0]
    if len(fit_idx) == 0 or len(hold_idx) == 0:
        raise ValueError(f"train_seen has {len(episodes)} episodes: too few for a fit and a hold-out part")

    g1, centres = stage1_groups(ds, episodes)
    s1, info1 = fit_policy("stage1", g1.take(fit_idx), g1.take(hold_idx), cfg, cfg.batch_stage1, cfg.seed)
    t1 = time.time()

    # Stage-1 predictions on every Train Seen episode (handoffs for behaviour cloning).
    j, off = predict(s1, g1)
    g0 = centres[g1.offsets[:-1] + j] + off * OFFSET_SCALE_M
    teacher = ds.teacher_trajectories("train_seen")
    markers = np.array([np.asarray(teacher[e]["trajectory"])[-1, :2] for e in ep_ids], dtype=np.float64)
    rng = np.random.default_rng(cfg.seed + 1)
    parts = []
    for idx in (fit_idx, hold_idx):
        noisy = markers[idx] + rng.normal(0.0, cfg.handoff_sigma_m, size=(len(idx), 2))
        handoffs = np.concatenate([g0[idx], noisy])
        both = np.concatenate([idx, idx])
        states, meta = teacher_states(episodes, both, handoffs, handoffs, markers, cfg)
        parts.append(stage2_groups(ds, episodes, states, meta, cfg))
    s2, info2 = fit_policy("stage2", parts[0], parts[1], cfg, cfg.batch_stage2, cfg.seed + 2)
    t2 = time.time()

    out.mkdir(parents=True, exist_ok=True)
    export(s1, g1.take(hold_idx[:8]), out / "stage1.onnx")
    export(s2, parts[1].take(np.arange(min(8, len(parts[1])))), out / "stage2.onnx")
    par1 = parity(s1, g1.take(hold_idx), out / "stage1.onnx")
    par2 = parity(s2, parts[1], out / "stage2.onnx")
    if max(par1, par2) > 1e-3:
        raise AssertionError(f"ONNX parity: max |onnx - torch| = {max(par1, par2):.2e} > 1e-3")
    label_mix = np.bincount(np.minimum(parts[0].label, 2), minlength=3)
    config = {
        "format": FORMAT,
        "name": cfg.name,
        "appearance_dim": int(g1.rows.shape[1] - 11),
        "text_dim": TEXT_DIM,
        "max_visible": cfg.max_visible,
        "obs_noise": cfg.obs_noise,
        "stage1": {"file": "stage1.onnx", "sha256": _sha256(out / "stage1.onnx")},
        "stage2": {"file": "stage2.onnx", "sha256": _sha256(out / "stage2.onnx")},
        "training": {
            "data": ds.source,
            "data_hash": ds.data_hash,
            "split": "train_seen",
            "config": asdict(cfg),
            "quick": quick,
            "episodes": {"fit": int(len(fit_idx)), "holdout": int(len(hold_idx))},
            "stage1": info1,
            "stage2": {**info2, "label_mix_fit": {"stop": int(label_mix[0]), "move": int(label_mix[1]), "object": int(label_mix[2])}},
            "onnx_parity_max_abs_diff": {"stage1": par1, "stage2": par2},
            "torch": torch.__version__,
        },
    }
    text = json.dumps(config, indent=2, sort_keys=True) + "\n"
    tmp = out / "backbone.json.tmp"
    tmp.write_text(text)
    tmp.replace(out / "backbone.json")
    log = {"seconds": {"stage1": round(t1 - t0, 1), "stage2": round(t2 - t1, 1), "total": round(time.time() - t0, 1)},
           "backbone_json_sha256": hashlib.sha256(text.encode()).hexdigest()}
    (out / "train_log.json").write_text(json.dumps(log, indent=2) + "\n")
    return config

