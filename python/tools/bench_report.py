"""`make bench`: the commands a user waits for, end to end, beside the Python reference and the
runtime-only loop, in one run on this machine; written to OUT/bench.json and printed.

What is timed (each `--repeats` times, default 5; min / median / max reported). The raco-cli eval,
score and build commands run in rounds, each round running every one of them once, so that a slow
drift of the machine's speed falls on all of them alike; `reproduce` (its runs back to back) and the
two cargo benches run after the rounds:
- `raco-cli eval --split test_unseen` (variant full, the committed bundle) and `--variant base`
  on the `--scale` dataset, and, when `models/learned-hett/raco` exists, variant full with the
  learned backbone (`--backbone learned:models/learned-hett`, its own bundle), each also as
  episodes per second, (default 1: the paper's 21,878 / 2,470 / 2,697 / 5,281 episodes),
  `raco-cli score --split test_unseen --method teacher`, and `raco-cli build` of all splits;
- the in-process LG-UVI phases and the plain-Python reference on the same files
  (`cargo bench -p lguvi-core --bench build_score`, which writes its own JSON);
- the runtime-only loop of test_unseen (`cargo bench -p raco-runtime --bench online_eval`);
- `raco-cli reproduce --embedded-scale S --no-cache` (cold), `--reproduce-repeats` times
  (default 1: one cold run takes minutes; 0 skips it).

Every command's peak RSS comes from its own `wait4` rusage. Ratios are of medians measured in
this same invocation, so they compare across machines; absolute seconds do not. Beside them,
`ratios_paired` gives each round's own ratio (eval / score of the same round; the LG-UVI bench pairs
each Rust pass with the reference run after it) as median, min and max: how far the ratio moved
within the run. The full eval / runtime loop ratio has no paired form: the loop bench runs minutes
after the rounds. For an even `--repeats`, this script's medians are the mean of the two middle
values and the LG-UVI bench's the upper one. Walls are kept whole for the ratios (bench.json's
`runs_s` too); only peak RSS is rounded (0.1 MiB). bench.json also
says what was timed where: `machine` (CPU model and family, the ISA flags that pick ONNX Runtime's
and torch's kernels, the system, Python, ONNX Runtime, the load average at the start) and `code`
(the checkout's commit, whether it had uncommitted changes, the timed CLI's `--version`, the date).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_once(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall seconds and peak RSS (MiB) of one run; stdout discarded, stderr kept on failure."""
    t = time.perf_counter()
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            err.seek(0)
            tail = err.read().decode("utf-8", "replace").strip().splitlines()[-5:]
            sys.exit(f"bench: `{shlex.join(argv)}` failed (exit {proc.returncode}):\n" + "\n".join(tail))
    return wall, usage.ru_maxrss / 1024.0


def spread(runs: list[float]) -> dict:
    s = sorted(runs)
    return {"runs_s": runs, "min_s": s[0], "median_s": statistics.median(s), "max_s": s[-1]}


def in_rounds(commands: dict[str, list[str]], repeats: int, env: dict[str, str]) -> dict[str, dict]:
    """Each command `repeats` times, in rounds: round i runs every command once, in `commands`'
    order, before round i + 1 starts. A command's `runs_s` are in round order, so the i-th runs of
    two commands were measured at most one round (seconds), not a whole block of runs, apart."""
    walls: dict[str, list[float]] = {name: [] for name in commands}
    rss: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(repeats):
        for name, argv in commands.items():
            w, r = run_once(argv, env)
            walls[name].append(w)
            rss[name].append(round(r, 1))
    rows = {}
    for name, argv in commands.items():
        row = {"argv": argv, **spread(walls[name]), "peak_rss_mib": max(rss[name])}
        print(f"  {name:<34} median {row['median_s']:8.3f} s  (min {row['min_s']:.3f}, max {row['max_s']:.3f}; "
              f"peak RSS {row['peak_rss_mib']:.0f} MiB)", flush=True)
        rows[name] = row
    return rows


def paired(numerator: list[float], denominator: list[float]) -> dict:
    """Each round's own ratio (the i-th run of one over the i-th of the other), with min, median and
    max."""
    if len(numerator) != len(denominator):
        raise ValueError(f"paired ratios need as many runs on each side ({len(numerator)} against "
                         f"{len(denominator)})")
    if not numerator:
        raise ValueError("paired ratios need at least one run on each side")
    per_round = [n / d for n, d in zip(numerator, denominator)]
    s = sorted(per_round)
    return {"per_round": per_round, "min": s[0], "median": statistics.median(s), "max": s[-1]}


