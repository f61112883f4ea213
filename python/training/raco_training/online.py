"""A check of the calibration against the runtime itself: the finished bundle runs online on
the calibration episodes of Train Seen (`raco_py` `Runtime.evaluate("train_seen")`), and the
report records base and variant SR there beside the offline proxies the thresholds were chosen on.
Nothing here changes the bundle.
"""

from __future__ import annotations

from pathlib import Path

from .tables import DataArgs, runtime

VARIANTS = ("pre-only", "boundary-only", "full")


def online_check(bundle: Path, data: DataArgs, calibration_ids: set[str]) -> dict:
    rt = runtime(data, bundle)
    result: dict = {"split": "train_seen", "episodes": len(calibration_ids), "variants": {}}
    for variant in VARIANTS:
        doc = rt.evaluate("train_seen", variant, bootstrap=1)
        base = {e["episode_id"]: bool(e["sr"]) for e in doc["scores"]["base"]["episodes"]}
        var = {e["episode_id"]: bool(e["sr"]) for e in doc["scores"]["variant"]["episodes"]}
        ids = [k for k in base if k in calibration_ids]
        n = max(len(ids), 1)
        result["base_sr"] = sum(base[k] for k in ids) / n
        result["variants"][variant] = {
            "sr": sum(var[k] for k in ids) / n,
            "rescued": sum(var[k] and not base[k] for k in ids),
            "hurt": sum(base[k] and not var[k] for k in ids),
        }
    return result
