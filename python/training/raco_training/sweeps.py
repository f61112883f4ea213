"""Threshold calibration under no-harm constraints (paper S1.2–S1.4), in plain numpy.

Every sweep reproduces the runtime's decision rules exactly (`crates/raco-runtime/src/stages/`):
`pre_accept` (ρ ≥ τρ, u* ≥ τu, Δu ≥ τΔ, shift ≤ 80 m), the boundary gate's strict `p > τB`, and
the terminal rule (argmax over the α rows, ties to the smaller α; applied when p > τT and α > 0).
The probabilities fed in are the ONNX models' float32 outputs, as the runtime sees them. Ties
between equally good settings go to the more conservative one, so a sweep never buys nothing
with extra interventions.
"""

from __future__ import annotations

import numpy as np

PRE_MAX_SHIFT_M = 80.0
PRE_GATE_GRID = tuple(round(0.05 * i, 2) for i in range(1, 20))
PRE_RANK_GRID = PRE_GATE_GRID
PRE_MARGIN_GRID = (0.0, 0.01, 0.03, 0.05, 0.08, 0.12, 0.18, 0.25)
PRE_NO_HARM_MIN = 0.98

BOUNDARY_PRECISION_MIN = 0.75
BOUNDARY_NO_HARM_MIN = 0.975
BOUNDARY_COVERAGE = (0.05, 0.12)

# 0.05 … 0.95 by 0.01, then 0.955 … 0.995 by 0.005: a strong scorer needs the top end.
TERMINAL_GRID = tuple(round(0.05 + 0.01 * i, 2) for i in range(91)) + tuple(round(0.955 + 0.005 * i, 3) for i in range(9))
TERMINAL_MAX_RATE = 0.321
TERMINAL_NO_HARM_MIN = 0.937
ALPHAS = (0.0, 0.5, 0.75, 1.0, 1.25)

# Rates are ratios of counts; this keeps a constraint met exactly (e.g. 0.98) from failing on
# the last bit of a division.
EPS = 1e-12


def _ratio(num: float, den: float, empty: float) -> float:
    return float(num) / float(den) if den > 0 else empty


# --- pre-stage -------------------------------------------------------------------------------


def pre_episode_summary(
    u: np.ndarray, group: np.ndarray, n_episodes: int, d_goal_m: np.ndarray, anchor_ok: np.ndarray
) -> dict[str, np.ndarray]:
    """Per episode: a* = argmax u (ties to the first row), u*, Δu = u1 − u2 (u1 with one anchor),
    ‖p(a*) − g0‖ and whether a* lies within 20 m of the target (ranker class 0 or 1)."""
    u = np.asarray(u, dtype=np.float64)
    group = np.asarray(group)
    has = np.zeros(n_episodes, dtype=bool)
    top = np.zeros(n_episodes)
    margin = np.zeros(n_episodes)
    d_top = np.full(n_episodes, np.inf)
    ok_top = np.zeros(n_episodes, dtype=bool)
    top_row = np.full(n_episodes, -1, dtype=np.int64)
    order = np.argsort(group, kind="stable")
    starts = np.searchsorted(group[order], np.arange(n_episodes), side="left")
    ends = np.searchsorted(group[order], np.arange(n_episodes), side="right")
    for e in range(n_episodes):
        rows = order[starts[e] : ends[e]]
        if rows.size == 0:
            continue
        ue = u[rows]
        k = int(np.argmax(ue))  # first maximum
        second = np.max(np.delete(ue, k)) if rows.size > 1 else None
        has[e] = True
        top[e] = ue[k]
        margin[e] = ue[k] - second if second is not None else ue[k]
        d_top[e] = d_goal_m[rows[k]]
        ok_top[e] = bool(anchor_ok[rows[k]])
        top_row[e] = rows[k]
    return {"has": has, "u_top": top, "u_margin": margin, "d_top_m": d_top, "ok_top": ok_top, "top_row": top_row}


