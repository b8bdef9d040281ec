#!/usr/bin/env python3
"""The thesis grasp pipeline, straightforwardly in Python + OpenCV, on the frames that
`tidyarm-sim bench-grasp` rendered (frames/index.json), for the runtime comparison.

adaptive mean threshold 5x5 (BINARY_INV, offset C) -> CLOSE 5x5 -> external contours ->
min-area rectangle -> per object: contour pixels, HoughLinesP with both thesis parameter sets ->
parallel pairs -> overlap on the mid-line -> projection onto the table (undistortPoints,
ray-plane) -> distance < max opening, overlap > jaw width -> longest overlap wins.

Single-threaded (cv2.setNumThreads(1)). Prints JSON: per-scene median/p99 ms and the selected
grasp (x, y, yaw in the table frame) per frame.
"""
import argparse
import json
import math
import os
import sys
import time

import cv2
import numpy as np


def load_index(path):
    with open(path) as f:
        return json.load(f)


class Cam:
    def __init__(self, ix):
        c = ix["camera"]
        self.K = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1]], dtype=np.float64)
        self.dist = np.array(c["dist"], dtype=np.float64)
        t_bc = np.array(c["T_base_camera"], dtype=np.float64).reshape(4, 4)
        t_bt = np.array(ix["T_base_table"], dtype=np.float64).reshape(4, 4)
        t_tc = np.linalg.inv(t_bt) @ t_bc
        self.R = t_tc[:3, :3]
        self.o = t_tc[:3, 3]

    def to_table(self, pts_px, h=0.0):
        pts = np.asarray(pts_px, dtype=np.float64).reshape(-1, 1, 2)
        n = cv2.undistortPoints(pts, self.K, self.dist).reshape(-1, 2)
        d = (self.R @ np.hstack([n, np.ones((len(n), 1))]).T).T
        t = (h - self.o[2]) / d[:, 2]
        return self.o[:2] + d[:, :2] * t[:, None]


STAGES = ("threshold", "close", "contours", "boxes", "hough", "pairing")


