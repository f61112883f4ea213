"""`python -m raco_training fit --out DIR [data options]`; `python -m raco_training sweep --out DIR`
(the robustness map, docs/tasks/robustness-sweep.md); `python -m raco_training train-backbone --out DIR`
(the learned two-stage backbone, docs/tasks/learned-backbone.md)."""

from __future__ import annotations

import argparse
import hashlib
import json
import re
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
        "sim_hett_camera.toml; sim_hett.toml is the disc view's); the bundle is bound to that file's sha256",
    )
    f.add_argument(
        "--backbone",
        default="simulated",
        metavar="B",
        help="the frozen backbone to train for: simulated (default), learned:DIR (a learned backbone's folder, "
        "train-backbone) or replay:FILE (its recorded outputs on train_seen, "
        "raco-cli eval --split train_seen --variant base --no-bundle --record-backbone FILE); a Python backbone: "
        "raco_training.fit.fit(..., backbone=obj)",
    )
    f.add_argument("--seed", type=int, default=17, metavar="N", help="training seed and calibration split (default 17)")
    f.add_argument("--work", type=Path, metavar="DIR", help="keep the tables and the partial bundle here (default: a temporary folder)")
    f.add_argument("--quick", action="store_true", help="2 selector epochs instead of 8 (for tests)")
    b = sub.add_parser("train-backbone", help="train the learned two-stage backbone on Train Seen and export it to ONNX")
    b.add_argument("--out", required=True, type=Path, metavar="DIR", help="backbone folder to write (backbone.json, stage1.onnx, stage2.onnx)")
    b.add_argument("--data", metavar="DIR", help="CityNav/CityRefer data root (default: the embedded dataset)")
    b.add_argument("--embedded-scale", type=float, default=1.0, metavar="S", help="scale of the embedded dataset (default 1: the paper's 21,878 Train Seen episodes)")
    b.add_argument("--embedded-seed", type=int, default=0, metavar="N", help="seed of the embedded dataset (default 0)")
    b.add_argument("--quick", action="store_true", help="2 epochs, a small network (for tests)")
    c = sub.add_parser("fit-confirm", help="add the confirmation verifier (confirm.onnx, its thresholds) to a finished bundle")
    c.add_argument("--bundle", required=True, type=Path, metavar="DIR", help="the finished bundle (its five models are kept as they are)")
    c.add_argument("--data", metavar="DIR", help="CityNav/CityRefer data root (default: the embedded dataset)")
    c.add_argument("--embedded-scale", type=float, metavar="S", help="scale of the embedded dataset (default: the one the bundle's manifest names)")
    c.add_argument("--embedded-seed", type=int, metavar="N", help="seed of the embedded dataset (default: the bundle's)")
    c.add_argument("--sim-seed", type=int, metavar="N", help="seed of the simulated backbone (default: the bundle's, else 0)")
    c.add_argument("--backbone", default="simulated", metavar="B", help="as for fit (simulated, learned:DIR, replay:FILE)")
    c.add_argument(
        "--sim-params",
        type=Path,
        metavar="FILE",
        help="the simulated backbone's parameter file the bundle was trained for (as fit --sim-params; default: the "
        "compiled-in one); its sha256 must be the manifest's backbone.sha256",
    )
    c.add_argument("--seed", type=int, metavar="N", help="the calibration split's seed (default: the bundle's training seed, provenance.seed)")
    from .robustness import add_parser

    add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.command == "sweep":
        from .robustness import main as sweep_main

        return sweep_main(args)
    if args.command == "train-backbone":
        return _train_backbone(args)
    if args.command == "fit-confirm":
        return _fit_confirm(args)
    if args.data is not None and (args.embedded_scale is not None or args.embedded_seed is not None):
        print("error: --data and --embedded-scale/--embedded-seed exclude each other", file=sys.stderr)
        return 1
    from .fit import MissingExtra, fit
    from .tables import DataArgs

    if args.backbone != "simulated" and not args.backbone.startswith(("replay:", "learned:")):
        print(f"error: unknown backbone `{args.backbone}` (simulated, replay:FILE or learned:DIR)", file=sys.stderr)
        return 1
    if args.sim_params is not None and args.backbone != "simulated":
        print(f"error: --sim-params is the simulated backbone's parameter file; --backbone {args.backbone} does not read it", file=sys.stderr)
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


def _embedded_world(data: str) -> tuple[int, float] | None:
    """`embedded(seed=N, scale=S)` (spaces anywhere) -> (N, S); None for anything else (a data
    folder), as raco-cli's seeds reads it."""
    m = re.fullmatch(r"\s*embedded\(\s*seed\s*=\s*(\d+)\s*,\s*scale\s*=\s*([0-9.eE+-]+)\s*\)\s*", data)
    if m is None:
        return None
    try:
        return int(m.group(1)), float(m.group(2))
    except ValueError:
        return None


