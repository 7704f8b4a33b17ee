"""#13: the synthetic-bridge table over seeds, from the run folders that scripts/bridge.sh writes
(OUT/s<seed>/synth-<arm>, zero-<arm><fold>.json, <FINE>-<arm>/fold<k>/report.json; without a
synthetic stage, SYNTH_STEPS=0, only the last, and the zero-shot column reads "-"; PCL's minutes from
pcl/ or, with PCL_ON=fold, the sum over pcl-fold<k>/; with PCL_ENCODER, the shared encoder's run, once).
Usage: .venv/bin/python scripts/bridge_table.py [OUT] [FOLDS] [FINE] [--curves]   (defaults: runs/seeds 6 bridge)
Per arm and seed: held-out top-1 (%) per fold zero-shot and fine-tuned, their mean ± std over the
folds, the share of held-out images without a grasp, on how many folds validation kept the starting
weights as `best`, the fold mean of the `last` checkpoints (also scored on the held-out images, with no
selection; not the protocol's figure, which is `best`), and the wall clock; then the mean of the
seeds' means, and GT-PCL[J]'s paired lead over each other arm (`best`, then `last`). Seeds or arms
whose folds are not all finished are left out (and said so).
--curves: also, per arm, the validation top-1 (on the validation part of the training images, not
the scored ones) after each epoch of the fine-tuning, mean over its finished folds and seeds."""
import json, os, statistics as st, sys

CURVES = "--curves" in sys.argv
args = [a for a in sys.argv[1:] if a != "--curves"]
OUT = args[0] if len(args) > 0 else "runs/seeds"
NFOLDS = int(args[1]) if len(args) > 1 else 6
FINE = args[2] if len(args) > 2 else "bridge"


def val_curve(run):
    """Validation top-1 (%) after each epoch of a run, from its metrics.jsonl."""
    rows = [json.loads(l) for l in open(f"{run}/metrics.jsonl")]
    return [100 * r["val_top1"] for r in rows if r.get("kind") == "epoch" and r.get("val_top1") is not None]

