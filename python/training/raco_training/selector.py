"""The candidate selector (paper S1.5): scores the runtime anchors of an episode from their
tokens, giving the `lg_uvi_choice_scores` the boundary picker ranks.

Architecture, with the dimensions shrunk for 32-d appearance vectors: per-token standardisation
(statistics of the fit part, stored in the model so the runtime feeds raw tokens), a Linear
projection to 128, a 2-layer Transformer encoder (4 heads, feed-forward 256) over the real
anchors, text cross-attention (every candidate state attends to the projected text feature,
with a residual), and an MLP head, one score per candidate; padded positions score −1e9.

Needs torch (the `selector` extra); nothing else in the package imports this module eagerly.
Training and scoring run on one CPU thread: torch's float sums change with the thread count,
which would make the bundle depend on the machine (one thread is about as fast here).
"""

from __future__ import annotations

import logging
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

MASKED_SCORE = -1e9
MAX_CANDIDATES = 32
PARITY_TOL = 1e-5
TYPE_COLUMNS = ("is_building", "is_car", "is_ground", "is_parking")
TYPE_WEIGHTS = (1.5, 2.2, 1.0, 1.0)  # paper S1.5, type-balanced cross-entropy


@dataclass(frozen=True)
class SelectorConfig:
    d_model: int = 128
    heads: int = 4
    ff: int = 256
    layers: int = 2
    dropout: float = 0.35
    batch_size: int = 16
    epochs: int = 8
    lr: float = 2e-4
    weight_decay: float = 1e-4
    hard_weight: float = 0.35
    hard_margin: float = 0.25
    topk_weight: float = 0.25
    topk: int = 5
    topk_margin: float = 0.12
    grad_clip: float = 1.0


class CandidateSelector(nn.Module):
    def __init__(self, n_token: int, text_index: list[int], mean: np.ndarray, std: np.ndarray, cfg: SelectorConfig):
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(np.asarray(mean, dtype=np.float32)))
        self.register_buffer("inv_std", torch.as_tensor((1.0 / np.asarray(std, dtype=np.float64)).astype(np.float32)))
        self.register_buffer("text_index", torch.as_tensor(np.asarray(text_index, dtype=np.int64)))
        d = cfg.d_model
        self.proj = nn.Linear(n_token, d)
        layer = nn.TransformerEncoderLayer(d, cfg.heads, cfg.ff, cfg.dropout, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.text_proj = nn.Linear(len(text_index), d)
        self.cross = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.cross_drop = nn.Dropout(cfg.dropout)
        self.cross_norm = nn.LayerNorm(d)
        self.head = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(d, 1))

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x = (tokens - self.mean) * self.inv_std
        h = self.encoder(self.proj(x), src_key_padding_mask=torch.logical_not(mask))
        # The text feature is the same in every token of an episode; token 0 is always real.
        text = torch.index_select(x[:, 0, :], 1, self.text_index)
        kv = self.text_proj(text).unsqueeze(1)
        c, _ = self.cross(h, kv, kv, need_weights=False)
        h = self.cross_norm(h + self.cross_drop(c))
        s = self.head(h).squeeze(-1)
        # Centre over the real candidates: the loss is blind to a common offset, which would
        # otherwise drift and make the float32 scores (and their ONNX rounding) large.
        m = mask.to(s.dtype)
        s = s - (s * m).sum(1, keepdim=True) / m.sum(1, keepdim=True).clamp(min=1.0)
        return torch.where(mask, s, torch.full_like(s, MASKED_SCORE))


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def selector_loss(scores: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, weight: torch.Tensor, cfg: SelectorConfig) -> torch.Tensor:
    """CE over the real candidates + 0.35 · hard-negative margin + 0.25 · top-k margin."""
    ce = nn.functional.cross_entropy(scores, target, reduction="none")
    ce = (weight * ce).sum() / weight.sum()
    rows = torch.arange(scores.shape[0])
    s_t = scores[rows, target]
    is_neg = mask.clone()
    is_neg[rows, target] = False
    neg = torch.where(is_neg, scores, torch.full_like(scores, MASKED_SCORE))
    hard = torch.relu(cfg.hard_margin - (s_t - neg.max(dim=1).values))
    hard = torch.where(is_neg.any(dim=1), hard, torch.zeros_like(hard)).mean()
    k = min(cfg.topk, scores.shape[1])
    top, _ = neg.topk(k, dim=1)
    valid = top > MASKED_SCORE / 2
    tk = torch.relu(cfg.topk_margin - (s_t[:, None] - top)) * valid
    tk = (tk.sum(1) / valid.sum(1).clamp(min=1)).mean()
    return ce + cfg.hard_weight * hard + cfg.topk_weight * tk