def pre_outcomes(rho: np.ndarray, summary: dict, s0: np.ndarray, gate: np.ndarray, rank: np.ndarray, margin: np.ndarray) -> dict:
    """Counts of the proxy outcome for every (gate, rank, margin) setting (broadcast arrays)."""
    s0 = np.asarray(s0).astype(bool)
    rho = np.asarray(rho, dtype=np.float64)
    g = np.asarray(gate, dtype=np.float64)[..., None]
    r = np.asarray(rank, dtype=np.float64)[..., None]
    m = np.asarray(margin, dtype=np.float64)[..., None]
    accept = (
        summary["has"]
        & (rho >= g)
        & (summary["u_top"] >= r)
        & (summary["u_margin"] >= m)
        & (summary["d_top_m"] <= PRE_MAX_SHIFT_M)
    )
    ok = summary["ok_top"]
    success = np.where(accept, ok, s0)
    return {
        "accepted": accept.sum(-1),
        "success": success.sum(-1),
        "rescues": (accept & ~s0 & ok).sum(-1),
        "hurts": (accept & s0 & ~ok).sum(-1),
        "precise": (accept & ok).sum(-1),
    }


def pre_stage_sweep(
    rho: np.ndarray,
    summary: dict,
    s0: np.ndarray,
    gate_grid=PRE_GATE_GRID,
    rank_grid=PRE_RANK_GRID,
    margin_grid=PRE_MARGIN_GRID,
    no_harm_min: float = PRE_NO_HARM_MIN,
) -> dict:
    """Choose (τρ, τu, τΔ): no-harm ≥ `no_harm_min`, then max proxy success, max net rescue,
    max selected-anchor precision; remaining ties → fewer accepted, then grid order."""
    s0 = np.asarray(s0).astype(bool)
    n, n_succ = s0.size, int(s0.sum())
    G, R, M = np.meshgrid(np.array(gate_grid), np.array(rank_grid), np.array(margin_grid), indexing="ij")
    G, R, M = G.ravel(), R.ravel(), M.ravel()
    o = pre_outcomes(rho, summary, s0, G, R, M)
    no_harm = 1.0 - o["hurts"] / n_succ if n_succ else np.ones(G.size)
    precision = np.where(o["accepted"] > 0, o["precise"] / np.maximum(o["accepted"], 1), 0.0)
    feasible = no_harm >= no_harm_min - EPS
    fallback = None
    if not feasible.any():
        fallback = f"no setting reaches no-harm {no_harm_min}; took the highest no-harm"
        feasible = no_harm >= no_harm.max() - EPS
    idx = np.flatnonzero(feasible)
    net = o["rescues"] - o["hurts"]
    # lexsort: last key is primary.
    best = idx[np.lexsort((idx, o["accepted"][idx], -precision[idx], -net[idx], -o["success"][idx]))[0]]
    chosen = _pre_point(o, best, G, R, M, n, n_succ)
    base = {"episodes": n, "originally_successful": n_succ, "proxy_success_rate": _ratio(n_succ, n, 0.0)}
    return {
        "thresholds": {"pre_gate": float(G[best]), "pre_rank": float(R[best]), "pre_margin": float(M[best])},
        "chosen": chosen,
        "base": base,
        "fallback": fallback,
        "settings_feasible": int(feasible.sum()) if fallback is None else 0,
        "settings": int(G.size),
        "no_harm_min": no_harm_min,
    }


def _pre_point(o: dict, i: int, G, R, M, n: int, n_succ: int) -> dict:
    acc = int(o["accepted"][i])
    return {
        "pre_gate": float(G[i]),
        "pre_rank": float(R[i]),
        "pre_margin": float(M[i]),
        "accepted": acc,
        "proxy_rescues": int(o["rescues"][i]),
        "proxy_hurts": int(o["hurts"][i]),
        "net_rescue": int(o["rescues"][i] - o["hurts"][i]),
        "proxy_success_rate": _ratio(o["success"][i], n, 0.0),
        "no_harm": 1.0 - _ratio(o["hurts"][i], n_succ, 0.0),
        "anchor_precision": _ratio(o["precise"][i], acc, 0.0),
    }