ARMS = [("j", "GT-PCL[J]"), ("gt", "GT"), ("gr", "GR-ConvNet"), ("gg", "GG-CNN")]
seeds = sorted(int(d[1:]) for d in os.listdir(OUT) if d.startswith("s") and d[1:].isdigit())
# Per arm, the mean over the folds of each finished seed: zero-shot, fine-tuned (`best`) and `last`.
means = {arm: {"zero": {}, "fine": {}, "last": {}} for arm, _ in ARMS}
shared = {}  # encoder path -> its PCL report, for arm j's seeds that started from a shared encoder
for arm, name in ARMS:
    per_seed = means[arm]
    detail, missing, curves = [], [], []
    for s in seeds:
        R = f"{OUT}/s{s}"
        zs, fs, ls, ng_z, ng_f, secs, kept = [], [], [], [], [], [], 0
        staged = os.path.exists(f"{R}/synth-{arm}")  # a synthetic stage, so zero-shot scores
        for k in range(NFOLDS):
            zf, rf = f"{R}/zero-{arm}{k}.json", f"{R}/{FINE}-{arm}/fold{k}/report.json"
            if not (os.path.exists(rf) and (os.path.exists(zf) or not staged)):
                break
            r = json.load(open(rf))
            if staged:
                z = json.load(open(zf))
                zs.append(100 * z["top1_accuracy"])
                ng_z.append(z["summary"]["no_grasp"] / z["summary"]["images"])
            b = r["test"]["best"]
            fs.append(100 * b["topk"][0])
            ls.append(100 * r["test"]["last"]["topk"][0])
            ng_f.append(b["no_grasp"])
            kept += bool(b.get("start"))
            secs.append(r["train_seconds"])
        if len(fs) < NFOLDS:
            if staged or os.path.exists(f"{R}/{FINE}-{arm}"):
                missing.append(f"seed {s}: {len(fs)} of {NFOLDS} folds")
            continue
        synth_s = json.load(open(f"{R}/synth-{arm}/report.json"))["train_seconds"] if staged else 0.0
        pcl = 0.0
        if arm == "j":
            runs = [f"{R}/pcl"] + [f"{R}/pcl-fold{k}" for k in range(NFOLDS)]
            pcl = sum(json.load(open(f"{d}/report.json")).get("seconds", 0.0) for d in runs if os.path.exists(f"{d}/report.json"))
            if not pcl:  # PCL_ENCODER: one saved encoder, pre-trained once for every seed
                enc = json.load(open(f"{R}/{FINE}-{arm}/fold0/config.json"))["strategy"].get("encoder")
                rep = os.path.join(os.path.dirname(enc), "report.json") if enc else None
                if rep and os.path.exists(rep):
                    shared[enc] = json.load(open(rep))
        if zs:
            per_seed["zero"][s] = st.mean(zs)
        per_seed["fine"][s] = st.mean(fs)
        per_seed["last"][s] = st.mean(ls)
        if CURVES:
            curves += [val_curve(f"{R}/{FINE}-{arm}/fold{k}") for k in range(NFOLDS)]
        detail.append((s, zs, fs, ls, st.mean(ng_z) if ng_z else 0.0, st.mean(ng_f), synth_s, sum(secs), pcl, kept))
    if not detail and not missing:
        continue
    print(f"## {name}")
    for m in missing:
        print(f"(not finished: {m})")
    for s, zs, fs, ls, nz, nf, ss, fsec, pcl, kept in detail:
        fold = lambda v: " / ".join(f"{x:.0f}" for x in v)
        zero = f"{fold(zs)} = {st.mean(zs):.1f} ± {st.stdev(zs):.1f} (no grasp {100 * nz:.0f}%)" if zs else "-"
        print(
            f"seed {s}: zero-shot {zero} | "
            f"fine-tuned {fold(fs)} = {st.mean(fs):.1f} ± {st.stdev(fs):.1f} (no grasp {100 * nf:.0f}%"
            + (f"; best = the start on {kept} of {NFOLDS} folds" if kept else "")
            + ") | "
            + f"last {st.mean(ls):.1f} | "
            + (f"synthetic stage {ss / 60:.1f} min, " if ss else "no synthetic stage, ")
            + f"fine-tuning {fsec / 60:.1f} min over the folds"
            + (f", PCL {pcl / 60:.1f} min" if pcl else "")
        )
    for key in ("zero", "fine", "last"):
        v = list(per_seed[key].values())
        if v:
            sd = st.stdev(v) if len(v) > 1 else 0.0
            print(f"  {key}: mean over {len(v)} seeds {st.mean(v):.1f} (std of the seed means {sd:.1f})")
    if arm == "j":
        for enc, rep in sorted(shared.items()):
            print(f"  PCL once for every seed: {enc} ({rep['images']} images, {rep['steps']} steps, {rep['seconds'] / 60:.1f} min)")
    if CURVES and curves:
        n = min(len(c) for c in curves)
        mean = " ".join(f"{st.mean(c[e] for c in curves):.0f}" for e in range(n))
        print(f"  validation top-1 by epoch, mean over {len(curves)} fold runs: {mean}")

for key, what in (("fine", "fine-tuned"), ("last", "last")):
    lead = means["j"][key]
    for arm, name in ARMS[1:]:
        other = means[arm][key]
        common = sorted(set(lead) & set(other))
        if not common:
            continue
        d = [lead[s] - other[s] for s in common]
        sd = f", std {st.stdev(d):.1f}" if len(d) > 1 else ""
        per = ", ".join(f"seed {s} {x:+.1f}" for s, x in zip(common, d))
        print(f"GT-PCL[J] - {name}, {what}: {per}; mean {st.mean(d):+.1f}{sd} over {len(d)} seeds")