def _confirm_defaults(args) -> str | None:
    """Fills fit-confirm's unset data options from the bundle's manifest (the world, scale,
    simulator seed and training seed it was fitted with) and refuses a given one that differs:
    a verifier calibrated on another world or split would silently not belong to the bundle.
    Returns the error line, or None. (The dataset's hash is checked after it is opened:
    `_check_data_hash`.)"""
    path = args.bundle / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
        prov = manifest["provenance"]
        if not isinstance(prov, dict):
            raise TypeError("not an object")
    except (OSError, ValueError, KeyError, TypeError) as e:
        return f"{path}: cannot read field `provenance` ({e})"
    # The simulator the bundle was trained for (absent for a bundle older than the field).
    block = manifest.get("backbone") if isinstance(manifest, dict) else None
    own_sha = block.get("sha256") if isinstance(block, dict) else None
    sim_params = getattr(args, "sim_params", None)
    if sim_params is not None:
        if args.backbone != "simulated":
            return f"--sim-params is the simulated backbone's parameter file; --backbone {args.backbone} does not read it"
        try:
            sha = hashlib.sha256(Path(sim_params).read_bytes()).hexdigest()
        except OSError as e:
            return f"--sim-params {sim_params}: cannot read it ({e.strerror or e})"
        if own_sha is not None and sha != own_sha:
            return (
                f"--sim-params {sim_params} (sha256 {sha[:12]}…): the bundle {args.bundle} was trained for another "
                f"simulator ({path}, field `backbone.sha256`: {str(own_sha)[:12]}…)"
            )
    fitted_on = str(prov.get("data", ""))
    world = _embedded_world(fitted_on)
    if world is None and args.data is None:
        return f"the bundle {args.bundle} was fitted on `{fitted_on}` ({path}, field `provenance.data`), not on the embedded dataset: pass --data DIR"
    if world is not None and args.data is not None:
        return f"--data {args.data}: the bundle {args.bundle} was fitted on `{fitted_on}` ({path}, field `provenance.data`); leave --data out"
    given: dict[str, object] = {"--seed": args.seed}
    own: dict[str, object] = {"--seed": prov.get("seed")}
    if world is not None:
        given |= {"--embedded-seed": args.embedded_seed, "--embedded-scale": args.embedded_scale}
        own |= {"--embedded-seed": world[0], "--embedded-scale": world[1]}
    # The simulator and the learned backbone (its observation noise) both take the seed; a
    # replayed backbone ignores it.
    seeded = not args.backbone.startswith("replay:")
    sim_seed = prov.get("sim_seed")
    sim_seed = 0 if sim_seed is None else sim_seed
    if seeded:
        given["--sim-seed"] = args.sim_seed
        own["--sim-seed"] = sim_seed
    fields = {"--seed": "provenance.seed", "--sim-seed": "provenance.sim_seed"}
    for flag, value in given.items():
        if value is not None and own[flag] is not None and value != own[flag]:
            field = fields.get(flag, "provenance.data")
            return f"{flag} {value}: the bundle {args.bundle} was fitted with {own[flag]} ({path}, field `{field}`); a verifier must be calibrated on the bundle's own Train Seen"
    args.seed = own["--seed"] if args.seed is None else args.seed
    if not isinstance(args.seed, int):
        return f"{path}, field `provenance.seed`: missing or not a whole number; pass --seed"
    if world is not None:
        args.embedded_seed = world[0] if args.embedded_seed is None else args.embedded_seed
        args.embedded_scale = world[1] if args.embedded_scale is None else args.embedded_scale
    if args.sim_seed is None:
        args.sim_seed = sim_seed if seeded else 0
    if sim_params is None and args.backbone == "simulated":
        # Without --sim-params the compiled-in file flies: a bundle trained for another one (the
        # disc's, models/disc/*) is refused now, before the dataset is generated. The identity
        # is the one compiled into the installed raco_py, not a checkout's copy of the file.
        import raco_py

        default_sha = getattr(raco_py, "DEFAULT_SIM_PARAMS_SHA256", None)
        if own_sha is not None and default_sha is None:
            return (
                f"the installed raco_py ({raco_py.__file__}) does not say which simulator it compiled in "
                "(no DEFAULT_SIM_PARAMS_SHA256): reinstall it from this checkout (`make setup`), or pass --sim-params FILE"
            )
        if own_sha is not None and own_sha != default_sha:
            return (
                f"the bundle {args.bundle} was trained for another simulator ({path}, field `backbone.sha256`: "
                f"{str(own_sha)[:12]}…) than the compiled-in sim_hett_camera.toml ({default_sha[:12]}…): "
                "pass the file it was trained for with --sim-params FILE"
            )
    return None


def _check_data_hash(args, data) -> str | None:
    """The dataset fit-confirm opened must be the one the bundle was fitted on: its sha256
    against the manifest's `provenance.data_hash` (when the manifest has one)."""
    from .tables import open_dataset

    path = args.bundle / "manifest.json"
    want = json.loads(path.read_text())["provenance"].get("data_hash")
    got = open_dataset(data).data_hash
    if want is not None and got != want:
        return f"the dataset opened ({got[:12]}…) is not the one the bundle {args.bundle} was fitted on ({path}, field `provenance.data_hash`: {str(want)[:12]}…)"
    return None


def _fit_confirm(args) -> int:
    from .confirm import fit_confirm
    from .tables import DataArgs

    err = _confirm_defaults(args)
    if err is not None:
        print(f"error: {err}", file=sys.stderr)
        return 1
    data = DataArgs(args.data, args.embedded_scale, args.embedded_seed, args.sim_seed, args.backbone, args.sim_params)
    try:
        err = _check_data_hash(args, data)
        if err is not None:
            print(f"error: {err}", file=sys.stderr)
            return 1
        fit_confirm(args.bundle, data, seed=args.seed)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except AssertionError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


def _train_backbone(args) -> int:
    import raco_py

    from .learned_backbone import train

    try:
        if args.data is not None:
            ds = raco_py.Dataset.load(args.data)
        else:
            ds = raco_py.Dataset.embedded(seed=args.embedded_seed, scale=args.embedded_scale)
        cfg = train(args.out, ds, quick=args.quick)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except AssertionError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    t = cfg["training"]
    print(
        f"wrote {args.out}: stage 1 hold-out top-1 {t['stage1']['holdout_per_epoch'][t['stage1']['epoch_kept'] - 1]['top1']:.3f}, "
        f"stage 2 hold-out top-1 {t['stage2']['holdout_per_epoch'][t['stage2']['epoch_kept'] - 1]['top1']:.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
