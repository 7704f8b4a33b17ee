"""pytest suite of the gtpcl Python package: hand-computed geometry and metric cases,
post-processing of known maps, the real dataset samples, and the HTTP client against a
real `gtpcl serve` when GTPCL_BIN names a built binary."""

import json
import math
import os
import socket
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import gtpcl

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("GTPCL_SHARED_DATA", ROOT.parent / "shared" / "data"))


def box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


# --- IoU -------------------------------------------------------------------------------


def test_iou_hand_cases():
    a = box(0, 0, 10, 10)
    assert gtpcl.iou(a, a) == pytest.approx(1.0)
    # Half of each overlaps: 50 / (100 + 100 - 50).
    assert gtpcl.iou(a, box(5, 0, 15, 10)) == pytest.approx(1 / 3)
    assert gtpcl.iou(a, box(20, 20, 30, 30)) == 0.0
    # A 10×10 square turned 45° about the same centre: the octagon of area
    # 200(√2 − 1) over the union 200 − that.
    c, h = 5.0, 5.0 * math.sqrt(2)
    d = np.array([[c - h, c], [c, c - h], [c + h, c], [c, c + h]])
    inter = 200 * (math.sqrt(2) - 1)
    assert gtpcl.iou(a, d) == pytest.approx(inter / (200 - inter))


def test_iou_batches_match_single_calls_and_raster_is_close():
    rng = np.random.default_rng(0)
    g = np.column_stack([
        rng.uniform(40, 60, 200), rng.uniform(40, 60, 200), rng.uniform(-1.5, 1.5, 200),
        rng.uniform(20, 60, 200), rng.uniform(10, 30, 200),
    ])
    a = gtpcl.grasp_to_rect(g[:100])
    b = gtpcl.grasp_to_rect(g[100:])
    pairs = gtpcl.iou_pairs(a, b)
    assert pairs.shape == (100,)
    assert all(pairs[i] == gtpcl.iou(a[i], b[i]) for i in range(100))
    m = gtpcl.iou_matrix(a, b[:7])
    assert m.shape == (100, 7) and m[3, 5] == gtpcl.iou(a[3], b[5])
    raster = gtpcl.iou_pairs(a, b, iou_mode="raster")
    assert np.abs(raster - pairs).max() < 0.1
    with pytest.raises(ValueError, match="iou_mode"):
        gtpcl.iou(a[0], b[0], iou_mode="fast")
    with pytest.raises(ValueError, match="same count"):
        gtpcl.iou_pairs(a, b[:3])
    with pytest.raises(ValueError, match=r"\(N, 4, 2\)"):
        gtpcl.iou_pairs(a[:, :3], b[:, :3])


def test_grasp_and_rectangle_round_trip():
    g = np.array([[10.0, 20.0, 0.0, 8.0, 4.0]])
    r = gtpcl.grasp_to_rect(g)[0]
    # Opening along x (±4 px), jaw along y (±2 px).
    assert sorted(map(tuple, r.round(9))) == [(6, 18), (6, 22), (14, 18), (14, 22)]
    back = gtpcl.rect_to_grasp(gtpcl.grasp_to_rect(np.array([[30.0, 40.0, 0.5, 50.0, 20.0, 0.7]])))
    assert back[0, :5] == pytest.approx([30, 40, 0.5, 50, 20])
    with pytest.raises(ValueError, match="positive"):
        gtpcl.grasp_to_rect(np.array([[0.0, 0.0, 0.0, -1.0, 2.0]]))
    with pytest.raises(ValueError, match="finite"):
        gtpcl.grasp_to_rect(np.array([[np.nan, 0.0, 0.0, 1.0, 2.0]]))


# --- metric ----------------------------------------------------------------------------


