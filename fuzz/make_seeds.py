#!/usr/bin/env python3
"""Writes the fuzz fixture and the seed corpora (fuzz/corpus/<target>/) from a small embedded dataset.

    raco-cli synth --out /tmp/s --scale 0.01
    python3 fuzz/make_seeds.py /tmp/s

Writes crates/lguvi-core/src/fuzzing/fixture_objects.json (the objects the split and
trajectory targets load episodes against), crates/lguvi-core/src/fuzzing/fixture_test_unseen.json
(the episodes the trajectory targets score against) and the seeds. The seeds are
the starting corpus: fuzzing adds to it and `cargo fuzz cmin` minimises it before a commit.
"""
import json
import math
import os
import sys

src = sys.argv[1]
root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
fx_dir = os.path.join(root, "crates/lguvi-core/src/fuzzing")
seeds = os.path.join(root, "fuzz/corpus")
os.makedirs(fx_dir, exist_ok=True)


def load(p):
    with open(os.path.join(src, p)) as f:
        return json.load(f)


def dump(obj):
    return json.dumps(obj, separators=(", ", ": "))


def put(target, name, data):
    d = os.path.join(seeds, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


objects = load("cityrefer/objects.json")
processed = load("cityrefer/processed_descriptions.json")
test = load("citynav/citynav_test_unseen.json")
appearance = load("lguvi_synth/object_appearance.json")
manifest = load("lguvi_synth/manifest.json")

# Eight test_unseen episodes on at most three maps; their targets and the 12 nearest objects of
# each map (all types) form the fixture, so pools and distractors are not empty.
chosen, maps = [], []
for ep in test:
    m = f"{ep['area']}_block_{ep['block']}"
    if m not in maps and len(maps) == 3:
        continue
    if m not in maps:
        maps.append(m)
    chosen.append(ep)
    if len(chosen) == 8:
        break
fixture = {}
for m in maps:
    targets = [e["object_ids"][0] for e in chosen if f"{e['area']}_block_{e['block']}" == m]
    objs = objects[m]
    t0 = objs[str(targets[0])]["position"]
    near = sorted(objs.values(), key=lambda o: math.dist(o["position"][:2], t0[:2]))[:12]
    keep = {str(o["id"]) for o in near} | {str(t) for t in targets}
    fixture[m] = {k: objs[k] for k in sorted(keep, key=int)}
with open(os.path.join(fx_dir, "fixture_objects.json"), "w") as f:
    json.dump(fixture, f, indent=1)
    f.write("\n")
with open(os.path.join(fx_dir, "fixture_test_unseen.json"), "w") as f:
    json.dump(chosen, f, indent=1)
    f.write("\n")

# objects_json: one map of the fixture, the whole fixture, edge cases.
m0 = maps[0]
put("objects_json", "one_map.json", dump({m0: fixture[m0]}))
put("objects_json", "fixture.json", dump(fixture))
first = next(iter(fixture[m0].values()))
bad = dict(first, position=[1.0, "NaN", 2.0])
put("objects_json", "nan.json", dump({m0: {str(first["id"]): bad}}).replace('"NaN"', "NaN"))
put("objects_json", "empty.json", "{}")
put("objects_json", "empty_map.json", dump({m0: {}}))
put("objects_json", "dup_key.json",
    '{"%s": {"%d": %s, "%d": %s}}' % (m0, first["id"], dump(first), first["id"], dump(first)))
deg = dict(first, contour=[[0, 0], [0, 0]], object_type="Ground")
put("objects_json", "degenerate_contour.json", dump({m0: {str(first["id"]): deg}}))

# processed_descriptions: the entries of the fixture objects.
pd = {m: {k: processed[m][k] for k in fixture[m] if k in processed.get(m, {})} for m in maps}
put("processed_descriptions", "fixture.json", dump(pd))
put("processed_descriptions", "empty.json", "{}")

# split_file: each chosen episode alone, all of them, edge cases.
for i, ep in enumerate(chosen):
    put("split_file", f"episode_{i}.json", dump([ep]))
put("split_file", "all.json", dump(chosen))
put("split_file", "empty.json", "[]")
e0 = chosen[0]
put("split_file", "six_number_pose.json",
    dump([dict(e0, trajectory=[p[:3] + [1.0, 0.0, 0.0] for p in e0["trajectory"]])]))
put("split_file", "block_forms.json",
    dump([dict(e0, block=f"block_{e0['block']}"), dict(e0, block=int(e0["block"]), ann_ids=[9])]))
put("split_file", "nan_infinity.json",
    dump([dict(e0, total_score="NaN", dist_marker_to_target="Infinity")])
    .replace('"NaN"', "NaN").replace('"Infinity"', "Infinity"))
put("split_file", "duplicate.json", dump([e0, e0]))

# trajectory_jsonl: teacher-like lines in the three episode-id spellings.
lines = []
for i, ep in enumerate(chosen):
    m = f"{ep['area']}_block_{ep['block']}"
    key = [f"('{m}', {ep['object_ids'][0]}, {ep['ann_ids'][0]})",
           [m, ep["object_ids"][0], ep["ann_ids"][0]],
           {"map_name": m, "object_id": ep["object_ids"][0], "desc_id": ep["ann_ids"][0]}][i % 3]
    rec = {"episode_id": key, "trajectory": [p[:3] for p in ep["trajectory"]] + ep["marker_positions"][-1:]}
    if i % 2:
        rec["predicted_object_id"] = ep["object_ids"][0]
        rec["stage_boundaries"] = [1, 3]
        rec["method"] = "seed"
        rec["extra"] = {"decisions": [{"k": 1}]}
    lines.append(dump(rec))
    put("trajectory_jsonl", f"line_{i}.jsonl", lines[-1] + "\n")
put("trajectory_jsonl", "all.jsonl", "\n".join(lines) + "\n")
put("trajectory_jsonl", "blank_lines.jsonl", "\n\n" + lines[0] + "\n\n  \n")
put("trajectory_jsonl", "null_coord.jsonl",
    '{"episode_id": "(\'%s\', 1, 0)", "trajectory": [[1, null, 3]]}\n' % maps[0])

# citynav_result_json: HETT-style result files.
logs = {}
for i, ep in enumerate(chosen):
    m = f"{ep['area']}_block_{ep['block']}"
    key = f"('{m}', {ep['object_ids'][0]}, {ep['ann_ids'][0]})"
    pts = [p[:3] for p in ep["trajectory"]]
    logs[key] = [{"position": p} for p in pts] if i % 2 else pts
put("citynav_result_json", "all.json", dump({"metrics": {"SR": 0.1}, "trajectory_logs": logs}))
k0 = next(iter(logs))
put("citynav_result_json", "one.json", dump({"trajectory_logs": {k0: logs[k0]}}))
put("citynav_result_json", "empty_logs.json", '{"trajectory_logs": {}}')

# appearance: the fixture objects' appearance entries (view.rs and world.rs read the same file).
app = {m: {k: appearance[m][k] for k in fixture[m]} for m in maps}
put("appearance", "fixture.json", dump(app))
put("appearance", "one.json", dump({m0: {k: v for k, v in list(app[m0].items())[:1]}}))
put("appearance", "empty.json", "{}")
with open(os.path.join(root, "crates/raco-runtime/src/fuzzing_synth_manifest.json"), "w") as f:
    json.dump(manifest, f)
    f.write("\n")