def pre_stage_point(rho, summary, s0, gate: float, rank: float, margin: float) -> dict:
    """The proxy outcome of one setting (the paper's 0.55 / 0.05 / 0, for reference)."""
    s0 = np.asarray(s0).astype(bool)
    G, R, M = np.array([gate]), np.array([rank]), np.array([margin])
    o = pre_outcomes(rho, summary, s0, G, R, M)
    return _pre_point(o, 0, G, R, M, s0.size, int(s0.sum()))


# --- boundary --------------------------------------------------------------------------------


def boundary_sweep(
    p: np.ndarray,
    y: np.ndarray,
    s0: np.ndarray,
    precision_min: float = BOUNDARY_PRECISION_MIN,
    no_harm_min: float = BOUNDARY_NO_HARM_MIN,
    coverage: tuple[float, float] = BOUNDARY_COVERAGE,
) -> dict:
    """Sweep every distinct calibration probability τ with the runtime's rule `p > τ`.

    Keeps τ with precision (y = 1 among flagged) ≥ `precision_min`, no-harm (1 − flagged
    originally-successful / originally-successful) ≥ `no_harm_min` and coverage in `coverage`;
    picks the largest coverage. If none qualifies, falls back (and says so) to the highest
    precision among τ with coverage in range (all flagging τ when none is), ties → coverage
    closest to the lower bound, then the larger τ.
    """
    p = np.asarray(p, dtype=np.float64)
    y = np.asarray(y).astype(bool)
    s0 = np.asarray(s0).astype(bool)
    n, n_succ = p.size, int(s0.sum())
    order = np.argsort(p, kind="stable")
    ps, ys, ss = p[order], y[order], s0[order]
    suffix_y = np.concatenate([np.cumsum(ys[::-1])[::-1], [0]])
    suffix_s = np.concatenate([np.cumsum(ss[::-1])[::-1], [0]])
    tau = np.unique(ps)
    start = np.searchsorted(ps, tau, side="right")  # first row with p > τ
    flagged = n - start
    tp = suffix_y[start]
    harm = suffix_s[start]
    precision = np.where(flagged > 0, tp / np.maximum(flagged, 1), 0.0)
    no_harm = 1.0 - harm / n_succ if n_succ else np.ones(tau.size)
    cov = flagged / n if n else np.zeros(tau.size)
    in_range = (cov >= coverage[0] - EPS) & (cov <= coverage[1] + EPS)
    ok = in_range & (flagged > 0) & (precision >= precision_min - EPS) & (no_harm >= no_harm_min - EPS)
    fallback = None
    if ok.any():
        idx = np.flatnonzero(ok)
        best = idx[np.lexsort((-tau[idx], -cov[idx]))[0]]
    else:
        pool = np.flatnonzero(in_range & (flagged > 0))
        where = "coverage in range"
        if pool.size == 0:
            pool = np.flatnonzero(flagged > 0)
            where = "any coverage (none in range)"
        if pool.size == 0:
            raise ValueError("boundary sweep: no calibration probability flags any episode")
        best = pool[np.lexsort((-tau[pool], np.abs(cov[pool] - coverage[0]), -precision[pool]))[0]]
        fallback = (
            f"no threshold meets precision >= {precision_min}, no-harm >= {no_harm_min} and "
            f"coverage in [{coverage[0]}, {coverage[1]}]; took the highest precision among "
            f"thresholds with {where}, coverage closest to {coverage[0]}"
        )
    return {
        "threshold": float(tau[best]),
        "chosen": {
            "threshold": float(tau[best]),
            "flagged": int(flagged[best]),
            "precision": float(precision[best]),
            "no_harm": float(no_harm[best]),
            "coverage": float(cov[best]),
        },
        "episodes": n,
        "originally_successful": n_succ,
        "positives": int(y.sum()),
        "candidates": int(tau.size),
        "qualifying": int(ok.sum()),
        "fallback": fallback,
        "constraints": {"precision_min": precision_min, "no_harm_min": no_harm_min, "coverage": list(coverage)},
    }