def test_metric_per_image_hand_cases():
    label = gtpcl.grasp_to_rect(np.array([[50.0, 50.0, 0.0, 40.0, 20.0]]))
    same = np.array([[50.0, 50.0, 0.0, 40.0, 20.0, 0.9]])
    r = gtpcl.evaluate_image(same, label)
    assert r["correct"] and r["first_match_rank"] == 0 and r["top1_best_iou"] == pytest.approx(1.0)
    # Turned 45°: the angle rule (< 30°) fails whatever the overlap.
    turned = np.array([[50.0, 50.0, math.radians(45), 40.0, 20.0]])
    assert not gtpcl.evaluate_image(turned, label)["correct"]
    # Shifted by half the opening: IoU 1/3 > 0.25 matches; at threshold 0.4 it does not.
    shifted = np.array([[70.0, 50.0, 0.0, 40.0, 20.0]])
    assert gtpcl.evaluate_image(shifted, label)["top1_best_iou"] == pytest.approx(1 / 3)
    assert gtpcl.evaluate_image(shifted, label)["correct"]
    assert not gtpcl.evaluate_image(shifted, label, iou_threshold=0.4)["correct"]
    # The right grasp second: top-1 wrong, found at rank 1.
    r = gtpcl.evaluate_image(np.vstack([turned[:, :5], same[:, :5]]), label)
    assert not r["correct"] and r["first_match_rank"] == 1


def test_metric_over_a_batch():
    label = gtpcl.grasp_to_rect(np.array([[50.0, 50.0, 0.0, 40.0, 20.0]]))
    right = np.array([[50.0, 50.0, 0.0, 40.0, 20.0]])
    wrong_then_right = np.array([[10.0, 10.0, 0.0, 40.0, 20.0], [50.0, 50.0, 0.0, 40.0, 20.0]])
    none = np.zeros((0, 6))
    s = gtpcl.evaluate([right, wrong_then_right, none], [label, label, label], top_k=2)
    assert s["images"] == 3
    assert s["top1_accuracy"] == pytest.approx(1 / 3)
    assert s["topk_accuracy"] == pytest.approx([1 / 3, 2 / 3])
    assert s["no_grasp"] == pytest.approx(1 / 3)
    assert [p["first_match_rank"] for p in s["per_image"]] == [0, 1, None]
    with pytest.raises(ValueError, match="one of each per image"):
        gtpcl.evaluate([right], [label, label])


# --- maps → grasps and targets -----------------------------------------------------------


def test_detect_grasps_finds_the_peak_with_its_angle_and_width():
    h, w = 96, 128
    yy, xx = np.mgrid[0:h, 0:w]
    q = np.exp(-((xx - 70) ** 2 + (yy - 40) ** 2) / (2 * 4.0**2)).astype(np.float32)
    theta = math.radians(30)
    cos = np.full((h, w), math.cos(2 * theta), np.float32)
    sin = np.full((h, w), math.sin(2 * theta), np.float32)
    width = np.full((h, w), 45 / 150, np.float32)
    g = gtpcl.detect_grasps(q, cos, sin, width, max_grasps=3)
    assert g.shape[1] == 6 and len(g) == 1  # one peak above the 0.2 floor
    x, y, a, opening, _, quality = g[0]
    assert (x, y) == (70, 40)
    assert a == pytest.approx(theta, abs=1e-3) and opening == pytest.approx(45, abs=0.5)
    assert 0.2 < quality <= 1.0
    assert len(gtpcl.detect_grasps(q * 0.1, cos, sin, width)) == 0
    with pytest.raises(ValueError, match="shape"):
        gtpcl.detect_grasps(q, cos[:10], sin, width)


def test_targets_mark_the_middle_third_with_the_doubled_angle():
    rect = gtpcl.grasp_to_rect(np.array([[112.0, 112.0, 0.0, 90.0, 30.0]]))
    t = gtpcl.make_targets(rect, 224)
    assert t.shape == (4, 224, 224) and t.dtype == np.float32
    q, c, s, wd = t
    # The middle third of the 90 px opening: ±15 px of the centre along it.
    assert q[112, 112] == 1.0 and q[112, 112 + 10] == 1.0
    assert q[112, 112 + 20] == 0.0 and q[0, 0] == 0.0
    assert c[112, 112] == pytest.approx(1.0) and s[112, 112] == pytest.approx(0.0, abs=1e-6)
    assert wd[112, 112] == pytest.approx(90 / 150, abs=1e-6)