def standardisation(tokens: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    real = tokens[mask.astype(bool)].astype(np.float64)
    mean = real.mean(0)
    std = real.std(0)
    # Near-constant columns are left unscaled rather than blown up by a tiny std.
    std = np.where(std > 1e-2, std, 1.0)
    return mean.astype(np.float32), std.astype(np.float32)


class _one_thread:
    """torch on one intra-op thread inside the block (restored afterwards)."""

    def __enter__(self):
        self.saved = torch.get_num_threads()
        torch.set_num_threads(1)

    def __exit__(self, *exc):
        torch.set_num_threads(self.saved)


def train(
    tokens: np.ndarray,
    mask: np.ndarray,
    target: np.ndarray,
    features: list[str],
    seed: int,
    cfg: SelectorConfig,
) -> tuple[CandidateSelector, dict]:
    """Fits on the episodes whose target is among the anchors (CPU, seeded, deterministic)."""
    with _one_thread():
        return _train(tokens, mask, target, features, seed, cfg)


def _train(tokens, mask, target, features, seed, cfg):
    keep = target >= 0
    tokens, mask, target = tokens[keep], mask[keep].astype(bool), target[keep]
    col = {f: i for i, f in enumerate(features)}
    text_index = [i for i, f in enumerate(features) if f.startswith("txt_")]
    if not text_index:
        raise ValueError("selector features have no txt_* columns")
    type_cols = [col[c] for c in TYPE_COLUMNS]
    rows = np.arange(tokens.shape[0])
    onehot = tokens[rows, target][:, type_cols]
    weight = (onehot * np.array(TYPE_WEIGHTS, dtype=np.float32)).sum(1)
    weight = np.where(weight > 0, weight, 1.0).astype(np.float32)

    torch.manual_seed(seed)
    mean, std = standardisation(tokens, mask)
    model = CandidateSelector(tokens.shape[2], text_index, mean, std, cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(seed)
    t_tok = torch.from_numpy(np.ascontiguousarray(tokens, dtype=np.float32))
    t_mask = torch.from_numpy(mask)
    t_target = torch.from_numpy(target.astype(np.int64))
    t_weight = torch.from_numpy(weight)
    n = t_tok.shape[0]
    history = []
    model.train()
    for epoch in range(cfg.epochs):
        perm = torch.randperm(n, generator=gen)
        total, batches = 0.0, 0
        for start in range(0, n, cfg.batch_size):
            b = perm[start : start + cfg.batch_size]
            loss = selector_loss(model(t_tok[b], t_mask[b]), t_target[b], t_mask[b], t_weight[b], cfg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip:
                nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            total += float(loss.detach())
            batches += 1
        history.append(round(total / max(batches, 1), 6))
        print(f"selector epoch {epoch + 1}/{cfg.epochs}: loss {history[-1]:.4f}", file=sys.stderr)
    model.eval()
    info = {
        "parameters": parameter_count(model),
        "train_episodes": int(n),
        "epochs": cfg.epochs,
        "loss_per_epoch": history,
        "config": cfg.__dict__,
    }
    return model, info


@torch.no_grad()
def scores(model: CandidateSelector, tokens: np.ndarray, mask: np.ndarray, batch: int = 256) -> np.ndarray:
    model.eval()
    with _one_thread():
        return _scores(model, tokens, mask, batch)


def _scores(model, tokens, mask, batch):
    out = []
    for s in range(0, tokens.shape[0], batch):
        t = torch.from_numpy(np.ascontiguousarray(tokens[s : s + batch], dtype=np.float32))
        m = torch.from_numpy(mask[s : s + batch].astype(bool))
        out.append(model(t, m).numpy())
    return np.concatenate(out) if out else np.zeros((0, tokens.shape[1]), dtype=np.float32)


def top1(scores_: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Argmax over the real candidates, ties to the first (the runtime's picker order)."""
    s = np.where(mask.astype(bool), scores_.astype(np.float64), -np.inf)
    return np.argmax(s, axis=1)


def export(model: CandidateSelector, example_tokens: np.ndarray, example_mask: np.ndarray, path: Path) -> Path:
    """torch.onnx (dynamo) with dynamic batch and candidate axes (k ≤ 32)."""
    from torch.export import Dim

    with _quiet_exporter():
        return _export(model, example_tokens, example_mask, path, Dim)


class _quiet_exporter:
    """The exporter logs warnings that say nothing about this model (torchvision is not
    installed, dimension names folded, constant folding skipped); keep errors only. Only the
    exporter's own warnings are silenced (by module): one raised from this package's code still
    shows, and fails the tests (pytest.ini)."""

    NAMES = ("torch.onnx", "torch.export", "onnxscript", "onnx_ir", "torch._dynamo")
    WARNING_MODULES = r"(torch|onnxscript|onnx_ir|onnx)(\.|$)"

    def __enter__(self):
        self.levels = {n: logging.getLogger(n).level for n in self.NAMES}
        for n in self.NAMES:
            logging.getLogger(n).setLevel(logging.ERROR)
        self.warnings = warnings.catch_warnings()
        self.warnings.__enter__()
        warnings.filterwarnings("ignore", module=self.WARNING_MODULES)

    def __exit__(self, *exc):
        self.warnings.__exit__(*exc)
        for n, level in self.levels.items():
            logging.getLogger(n).setLevel(level)


def _export(model, example_tokens, example_mask, path, Dim):
    model.eval()
    t = torch.from_numpy(np.ascontiguousarray(example_tokens, dtype=np.float32))
    m = torch.from_numpy(example_mask.astype(bool))
    batch = Dim("batch", min=1, max=4096)
    k = Dim("k", min=1, max=MAX_CANDIDATES)
    torch.onnx.export(
        model,
        (t, m),
        str(path),
        dynamo=True,
        input_names=["tokens", "mask"],
        output_names=["scores"],
        dynamic_shapes={"tokens": {0: batch, 1: k}, "mask": {0: batch, 1: k}},
        opset_version=18,
        external_data=False,
        verbose=False,
    )
    strip_debug_metadata(Path(path))
    return Path(path)


def strip_debug_metadata(path: Path) -> None:
    """Drops the exporter's debugging metadata (Python stack traces with file paths and line
    numbers, FX node texts, scope names), so the file's bytes depend on the model only, not on
    where the package is installed or on an edited comment."""
    import onnx

    m = onnx.load(str(path))
    g = m.graph
    for owner in [g, *g.node, *g.input, *g.output, *g.value_info, *g.initializer]:
        del owner.metadata_props[:]
    del m.metadata_props[:]
    onnx.save(m, str(path))


def onnx_scores(path: Path, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
    import onnxruntime

    opts = onnxruntime.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    # The runtime's graph optimisation level (crates/raco-runtime/src/onnx.rs): the extended
    # fusions change the selector's last bits.
    opts.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_BASIC
    sess = onnxruntime.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    return sess.run(["scores"], {"tokens": np.ascontiguousarray(tokens, dtype=np.float32), "mask": mask.astype(bool)})[0]


def _choice_probabilities(s: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Softmax over each episode's real candidates (float64): the selector's choice distribution."""
    x = np.where(mask, s.astype(np.float64), -np.inf)
    x = x - x.max(axis=1, keepdims=True)
    e = np.where(mask, np.exp(x), 0.0)
    return e / e.sum(axis=1, keepdims=True)


def parity(model: CandidateSelector, path: Path, tokens: np.ndarray, mask: np.ndarray) -> dict:
    """ONNX Runtime vs torch on padded batches and on unpadded single episodes (how the runtime
    calls it: b = 1, k = number of anchors). The check is on the selector's output as a choice:
    the softmax over each episode's candidates must agree within 1e-5. Its raw scores are
    unbounded logits, and two float32 engines summing a Transformer's products in different
    orders differ by a few ulps of them (~1e-5 on logits of 2–3 after training on the paper-size
    Train Seen); those differences are reported, and bounded at 1e-4 as a sanity check."""
    mask = mask.astype(bool)
    keep = mask.any(1)
    tokens, mask = tokens[keep], mask[keep]
    ref = scores(model, tokens, mask)
    got = onnx_scores(path, tokens, mask)
    if not np.all(got[~mask] == np.float32(MASKED_SCORE)):
        raise AssertionError(f"selector: padded candidates do not score {MASKED_SCORE}: {path}")
    d_pad = float(np.max(np.abs(np.where(mask, got - ref, 0.0)))) if tokens.size else 0.0
    p_pad = float(np.max(np.abs(_choice_probabilities(got, mask) - _choice_probabilities(ref, mask)))) if tokens.size else 0.0
    d_single = 0.0
    p_single = 0.0
    d_pad_vs_single = 0.0
    for i in range(min(64, tokens.shape[0])):
        k = int(mask[i].sum())
        t1, m1 = tokens[i : i + 1, :k], mask[i : i + 1, :k]
        g1 = onnx_scores(path, t1, m1)
        r1 = scores(model, t1, m1)
        d_single = max(d_single, float(np.max(np.abs(g1 - r1))))
        p_single = max(p_single, float(np.max(np.abs(_choice_probabilities(g1, m1) - _choice_probabilities(r1, m1)))))
        d_pad_vs_single = max(d_pad_vs_single, float(np.max(np.abs(g1[0] - got[i, :k]))))
    worst = max(p_pad, p_single)
    if not worst <= PARITY_TOL:
        raise AssertionError(
            f"selector: ONNX Runtime and torch choice probabilities differ by {worst:.3g} (> {PARITY_TOL}): {path}"
        )
    if not max(d_pad, d_single) <= 10 * PARITY_TOL:
        raise AssertionError(
            f"selector: ONNX Runtime and torch scores differ by {max(d_pad, d_single):.3g} (> {10 * PARITY_TOL}): {path}"
        )
    return {
        "max_abs_diff_probabilities": worst,
        "max_abs_diff_padded": d_pad,
        "max_abs_diff_unpadded": d_single,
        "max_abs_diff_padded_vs_unpadded_onnx": d_pad_vs_single,
        "rows": int(tokens.shape[0]),
    }