def plan(gray, ix, cam, st):
    """The thesis plan of one frame; adds each stage's seconds to st[stage]."""
    clock = time.perf_counter
    t0 = clock()
    block = ix["threshold_block_px"]
    b = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, block, ix["threshold_offset"])
    t1 = clock()
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (ix["close_kernel_px"], ix["close_kernel_px"]))
    closed = cv2.morphologyEx(b, cv2.MORPH_CLOSE, k)
    t2 = clock()
    contours, _ = cv2.findContours(closed, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    t3 = clock()
    st["threshold"] += t1 - t0
    st["close"] += t2 - t1
    st["contours"] += t3 - t2
    h_img, w_img = gray.shape
    max_area = ix["max_object_area_frac"] * w_img * h_img
    margin = ix["border_margin_px"]
    cos_tol = math.cos(math.radians(ix["parallel_tol_deg"]))
    best = None
    for c in contours:
        if len(c) < 8:
            continue
        area = cv2.contourArea(c)
        if area < ix["min_object_area_px"] or area > max_area:
            continue
        cv2.minAreaRect(c)
        x, y, w, h = cv2.boundingRect(c)
        t4 = clock()
        img = np.zeros((h + 4, w + 4), np.uint8)
        p = c.reshape(-1, 2)
        img[p[:, 1] - y + 2, p[:, 0] - x + 2] = 255
        segs = []
        for rho, th, thr, minl, gap in ix["hough"]:
            lines = cv2.HoughLinesP(img, rho, math.radians(th), int(thr), minLineLength=minl, maxLineGap=gap)
            if lines is None:
                continue
            for l in lines.reshape(-1, 4):
                s = (l[0] + x - 2.0, l[1] + y - 2.0, l[2] + x - 2.0, l[3] + y - 2.0)
                if min(s[0], s[2]) < margin or min(s[1], s[3]) < margin or max(s[0], s[2]) > w_img - 1 - margin or max(s[1], s[3]) > h_img - 1 - margin:
                    continue
                segs.append(s)
        t5 = clock()
        for i in range(len(segs)):
            a = segs[i]
            da = np.array([a[2] - a[0], a[3] - a[1]])
            da /= np.linalg.norm(da)
            for j in range(i + 1, len(segs)):
                bb = segs[j]
                db = np.array([bb[2] - bb[0], bb[3] - bb[1]])
                db /= np.linalg.norm(db)
                cth = float(da @ db)
                if abs(cth) < cos_tol:
                    continue
                if cth < 0:
                    db = -db
                m = da + db
                m /= np.linalg.norm(m)
                c0 = 0.25 * np.array([a[0] + a[2] + bb[0] + bb[2], a[1] + a[3] + bb[1] + bb[3]])
                ta = sorted([float((np.array(a[0:2]) - c0) @ m), float((np.array(a[2:4]) - c0) @ m)])
                tb = sorted([float((np.array(bb[0:2]) - c0) @ m), float((np.array(bb[2:4]) - c0) @ m)])
                lo, hi = max(ta[0], tb[0]), min(ta[1], tb[1])
                if hi - lo <= 0:
                    continue

                def at(s, d, t):
                    p0 = np.array(s[0:2])
                    k_ = (t - float((p0 - c0) @ m)) / float(d @ m)
                    return p0 + d * k_

                pts = [c0 + m * lo, c0 + m * hi, at(a, da, lo), at(a, da, hi), at(bb, db, lo), at(bb, db, hi)]
                tp = cam.to_table(pts)
                e = tp[1] - tp[0]
                L = float(np.linalg.norm(e))
                if L < 1e-9:
                    continue
                eu = e / L
                am = 0.5 * (tp[2] + tp[3])
                bm = 0.5 * (tp[4] + tp[5])
                dv = bm - am
                D = abs(eu[0] * dv[1] - eu[1] * dv[0])
                if D < ix["max_opening_m"] and D > ix["min_pair_distance_m"] and L > ix["pad_width_m"]:
                    if best is None or L > best[0]:
                        mid = 0.5 * (tp[0] + tp[1])
                        yaw = math.atan2(eu[1], eu[0]) + math.pi / 2
                        yaw = (yaw + math.pi / 2) % math.pi - math.pi / 2
                        best = (L, [float(mid[0]), float(mid[1]), yaw])
        t6 = clock()
        st["boxes"] += t4 - t3
        st["hough"] += t5 - t4
        st["pairing"] += t6 - t5
        t3 = t6
    st["boxes"] += clock() - t3
    return None if best is None else best[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("index")
    ap.add_argument("--repeat", type=int, default=10)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    ix = load_index(a.index)
    cam = Cam(ix)
    root = os.path.dirname(a.index)
    per_scene = {}
    per_scene_stages = {}
    selected = []
    for fr in ix["frames"]:
        gray = cv2.imread(os.path.join(root, fr["file"]), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            print(f"unable to read {fr['file']}", file=sys.stderr)
            sys.exit(1)
        sel = None
        st = per_scene_stages.setdefault(fr["scene"], {k: 0.0 for k in STAGES})
        for r in range(a.repeat):
            t0 = time.perf_counter()
            s = plan(gray, ix, cam, st)
            per_scene.setdefault(fr["scene"], []).append((time.perf_counter() - t0) * 1e3)
            if r == 0:
                sel = s
        selected.append(sel)
    timings = []
    for scene, v in per_scene.items():
        v = sorted(v)
        q = lambda f: v[int(round((len(v) - 1) * f))]
        timings.append({"scene": scene, "median_ms": q(0.5), "p99_ms": q(0.99), "mean_ms": sum(v) / len(v), "n": len(v)})
    stages = []
    for scene, st in per_scene_stages.items():
        v = per_scene[scene]
        total = sum(v) / 1e3
        named = sum(st.values())
        parts = {k: {"mean_ms": 1e3 * x / len(v), "fraction": x / total} for k, x in st.items()}
        parts["other"] = {"mean_ms": 1e3 * max(total - named, 0.0) / len(v), "fraction": max(total - named, 0.0) / total}
        stages.append({"scene": scene, "method": "thesis, Python + OpenCV", "mean_total_ms": 1e3 * total / len(v), "stages": parts})
    out = {"opencv": cv2.__version__, "python": sys.version.split()[0], "numpy": np.__version__, "timings": timings, "stages": stages, "selected": selected}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
