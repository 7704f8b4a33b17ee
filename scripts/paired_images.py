"""#13: two arms' held-out crops paired image by image, from the fold folders that scripts/bridge.sh writes.
Usage: .venv/bin/python scripts/paired_images.py RUN_A RUN_B [FOLDS] [--last]
RUN_A, RUN_B: two fine-tuning folders of the same folds and seed, each holding fold<k>/report.json, e.g.
runs/cornell-r01-fp32/s2/r01-balanced-j and runs/cornell-r01-gr-fp32/s2/r01-balanced-gr (default FOLDS 5).
Per fold and over all folds: each arm's top-1 (%) of its `best` checkpoint (`--last`: of its last one), how
many held-out images only A gets right at top-1 and how many only B, and the exact two-sided sign test on
those discordant images (McNemar's exact test). The test counts the spread of the scored images only, not the
spread of training runs (that is what seeds measure), so it complements the seeds' spread, never replaces it.
Both arms must have scored the same images on each fold (same split files), or the script says which differ."""
import json, sys
from math import comb

args = [a for a in sys.argv[1:] if a != "--last"]
CKPT = "last" if "--last" in sys.argv else "best"
if len(args) < 2:
    sys.exit(__doc__)
A, B = args[0], args[1]
try:
    NFOLDS = int(args[2]) if len(args) > 2 else 5
except ValueError:
    sys.exit(f"FOLDS {args[2]!r}: not a number of folds")


def hits(run, k):
    """Held-out image name -> whether the chosen checkpoint's top grasp matched a labelled rectangle."""
    path = f"{run}/fold{k}/report.json"
    try:
        test = json.load(open(path))["test"][CKPT]
    except FileNotFoundError:
        sys.exit(f"{path}: no such file (fold {k} of {run} not finished)")
    except (KeyError, json.JSONDecodeError) as e:
        sys.exit(f"{path}: not a fine-tuning report with held-out images ({e})")
    # Each entry: [name, rank of the first predicted grasp that matched, or null]; rank 0 is a top-1 hit.
    return {name: rank == 0 for name, rank in test["images"]}


def sign_test(a, b):
    """Exact two-sided binomial test of a successes against b, p = 1/2."""
    n, k = a + b, min(a, b)
    return 1.0 if n == 0 else min(1.0, 2 * sum(comb(n, i) for i in range(k + 1)) / 2**n)


tot = {"n": 0, "a": 0, "b": 0, "only_a": 0, "only_b": 0}
print(f"A = {A}\nB = {B}\n`{CKPT}` checkpoints\n")
print("| fold | images | A top-1 | B top-1 | only A right | only B right | sign test p |")
print("|---|---|---|---|---|---|---|")
for k in range(NFOLDS):
    ha, hb = hits(A, k), hits(B, k)
    if ha.keys() != hb.keys():
        odd = sorted(ha.keys() ^ hb.keys())
        sys.exit(f"fold {k}: the two runs scored different images, not paired ({len(odd)} differ: {', '.join(odd[:5])})")
    n = len(ha)
    ra, rb = sum(ha.values()), sum(hb.values())
    oa = sum(ha[i] and not hb[i] for i in ha)
    ob = sum(hb[i] and not ha[i] for i in ha)
    for key, v in (("n", n), ("a", ra), ("b", rb), ("only_a", oa), ("only_b", ob)):
        tot[key] += v
    print(f"| {k} | {n} | {100 * ra / n:.1f} | {100 * rb / n:.1f} | {oa} | {ob} | {sign_test(oa, ob):.2g} |")
n = tot["n"]
print(
    f"| all | {n} | {100 * tot['a'] / n:.1f} | {100 * tot['b'] / n:.1f} | {tot['only_a']} | {tot['only_b']} "
    f"| {sign_test(tot['only_a'], tot['only_b']):.2g} |"
)
