"""#13: the synthetic-bridge table over seeds, from the run folders of the README recipe
(runs/seeds/s<seed>/, and runs/bridge for seed 0 of GT-PCL[J] and GT). Usage: .venv/bin/python scripts/bridge_table.py"""
import json, os, statistics as st
ARMS = [("j", "GT-PCL[J]"), ("gt", "GT"), ("gr", "GR-ConvNet"), ("gg", "GG-CNN")]
def paths(s, arm):
    if s == 0 and arm in ("j", "gt"):
        return "runs/bridge", f"synth-{arm}", (lambda k: f"runs/bridge/zero-{arm}{k}.json"), f"bridge-{arm}"
    R = f"runs/seeds/s{s}"
    return R, f"synth-{arm}", (lambda k: f"{R}/zero-{arm}{k}.json"), f"bridge-{arm}"
for arm, name in ARMS:
    per_seed = {"zero": [], "fine": []}
    detail = []
    for s in (0, 1, 2):
        R, synth, zero, bridge = paths(s, arm)
        zs, fs, ng_z, ng_f, secs = [], [], [], [], []
        ok = True
        for k in range(6):
            zf, rf = zero(k), f"{R}/{bridge}/fold{k}/report.json"
            if not (os.path.exists(zf) and os.path.exists(rf)):
                ok = False; break
            z = json.load(open(zf)); r = json.load(open(rf))
            zs.append(100 * z["top1_accuracy"]); ng_z.append(z["summary"]["no_grasp"] / z["summary"]["images"])
            b = r["test"]["best"]; fs.append(100 * b["topk"][0]); ng_f.append(b["no_grasp"]); secs.append(r["train_seconds"])
        if not ok:
            continue
        sr = json.load(open(f"{R}/{synth}/report.json"))
        pcl = 0.0
        if arm == "j":
            pm = f"{R}/pcl/report.json"
            pcl = json.load(open(pm)).get("seconds", 0.0) if os.path.exists(pm) else 0.0
        per_seed["zero"].append(st.mean(zs)); per_seed["fine"].append(st.mean(fs))
        detail.append((s, zs, fs, st.mean(ng_z), st.mean(ng_f), sr["train_seconds"], st.median(secs), pcl))
    if not detail:
        continue
    print(f"## {name}")
    for s, zs, fs, nz, nf, ss, fsec, pcl in detail:
        print(f"seed {s}: zero-shot {' / '.join(f'{v:.0f}' for v in zs)} = {st.mean(zs):.1f} ± {st.stdev(zs):.1f} (no grasp {100*nz:.0f}%) | "
              f"fine-tuned {' / '.join(f'{v:.0f}' for v in fs)} = {st.mean(fs):.1f} ± {st.stdev(fs):.1f} (no grasp {100*nf:.0f}%) | "
              f"synth {ss/60:.1f} min, fine-tune median {fsec/60:.1f} min/fold" + (f", PCL {pcl/60:.1f} min" if pcl else ""))
    for key in ("zero", "fine"):
        v = per_seed[key]
        sd = st.stdev(v) if len(v) > 1 else 0.0
        print(f"  {key}: mean over {len(v)} seeds {st.mean(v):.1f} (std of seed means {sd:.1f})")