# --- terminal --------------------------------------------------------------------------------


def terminal_choices(
    p: np.ndarray, group: np.ndarray, alpha: np.ndarray, outcome: np.ndarray, n_episodes: int | None = None
) -> dict:
    """Per eligible episode, the argmax-α row (ties to the smaller α, i.e. the earlier row).

    `n_episodes` is the number of episodes the application rate is a share of: all calibration
    episodes (our reading of S1.4's 32.1% bound, which matches the 29.9% terminal trigger rate
    of S5, a share of all test episodes); default the eligible ones."""
    p = np.asarray(p, dtype=np.float64)
    n_alpha = len(ALPHAS)
    if p.size % n_alpha:
        raise ValueError(f"terminal rows: {p.size} is not a multiple of {n_alpha}")
    e = p.size // n_alpha
    g = np.asarray(group).reshape(e, n_alpha)
    a = np.asarray(alpha, dtype=np.float64).reshape(e, n_alpha)
    if not (g == g[:, :1]).all():
        raise ValueError("terminal rows: the 5 rows of an episode must be consecutive")
    if not np.allclose(a, np.array(ALPHAS)[None, :]):
        raise ValueError(f"terminal rows: the alpha column is not {ALPHAS} per episode")
    pr = p.reshape(e, n_alpha)
    best = np.argmax(pr, axis=1)  # first maximum
    out = np.asarray(outcome).reshape(e, n_alpha)
    rows = np.arange(e)
    return {
        "p_best": pr[rows, best],
        "alpha_best": a[rows, best],
        "outcome_best": out[rows, best],
        "orig_success": np.isin(out[:, 0], (1, 3)),
        "group": g[:, 0],
        "n_episodes": int(e if n_episodes is None else n_episodes),
    }


def terminal_point(ch: dict, tau: float) -> dict:
    applied = (ch["p_best"] > tau) & (ch["alpha_best"] > 0)
    e = applied.size
    n_succ = int(ch["orig_success"].sum())
    rescues = int((applied & (ch["outcome_best"] == 0)).sum())
    hurts = int((applied & (ch["outcome_best"] == 1)).sum())
    return {
        "terminal_prob": float(tau),
        "eligible": int(e),
        "applied": int(applied.sum()),
        "episodes": int(ch.get("n_episodes", e)),
        "application_rate": _ratio(applied.sum(), ch.get("n_episodes", e), 0.0),
        "rescues": rescues,
        "hurts": hurts,
        "net_rescue": rescues - hurts,
        "no_harm": 1.0 - _ratio(hurts, n_succ, 0.0),
        "originally_successful": n_succ,
    }


def terminal_sweep(
    ch: dict,
    grid=TERMINAL_GRID,
    max_rate: float = TERMINAL_MAX_RATE,
    min_no_harm: float = TERMINAL_NO_HARM_MIN,
) -> dict:
    """Choose τT on the grid: application rate ≤ `max_rate`, no-harm ≥ `min_no_harm`, max net
    rescue; ties → the larger τT (fewer applications)."""
    points = [terminal_point(ch, t) for t in grid]
    ok = [
        i
        for i, q in enumerate(points)
        if q["application_rate"] <= max_rate + EPS and q["no_harm"] >= min_no_harm - EPS
    ]
    fallback = None
    if ok:
        best = max(ok, key=lambda i: (points[i]["net_rescue"], grid[i]))
    else:
        best = len(grid) - 1
        fallback = (
            f"no threshold meets application rate <= {max_rate} and no-harm >= {min_no_harm}; "
            f"took the largest ({grid[best]})"
        )
    return {
        "threshold": float(grid[best]),
        "chosen": points[best],
        "qualifying": len(ok),
        "fallback": fallback,
        "constraints": {"max_application_rate": max_rate, "min_no_harm": min_no_harm},
    }
