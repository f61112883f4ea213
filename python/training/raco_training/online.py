"""A check of the calibration against the runtime itself: the finished bundle runs online on
the calibration episodes of Train Seen (`raco-cli eval --split train_seen`), and the report
records base and variant SR there beside the offline proxies the thresholds were chosen on.

The proxies assume what the paper assumes (an accepted pre-stage anchor within 20 m of the
target is a success); a backbone whose Stage 2 does not keep that promise shows up here as a
gap between proxy and online numbers. Nothing here changes the bundle.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from .tables import CliError, DataArgs

VARIANTS = ("pre-only", "boundary-only", "full")


def _eval(cli: str, bundle: Path, data: DataArgs, variant: str, out: Path) -> dict:
    cmd = [cli, "eval", "--split", "train_seen", "--variant", variant, "--bundle", str(bundle),
           "--json", str(out), "--bootstrap", "1"] + data.cli_args()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CliError(f"`{' '.join(cmd)}` failed with exit code {proc.returncode}:\n{proc.stderr.strip()}")
    return json.loads(out.read_text())


def online_check(cli: str, bundle: Path, data: DataArgs, calibration_ids: set[str], work: Path) -> dict:
    result: dict = {"split": "train_seen", "episodes": len(calibration_ids), "variants": {}}
    for variant in VARIANTS:
        doc = _eval(cli, bundle, data, variant, work / f"online_{variant}.json")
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
