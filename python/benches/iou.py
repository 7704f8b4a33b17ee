"""Benchmark: gtpcl's IoU and rectangle metric from Python against the approach of the
GR-ConvNet reference code (`GraspRectangle.iou`: both rectangles filled with
`skimage.draw.polygon` on a canvas, intersection and union counted; `max_iou` / the
metric loop over the labels in Python). Written here from that description, not copied.

    .venv/bin/pip install scikit-image   # for the reference side only
    .venv/bin/python python/benches/iou.py [--pairs 2000] [--images 200] [--reps 5]

Prints medians of `--reps` runs and the agreement of the three IoUs.
"""

import argparse
import math
import statistics
import time

import numpy as np
from skimage.draw import polygon

import gtpcl


def reference_iou(a: np.ndarray, b: np.ndarray) -> float:
    """The reference's approach: rasterise both (4, 2) [x, y] rectangles and count."""
    rr1, cc1 = polygon(a[:, 1], a[:, 0])
    rr2, cc2 = polygon(b[:, 1], b[:, 0])
    try:
        r_max = max(rr1.max(), rr2.max()) + 1
        c_max = max(cc1.max(), cc2.max()) + 1
    except ValueError:  # an empty polygon
        return 0.0
    canvas = np.zeros((r_max, c_max))
    canvas[rr1, cc1] += 1
    canvas[rr2, cc2] += 1
    union = np.sum(canvas > 0)
    if union == 0:
        return 0.0
    return float(np.sum(canvas == 2) / union)


def reference_correct(pred: np.ndarray, labels: np.ndarray, labels_angle: np.ndarray) -> bool:
    """Top-1 correct in the reference's way: any label within 30° with IoU > 0.25."""
    rect = gtpcl.grasp_to_rect(pred[None, :5])[0]
    for lab, ang in zip(labels, labels_angle):
        d = abs((pred[2] - ang + math.pi / 2) % math.pi - math.pi / 2)
        if d < math.radians(30) and reference_iou(rect, lab) > 0.25:
            return True
    return False


def timed(f, reps):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--pairs", type=int, default=2000)
    p.add_argument("--images", type=int, default=200)
    p.add_argument("--labels", type=int, default=30, help="labelled rectangles per image")
    p.add_argument("--reps", type=int, default=5)
    a = p.parse_args()
    rng = np.random.default_rng(0)

    def grasps(n):
        return np.column_stack([
            rng.uniform(80, 140, n), rng.uniform(80, 140, n), rng.uniform(-1.5, 1.5, n),
            rng.uniform(20, 80, n), rng.uniform(10, 40, n),
        ])

    ra, rb = gtpcl.grasp_to_rect(grasps(a.pairs)), gtpcl.grasp_to_rect(grasps(a.pairs))
    t_ref, ref = timed(lambda: np.array([reference_iou(x, y) for x, y in zip(ra, rb)]), a.reps)
    t_exact, exact = timed(lambda: gtpcl.iou_pairs(ra, rb), a.reps)
    t_raster, raster = timed(lambda: gtpcl.iou_pairs(ra, rb, iou_mode="raster"), a.reps)
    print(f"IoU of {a.pairs} pairs (224² scale), median of {a.reps}:")
    print(f"  reference approach (skimage polygon + counts) {t_ref * 1e3:9.2f} ms  {a.pairs / t_ref / 1e3:8.1f} k pairs/s")
    print(f"  gtpcl.iou_pairs exact                         {t_exact * 1e3:9.2f} ms  {a.pairs / t_exact / 1e3:8.1f} k pairs/s"
          f"  ({t_ref / t_exact:.0f}× faster)")
    print(f"  gtpcl.iou_pairs raster                        {t_raster * 1e3:9.2f} ms  {a.pairs / t_raster / 1e3:8.1f} k pairs/s"
          f"  ({t_ref / t_raster:.0f}× faster)")
    print(f"  |exact − reference| max {np.abs(exact - ref).max():.4f}, mean {np.abs(exact - ref).mean():.4f}; "
          f"|raster − reference| max {np.abs(raster - ref).max():.4f}")

    preds = [grasps(1) for _ in range(a.images)]
    label_grasps = [grasps(a.labels) for _ in range(a.images)]
    labels = [gtpcl.grasp_to_rect(g) for g in label_grasps]
    # Some predictions right on a label, so both outcomes occur.
    for k in range(0, a.images, 2):
        preds[k] = label_grasps[k][:1] + np.array([[3.0, -2.0, 0.05, 4.0, 0.0]])
    t_ref_m, ref_ok = timed(
        lambda: [reference_correct(p[0], l, g[:, 2]) for p, l, g in zip(preds, labels, label_grasps)], a.reps
    )
    t_m, s = timed(lambda: gtpcl.evaluate(preds, labels, top_k=1), a.reps)
    ours = [r["correct"] for r in s["per_image"]]
    print(f"rectangle metric, top-1 of {a.images} images × {a.labels} labels, median of {a.reps}:")
    print(f"  reference approach (Python loop, skimage IoU) {t_ref_m * 1e3:9.2f} ms")
    print(f"  gtpcl.evaluate (exact IoU)                    {t_m * 1e3:9.2f} ms  ({t_ref_m / t_m:.0f}× faster)")
    agree = sum(x == y for x, y in zip(ref_ok, ours))
    print(f"  same verdict on {agree}/{a.images} images; top-1 {np.mean(ref_ok):.3f} vs {s['top1_accuracy']:.3f}")


if __name__ == "__main__":
    main()