def png_size(b: bytes):
    assert b[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", b[16:24]), b[24], b[25]  # (w, h), bit depth, colour type


def test_png_encoders():
    rgb = np.zeros((5, 7, 3), np.uint8)
    assert png_size(gtpcl.encode_rgb_png(rgb)) == ((7, 5), 8, 2)
    depth = np.full((4, 6), 0.8, np.float32)
    assert png_size(gtpcl.encode_depth_png(depth)) == ((6, 4), 16, 0)
    with pytest.raises(ValueError, match="H, W, 3"):
        gtpcl.encode_rgb_png(np.zeros((5, 7, 4), np.uint8))


# --- datasets ----------------------------------------------------------------------------


def test_real_jacquard_and_cornell_samples_load():
    ds = gtpcl.Dataset(SHARED / "jacquard-samples")
    assert ds.format == "jacquard" and len(ds) == len(ds.ids) >= 20
    s = ds.load(0)
    assert s["id"] == ds.ids[0] and s["object_id"] is not None
    assert s["rgb"].shape == (1024, 1024, 3) and s["rgb"].dtype == np.uint8
    assert s["depth"].shape == (1024, 1024) and s["depth"].dtype == np.float32
    assert s["rects"].ndim == 3 and s["rects"].shape[1:] == (4, 2) and len(s["rects"]) > 0
    assert ds.load(ds.ids[0])["rects"].tolist() == s["rects"].tolist()
    # The labels' own grasps score perfectly against themselves.
    g = gtpcl.rect_to_grasp(s["rects"][:5])
    assert gtpcl.evaluate_image(g, s["rects"])["correct"]
    cornell = gtpcl.Dataset(SHARED / "cornell-ivalab-rgb224")
    c = cornell.load(-1)
    assert c["rgb"].shape == (224, 224, 3) and c["depth"] is None
    with pytest.raises(IndexError):
        cornell.load(len(cornell))


def test_dataset_errors_name_the_path():
    with pytest.raises(ValueError, match="no-such-folder"):
        gtpcl.Dataset("/no-such-folder")
    ds = gtpcl.Dataset(SHARED / "jacquard-samples")
    with pytest.raises(ValueError, match="no sample `x`"):
        ds.load("x")


# --- the service client --------------------------------------------------------------------


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif("GTPCL_BIN" not in os.environ, reason="GTPCL_BIN (a built gtpcl) is needed to start a service")
def test_client_against_a_real_service(tmp_path):
    exe = os.environ["GTPCL_BIN"]

    def run(*args):
        subprocess.run([exe, *args], check=True, capture_output=True)

    run("synth", "--out", str(tmp_path / "scenes"), "--scenes", "4", "--size", "192", "--seed", "2")
    run("train", str(tmp_path / "scenes"), "--out", str(tmp_path / "run"), "--network", "gg-cnn", "--size", "64",
        "--batch-size", "2", "--max-steps", "2", "--epochs", "10", "--threads", "1")
    port = free_port()
    server = subprocess.Popen([exe, "serve", "--checkpoint", str(tmp_path / "run" / "last.safetensors"), "--addr", f"127.0.0.1:{port}",
                               "--token", "s3cret"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        client = gtpcl.Client(f"http://127.0.0.1:{port}", token="s3cret")
        for _ in range(200):
            try:
                client.health()
                break
            except OSError:
                time.sleep(0.05)
        assert client.model()["modality"] == "rgbd"
        sample = gtpcl.Dataset(tmp_path / "scenes").load(0)
        depth = np.nan_to_num(sample["depth"], nan=0.0)
        intr = {"fx": 600.0, "fy": 600.0, "cx": 96.0, "cy": 96.0}
        a = client.grasps(sample["rgb"], depth, intrinsics=intr, grasps=3)
        b = client.grasps(sample["rgb"], depth, intrinsics=intr, grasps=3)
        assert a["grasps"] == b["grasps"]
        rows = gtpcl.Client.grasp_rows(a)
        assert rows.shape == (len(a["grasps"]), 6)
        with pytest.raises(gtpcl.ServiceError) as e:
            gtpcl.Client(f"http://127.0.0.1:{port}", token="wrong").grasps(sample["rgb"], depth)
        assert e.value.status == 401
        with pytest.raises(gtpcl.ServiceError) as e:
            client.grasps(None, depth)
        assert e.value.status == 422 and "needs an RGB image" in e.value.message
    finally:
        server.terminate()
        server.wait(10)
