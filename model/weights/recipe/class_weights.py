"""The cross-entropy class weights of the shipped weights' training (`loss.class_weights` in
recipe/*.json): the square root of median frequency over frequency, clamped to [0.25, 5], from
every third segmentation image of frames 0-19 of sequences 0-39 of the training towns.

    pip install numpy pillow && python3 class_weights.py DATA
"""
import glob
import sys

import numpy as np
from PIL import Image

NAMES = ("Building Fence Other Pedestrian Pole RoadLine Road SideWalk Vegetation Vehicles Wall "
         "TrafficSign Sky Ground Bridge RailTrack GuardRail TrafficLight Static Dynamic Water "
         "Terrain").split()

root = sys.argv[1] if len(sys.argv) > 1 else "DATA"
files = sorted(glob.glob(f"{root}/Town0[134567]/seq_00[0-3]?/segmentation_0[01]?.png"))[::3]
counts = np.zeros(len(NAMES))
for f in files:
    # The layout's class id: the red channel minus 1, clamped at 0.
    ids = np.clip(np.array(Image.open(f))[:, :, 0].astype(int) - 1, 0, None)
    counts += np.bincount(ids.ravel(), minlength=23)[: len(NAMES)]
freq = counts / counts.sum()
present = freq > 0
median = np.median(freq[present])
weights = np.where(present, np.clip(np.sqrt(median / np.maximum(freq, 1e-12)), 0.25, 5.0), 1.0)
for name, f, w in zip(NAMES, freq, weights):
    print(f"{name:12s} {f:.5f} {w:.2f}")
print(f"{len(files)} images")
print("[" + ", ".join(f"{w:.2f}" for w in weights) + "]")
