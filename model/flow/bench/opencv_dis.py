"""OpenCV's DIS optical flow on the frames bench_flow wrote, for its side-by-side table.

For every ROOT/*/seq_*/img_NNN.png with a predecessor, runs the presets ultrafast, fast and
medium as `-dis.calc(cur, prev)` (flow on the current frame's grid pointing from where each
pixel was in the previous frame, the dataset's convention), writes dis_PRESET_NNN.flo beside
the frames and prints one JSON line per flow: {"dir", "t", "preset", "ms"} (median of --reps
timed calls). Needs opencv-python-headless (and its numpy).
"""
import argparse
import glob
import json
import os
import time

import cv2
import numpy as np

PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


def write_flo(path, flow):
    h, w = flow.shape[:2]
    with open(path, "wb") as f:
        np.array([202021.25], np.float32).tofile(f)
        np.array([w, h], np.int32).tofile(f)
        flow.astype(np.float32).tofile(f)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    cv2.setNumThreads(a.threads)
    seqs = sorted(glob.glob(os.path.join(a.root, "*", "seq_*")))
    for preset, code in PRESETS.items():
        dis = cv2.DISOpticalFlow_create(code)
        for d in seqs:
            imgs = sorted(glob.glob(os.path.join(d, "img_*.png")))
            grays = [cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2GRAY) for p in imgs]
            for t in range(1, len(grays)):
                times = []
                for _ in range(max(1, a.reps)):
                    t0 = time.perf_counter()
                    flow = -dis.calc(grays[t], grays[t - 1], None)
                    times.append((time.perf_counter() - t0) * 1e3)
                write_flo(os.path.join(d, f"dis_{preset}_{t:03d}.flo"), flow)
                print(json.dumps({"dir": d, "t": t, "preset": preset,
                                  "ms": sorted(times)[len(times) // 2]}))


if __name__ == "__main__":
    main()