def cargo_bench(bench: str, package: str, json_path: Path, env: dict[str, str]) -> dict:
    env = {**env, "BENCH_JSON": str(json_path)}
    subprocess.run(["cargo", "bench", "--locked", "-p", package, "--bench", bench], check=True, env=env, cwd=ROOT)
    return json.loads(json_path.read_text())


# The instruction-set extensions that change which kernels ONNX Runtime, torch and numpy pick.
ISA_FLAGS = ("avx2", "fma", "avx_vnni", "avx512f", "avx512dq", "avx512bw", "avx512vl", "avx512_bf16",
             "avx512_vnni", "amx_tile")


def machine() -> dict:
    """The CPU (model, family, the ISA flags above), the system, Python, the onnxruntime wheel of
    this interpreter (the library the CLI loads unless ORT_DYLIB_PATH names another) and the load
    average when the bench starts: what a reader needs to compare this run with another. What
    cannot be read (no /proc/cpuinfo, no load average) is left empty or None."""
    cpu: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "cpu family", "model", "flags") and key not in cpu:
                cpu[key] = value.strip()
            if not line.strip() and cpu:
                break  # the first processor is enough
    except OSError:
        pass
    flags = set(cpu.get("flags", "").split())
    from importlib.metadata import PackageNotFoundError, version

    try:
        ort_version: str | None = version("onnxruntime")
    except PackageNotFoundError:  # another wheel name, or ORT_DYLIB_PATH: not this interpreter's
        ort_version = None
    try:
        load: list[float] | None = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "cpus": os.cpu_count(),
        "cpu_model": cpu.get("model name", ""),
        "cpu_family": cpu.get("cpu family"),
        "cpu_model_number": cpu.get("model"),
        "isa": [f for f in ISA_FLAGS if f in flags],
        "system": platform.platform(),
        "python": platform.python_version(),
        "onnxruntime": ort_version,
        "load_average_at_start": load,
    }


