"""`python -m raco_training fit --out DIR [data options]`; `python -m raco_training sweep --out DIR`
(the robustness map, docs/tasks/robustness-sweep.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m raco_training", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fit", help="train every model, calibrate the thresholds and write the bundle")
    f.add_argument("--out", required=True, type=Path, metavar="DIR", help="bundle folder to write")
    f.add_argument("--data", metavar="DIR", help="CityNav/CityRefer data root (default: the embedded dataset)")
    f.add_argument("--embedded-scale", type=float, metavar="S", help="scale of the embedded dataset (raco-cli's default 0.1)")
    f.add_argument("--embedded-seed", type=int, metavar="N", help="seed of the embedded dataset (raco-cli's default 0)")
    f.add_argument("--sim-seed", type=int, default=0, metavar="N", help="seed of the simulated backbone (default 0)")
    f.add_argument(
        "--sim-params",
        type=Path,
        metavar="FILE",
        help="the simulated backbone's parameter file (sim-hett/2, as raco-cli --sim-params; default: the compiled-in "
        "sim_hett.toml); the bundle is bound to that file's sha256",
    )
    f.add_argument(
        "--backbone",
        default="simulated",
        metavar="B",
        help="the frozen backbone to train for: simulated (default) or replay:FILE (its recorded outputs on train_seen, "
        "raco-cli eval --split train_seen --variant base --no-bundle --record-backbone FILE); a Python backbone: "
        "raco_training.fit.fit(..., backbone=obj)",
    )
    f.add_argument("--seed", type=int, default=17, metavar="N", help="training seed and calibration split (default 17)")
    f.add_argument("--work", type=Path, metavar="DIR", help="keep the tables and the partial bundle here (default: a temporary folder)")
    f.add_argument("--quick", action="store_true", help="2 selector epochs instead of 8 (for tests)")
    from .robustness import add_parser

    add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.command == "sweep":
        from .robustness import main as sweep_main

        return sweep_main(args)
    if args.data is not None and (args.embedded_scale is not None or args.embedded_seed is not None):
        print("error: --data and --embedded-scale/--embedded-seed exclude each other", file=sys.stderr)
        return 1
    from .fit import MissingExtra, fit
    from .tables import DataArgs

    if args.backbone != "simulated" and not args.backbone.startswith("replay:"):
        print(f"error: unknown backbone `{args.backbone}` (simulated, or replay:FILE)", file=sys.stderr)
        return 1
    if args.sim_params is not None and args.backbone != "simulated":
        print("error: --sim-params is the simulated backbone's parameter file; --backbone replay:FILE does not read it", file=sys.stderr)
        return 1
    data = DataArgs(args.data, args.embedded_scale, args.embedded_seed, args.sim_seed, args.backbone, args.sim_params)
    try:
        fit(args.out, data, seed=args.seed, work=args.work, quick=args.quick)
    except (ValueError, OSError, MissingExtra) as e:  # raco_py.InputError is a ValueError
        print(f"error: {e}", file=sys.stderr)
        return 1
    except AssertionError as e:  # a parity check: the exported model is not the fitted one
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
