#!/usr/bin/env python3
"""Peak memory and wall time of raco-cli at several dataset scales (issue 7, part 3).

    python3 python/tools/scale_report.py --scales 0.1 0.3 1 3 10 --work /tmp/scale

For each scale: `raco-cli synth --scale S` writes the embedded dataset (the real layout) to
WORK/sS, then `build`, `score --method teacher` (test_unseen) and `eval` (test_unseen, base and
full) read it. Each command runs under `/usr/bin/time -v` with one worker thread
(RAYON_NUM_THREADS=1, `eval --threads 1`), so times measure work, not scheduling on a shared
machine. Prints a table, then per command a least-squares fit of wall time and peak RSS against the
number of episodes (slope, fixed base, r^2) and the marginal time per 1000 episodes between
consecutive scales (flat for linear growth; a quadratic step would make it rise with scale). `--json FILE` writes the
raw figures. Generated data is deleted unless --keep.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def timed(cmd, env):
    """Runs cmd under /usr/bin/time -v; returns (wall seconds, peak RSS in MiB, stdout)."""
    p = subprocess.run(["/usr/bin/time", "-v"] + cmd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr[-2000:]}")
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr).group(1))
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", p.stderr).group(1)
    secs = 0.0
    for part in wall.split(":"):
        secs = secs * 60 + float(part)
    return secs, rss / 1024.0, p.stdout


def fit(xs, ys):
    """Least squares y = a + b x; returns (a, b, r^2)."""
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys))
    b = sxy / sxx if sxx else 0.0
    a = my - b * mx
    ss_tot = sum((y - my) ** 2 for y in ys)
    ss_res = sum((y - a - b * x) ** 2 for x, y in zip(xs, ys))
    return a, b, 1 - ss_res / ss_tot if ss_tot else 1.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scales", type=float, nargs="+", default=[0.1, 0.3, 1, 3, 10])
    ap.add_argument("--work", default="/tmp/raco-scale")
    ap.add_argument("--cli", default=os.path.join(ROOT, "target/release/raco-cli"))
    ap.add_argument("--no-eval", action="store_true", help="skip eval (the slowest step)")
    ap.add_argument("--keep", action="store_true", help="keep the generated datasets")
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    os.makedirs(a.work, exist_ok=True)
    rows = []
    for s in a.scales:
        data = os.path.join(a.work, f"s{s:g}")
        out = os.path.join(a.work, f"b{s:g}")
        r = {"scale": s}
        r["synth"] = timed([a.cli, "synth", "--force", "--out", data, "--scale", str(s)], env)[:2]
        with open(os.path.join(data, "lguvi_synth/manifest.json")) as f:
            man = json.load(f)
        r["episodes"] = sum(man["episodes_after_marker_filter"].values())
        r["test_unseen"] = man["episodes_after_marker_filter"]["test_unseen"]
        r["objects"] = sum(man["objects"].values())
        r["bytes"] = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(data) for f in fs)
        r["build"] = timed([a.cli, "build", "--data", data, "--out", out], env)[:2]
        r["score"] = timed([a.cli, "score", "--data", data, "--split", "test_unseen",
                            "--method", "teacher", "--bootstrap", "1000"], env)[:2]
        if not a.no_eval:
            r["eval"] = timed([a.cli, "eval", "--data", data, "--split", "test_unseen",
                               "--threads", "1", "--bundle", os.path.join(ROOT, "models/embedded")],
                              env)[:2]
        rows.append(r)
        print(f"scale {s:g}: {r['episodes']} episodes done", file=sys.stderr, flush=True)
        if not a.keep:
            shutil.rmtree(data, ignore_errors=True)
            shutil.rmtree(out, ignore_errors=True)

    cmds = ["synth", "build", "score"] + ([] if a.no_eval else ["eval"])
    # build and synth cover all splits; score and eval only test_unseen.
    n_of = {"synth": "episodes", "build": "episodes", "score": "test_unseen", "eval": "test_unseen"}
    print(f"{'scale':>6} {'episodes':>9} {'test_un':>8} {'MB':>7} " +
          " ".join(f"{c + ' s':>9} {c + ' MiB':>10}" for c in cmds))
    for r in rows:
        print(f"{r['scale']:>6g} {r['episodes']:>9} {r['test_unseen']:>8} {r['bytes'] / 1e6:>7.1f} " +
              " ".join(f"{r[c][0]:>9.2f} {r[c][1]:>10.1f}" for c in cmds))
    print()
    print(f"{'command':<7} {'per':<12} {'s/1k ep':>8} {'r2':>6} {'MiB/1k ep':>10} {'base MiB':>9} {'r2':>6}"
          f"  marginal s/1k ep, each step between scales")
    fits = {}
    for c in cmds:
        xs = [r[n_of[c]] for r in rows]
        ts = [r[c][0] for r in rows]
        ms = [r[c][1] for r in rows]
        _, bt, r2t = fit(xs, ts)
        am, bm, r2m = fit(xs, ms)
        # The cost of each added 1000 episodes between consecutive scales: flat for linear
        # growth, rising with the scale for a quadratic step.
        marg = [1000 * (ts[i + 1] - ts[i]) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
        marg_m = [1000 * (ms[i + 1] - ms[i]) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
        fits[c] = {"s_per_1k_episodes": bt * 1000, "r2_time": r2t, "mib_per_1k_episodes": bm * 1000,
                   "base_mib": am, "r2_rss": r2m, "marginal_s_per_1k": marg,
                   "marginal_mib_per_1k": marg_m}
        print(f"{c:<7} {n_of[c]:<12} {bt * 1000:>8.3f} {r2t:>6.3f} {bm * 1000:>10.2f} {am:>9.1f} {r2m:>6.3f}"
              f"  {' '.join(f'{m:.3f}' for m in marg)}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "fits": fits, "threads": 1}, f, indent=1)
            f.write("\n")


if __name__ == "__main__":
    main()