def code(cli: str) -> dict:
    """The commit benchmarked: the checkout's, whether its tracked files had uncommitted changes
    (untracked files are not counted), and the `--version` of the CLI timed (its own build
    revision). None where git or the CLI cannot say."""

    def out(argv: list[str]) -> str | None:
        try:
            return subprocess.run(argv, capture_output=True, text=True, check=True, cwd=ROOT).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return None

    status = out(["git", "status", "--porcelain", "--untracked-files=no"])
    return {
        "commit": out(["git", "rev-parse", "HEAD"]),
        "uncommitted_changes": None if status is None else bool(status),
        "cli_version": out([cli, "--version"]),
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cli", type=Path, default=ROOT / "target/release/raco-cli")
    ap.add_argument("--out", type=Path, default=ROOT / "out/bench")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--reproduce-repeats", type=int, default=1)
    ap.add_argument("--threads", type=int, default=None, help="RAYON_NUM_THREADS for every command (default: all cores)")
    args = ap.parse_args()
    if args.repeats < 1 or args.reproduce_repeats < 0:
        sys.exit("bench: --repeats must be >= 1 and --reproduce-repeats >= 0")
    if not args.cli.is_file():
        sys.exit(f"bench: {args.cli} not found (make cli)")
    env = dict(os.environ)
    if args.threads is not None:
        env["RAYON_NUM_THREADS"] = str(args.threads)
    env.setdefault("BENCH_REPEATS", str(args.repeats))
    env.setdefault("BENCH_SCALE", str(args.scale))
    out = args.out.resolve()  # cargo bench runs each bench in its package folder
    out.mkdir(parents=True, exist_ok=True)
    data = out / f"data-scale-{args.scale:g}"
    cli = str(args.cli)
    at_start, code_at_start = machine(), code(cli)
    print(f"bench: scale {args.scale:g}, {args.repeats} runs each, {os.cpu_count()} cores "
          f"({at_start['cpu_model'] or 'CPU unknown'}; {', '.join(at_start['isa']) or 'no listed ISA flags'}; "
          f"load {(at_start['load_average_at_start'] or ['unknown'])[0]}), commit {code_at_start['commit'] or 'unknown'}"
          f"{' with uncommitted changes' if code_at_start['uncommitted_changes'] else ''}", flush=True)
    subprocess.run([cli, "-q", "synth", "--force", "--embedded-scale", f"{args.scale:g}", "--out", str(data)], check=True, env=env)

    with tempfile.TemporaryDirectory(dir=out) as tmp:
        t = Path(tmp)
        d = ["--data", str(data)]
        commands = {
            "eval test_unseen (full)": [cli, "-q", "eval", *d, "--split", "test_unseen", "--json", str(t / "e.json")],
            "eval test_unseen (base)": [cli, "-q", "eval", *d, "--split", "test_unseen", "--variant", "base",
                                        "--json", str(t / "b.json")],
            "score test_unseen (teacher)": [cli, "-q", "score", *d, "--split", "test_unseen", "--method", "teacher",
                                            "--json", str(t / "s.json")],
            "build (all splits)": [cli, "-q", "build", *d, "--out", str(t / "lguvi")],
        }
        learned = ROOT / "models/learned-hett"
        if (learned / "raco" / "manifest.json").is_file():
            commands["eval test_unseen (full, learned backbone)"] = [
                cli, "-q", "eval", *d, "--split", "test_unseen", "--backbone", f"learned:{learned}",
                "--json", str(t / "l.json")]
        rows = in_rounds(commands, args.repeats, env)
        episodes = json.loads((t / "e.json").read_text())["scores"]["variant"]["meta"]["episodes_evaluated"]
        for name, row in rows.items():
            if name.startswith("eval"):
                row["episodes"] = episodes
                row["episodes_per_s"] = round(episodes / row["median_s"], 1)
        repro = None
        if args.reproduce_repeats:
            argv = [cli, "-q", "reproduce", "--embedded-scale", f"{args.scale:g}", "--no-cache", "--out", str(t / "repro")]
            repro = in_rounds({"reproduce (cold)": argv}, args.reproduce_repeats, env)["reproduce (cold)"]
        lguvi = cargo_bench("build_score", "lguvi-core", t / "lguvi.json", env)
        online = cargo_bench("online_eval", "raco-runtime", t / "online.json", env)

    med = {k: v["median_s"] for k, v in rows.items()}
    ratios = {
        "eval_full_over_score_teacher": med["eval test_unseen (full)"] / med["score test_unseen (teacher)"],
        "eval_base_over_score_teacher": med["eval test_unseen (base)"] / med["score test_unseen (teacher)"],
        "eval_full_over_runtime_loop": med["eval test_unseen (full)"] / online["full"]["median_s"],
        "lguvi_reference_over_parse_build_score": lguvi.get("ratio_reference_over_parse_build_score"),
        "lguvi_reference_over_build_score": lguvi.get("ratio_reference_over_build_score"),
    }
    runs = {k: v["runs_s"] for k, v in rows.items()}
    ratios_paired = {
        "eval_full_over_score_teacher": paired(runs["eval test_unseen (full)"], runs["score test_unseen (teacher)"]),
        "eval_base_over_score_teacher": paired(runs["eval test_unseen (base)"], runs["score test_unseen (teacher)"]),
        "lguvi_reference_over_parse_build_score": lguvi.get("paired_reference_over_parse_build_score"),
        "lguvi_reference_over_build_score": lguvi.get("paired_reference_over_build_score"),
    }
    report = {
        "machine": at_start,
        "code": code_at_start,
        "scale": args.scale,
        "repeats": args.repeats,
        "order": "rounds: each round runs every command once, in the order of `commands`",
        "threads": args.threads,
        "commands": rows,
        "reproduce_cold": repro,
        "lguvi_in_process": lguvi,
        "runtime_loop": online,
        "ratios": ratios,
        "ratios_paired": ratios_paired,
    }
    path = out / "bench.json"
    path.write_text(json.dumps(report, indent=2) + "\n")
    print("\nratios (medians of this run):")
    for k, v in ratios.items():
        print(f"  {k:<42} {v:8.2f}x" if v is not None else f"  {k:<42} (reference skipped)")
    print("each round's own ratio (median, min - max):")
    for k, v in ratios_paired.items():
        print(f"  {k:<42} {v['median']:8.2f}x  ({v['min']:.2f} - {v['max']:.2f})" if v is not None
              else f"  {k:<42} (reference skipped)")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
