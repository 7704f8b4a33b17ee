"""#13: the synthetic-bridge table over seeds, from the run folders that scripts/bridge.sh writes
(OUT/s<seed>/synth-<arm>, zero-<arm><fold>.json, <FINE>-<arm>/fold<k>/report.json).
Usage: .venv/bin/python scripts/bridge_table.py [OUT] [FOLDS] [FINE]   (defaults: runs/seeds 6 bridge)
Per arm and seed: held-out top-1 (%) per fold zero-shot and fine-tuned, their mean ± std over the
folds, the share of held-out images without a grasp, on how many folds validation kept the starting
weights as `best`, and the wall clock; then the mean of the
seeds' means. Seeds or arms whose folds are not all finished are left out (and said so)."""
import json, os, statistics as st, sys

OUT = sys.argv[1] if len(sys.argv) > 1 else "runs/seeds"
NFOLDS = int(sys.argv[2]) if len(sys.argv) > 2 else 6
FINE = sys.argv[3] if len(sys.argv) > 3 else "bridge"
ARMS = [("j", "GT-PCL[J]"), ("gt", "GT"), ("gr", "GR-ConvNet"), ("gg", "GG-CNN")]
seeds = sorted(int(d[1:]) for d in os.listdir(OUT) if d.startswith("s") and d[1:].isdigit())
# Per arm, the mean over the folds of each finished seed, zero-shot and fine-tuned.
means = {arm: {"zero": {}, "fine": {}} for arm, _ in ARMS}
for arm, name in ARMS:
    per_seed = means[arm]
    detail, missing = [], []
    for s in seeds:
        R = f"{OUT}/s{s}"
        zs, fs, ng_z, ng_f, secs, kept = [], [], [], [], [], 0
        for k in range(NFOLDS):
            zf, rf = f"{R}/zero-{arm}{k}.json", f"{R}/{FINE}-{arm}/fold{k}/report.json"
            if not (os.path.exists(zf) and os.path.exists(rf)):
                break
            z = json.load(open(zf))
            r = json.load(open(rf))
            zs.append(100 * z["top1_accuracy"])
            ng_z.append(z["summary"]["no_grasp"] / z["summary"]["images"])
            b = r["test"]["best"]
            fs.append(100 * b["topk"][0])
            ng_f.append(b["no_grasp"])
            kept += bool(b.get("start"))
            secs.append(r["train_seconds"])
        if len(zs) < NFOLDS:
            if os.path.exists(f"{R}/synth-{arm}"):
                missing.append(f"seed {s}: {len(zs)} of {NFOLDS} folds")
            continue
        synth_s = json.load(open(f"{R}/synth-{arm}/report.json"))["train_seconds"]
        pcl = 0.0
        if arm == "j" and os.path.exists(f"{R}/pcl/report.json"):
            pcl = json.load(open(f"{R}/pcl/report.json")).get("seconds", 0.0)
        per_seed["zero"][s] = st.mean(zs)
        per_seed["fine"][s] = st.mean(fs)
        detail.append((s, zs, fs, st.mean(ng_z), st.mean(ng_f), synth_s, sum(secs), pcl, kept))
    if not detail and not missing:
        continue
    print(f"## {name}")
    for m in missing:
        print(f"(not finished: {m})")
    for s, zs, fs, nz, nf, ss, fsec, pcl, kept in detail:
        fold = lambda v: " / ".join(f"{x:.0f}" for x in v)
        print(
            f"seed {s}: zero-shot {fold(zs)} = {st.mean(zs):.1f} ± {st.stdev(zs):.1f} (no grasp {100 * nz:.0f}%) | "
            f"fine-tuned {fold(fs)} = {st.mean(fs):.1f} ± {st.stdev(fs):.1f} (no grasp {100 * nf:.0f}%"
            + (f"; best = the start on {kept} of {NFOLDS} folds" if kept else "")
            + ") | "
            f"synthetic stage {ss / 60:.1f} min, fine-tuning {fsec / 60:.1f} min over the folds"
            + (f", PCL {pcl / 60:.1f} min" if pcl else "")
        )
    for key in ("zero", "fine"):
        v = list(per_seed[key].values())
        if v:
            sd = st.stdev(v) if len(v) > 1 else 0.0
            print(f"  {key}: mean over {len(v)} seeds {st.mean(v):.1f} (std of the seed means {sd:.1f})")

lead = means["j"]["fine"]
for arm, name in ARMS[1:]:
    other = means[arm]["fine"]
    common = sorted(set(lead) & set(other))
    if not common:
        continue
    d = [lead[s] - other[s] for s in common]
    sd = f", std {st.stdev(d):.1f}" if len(d) > 1 else ""
    per = ", ".join(f"seed {s} {x:+.1f}" for s, x in zip(common, d))
    print(f"GT-PCL[J] - {name}, fine-tuned: {per}; mean {st.mean(d):+.1f}{sd} over {len(d)} seeds")
