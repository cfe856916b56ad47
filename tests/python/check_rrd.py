"""Independent check of a scenefilter .rrd with the rerun-sdk Python package (0.36).

Usage: python3 tests/python/check_rrd.py FILE.rrd MIN_FRAMES [--ground-truth]
           [--ground-truth-images] [--ground-truth-scalars] [--no-prediction] [--flow]

Asserts that the recording holds the entities scenefilter logs, each with the archetype
components it should have, on the `frame` and `ros_time` timelines, with at least
MIN_FRAMES rows of the per-frame entities; that the Pinhole's resolution is the size of
the images under it; and, with --ground-truth-scalars, that metrics/miou, metrics/abs_rel
and metrics/position_error_m have MIN_FRAMES values each, in range.

  --ground-truth          world/trajectory/ground_truth (LineStrips3D)
  --ground-truth-images   world/camera/ground_truth/{segmentation,depth}
  --ground-truth-scalars  the per-frame scores against ground truth
  --no-prediction         a bag looked at without the network (bag_replay --rerun): no
                          predicted segmentation, depth, trajectory or metrics
  --flow                  flow (Image): the flow the network ran with, on the colour wheel

Prints one line per entity and exits non-zero listing every missing piece.
"""

import math
import sys

from rerun.experimental import RrdReader

WORLD = {"/world": (["ViewCoordinates:xyz", "AnnotationContext:context"], True)}
CAMERA = {
    # entity: (components that must appear, static?)
    "/world/camera": (["Transform3D:translation", "Transform3D:quaternion", "Pinhole:image_from_camera",
                       "Pinhole:resolution"], False),
    "/world/camera/image": (["Image:buffer", "Image:format"], False),
}
PREDICTION = {
    "/world/camera/segmentation": (["SegmentationImage:buffer", "SegmentationImage:format"], False),
    "/world/camera/depth": (["DepthImage:buffer", "DepthImage:format", "DepthImage:meter"], False),
    "/world/trajectory/predicted": (["LineStrips3D:strips"], False),
}
FLOW = {"/flow": (["Image:buffer", "Image:format"], False)}
GROUND_TRUTH = {"/world/trajectory/ground_truth": (["LineStrips3D:strips"], False)}
GROUND_TRUTH_IMAGES = {
    "/world/camera/ground_truth/segmentation": (["SegmentationImage:buffer", "SegmentationImage:format"], False),
    "/world/camera/ground_truth/depth": (["DepthImage:buffer", "DepthImage:format", "DepthImage:meter"], False),
}
# name: (lowest, highest) allowed value
GROUND_TRUTH_SCALARS = {
    "/metrics/miou": (0.0, 1.0),
    "/metrics/abs_rel": (0.0, math.inf),
    "/metrics/position_error_m": (0.0, math.inf),
}


def main() -> int:
    path, min_frames = sys.argv[1], int(sys.argv[2])
    flags = set(sys.argv[3:])
    known = {"--ground-truth", "--ground-truth-images", "--ground-truth-scalars", "--no-prediction",
             "--flow"}
    if flags - known:
        print(f"unknown flags {sorted(flags - known)}; known: {sorted(known)}")
        return 2
    expected = {**WORLD, **CAMERA}
    if "--no-prediction" not in flags:
        expected.update(PREDICTION)
    if "--flow" in flags:
        expected.update(FLOW)
    if "--ground-truth" in flags:
        expected.update(GROUND_TRUTH)
    if "--ground-truth-images" in flags:
        expected.update(GROUND_TRUTH_IMAGES)

    seen: dict[str, set[str]] = {}
    rows: dict[str, int] = {}
    timelines: dict[str, set[str]] = {}
    scalars: dict[str, list[float]] = {}
    resolutions: set[tuple[float, float]] = set()
    image_sizes: set[tuple[float, float]] = set()
    for chunk in RrdReader(path).stream().to_chunks():
        entity = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        names = set(batch.schema.names)
        seen.setdefault(entity, set()).update(names)
        if chunk.is_static:
            continue
        rows[entity] = rows.get(entity, 0) + chunk.num_rows
        timelines.setdefault(entity, set()).update(chunk.timeline_names)
        if "Scalars:scalars" in names:
            for row in batch.column("Scalars:scalars").to_pylist():
                scalars.setdefault(entity, []).extend(row or [])
        if "Pinhole:resolution" in names:
            for row in batch.column("Pinhole:resolution").to_pylist():
                for res in row or []:
                    resolutions.add((float(res[0]), float(res[1])))
        for fmt_name in ("Image:format", "SegmentationImage:format", "DepthImage:format"):
            if entity.startswith("/world/camera/") and fmt_name in names:
                for row in batch.column(fmt_name).to_pylist():
                    for fmt in row or []:
                        image_sizes.add((float(fmt["width"]), float(fmt["height"])))

    failures = []
    for entity, (components, static) in expected.items():
        have = seen.get(entity, set())
        missing = [c for c in components if c not in have]
        if missing:
            failures.append(f"{entity}: missing {missing} (has {sorted(have)})")
            continue
        if static is not True:
            if rows.get(entity, 0) < min_frames:
                failures.append(f"{entity}: {rows.get(entity, 0)} rows, expected at least {min_frames}")
            if not {"frame", "ros_time"} <= timelines.get(entity, set()):
                failures.append(f"{entity}: timelines {sorted(timelines.get(entity, set()))} lack frame/ros_time")
        print(f"ok {entity}: {rows.get(entity, 0)} rows")

    # The images sit in the pinhole's image plane only if they have its resolution.
    if not resolutions:
        failures.append("no Pinhole resolution logged")
    elif not image_sizes <= resolutions:
        failures.append(f"image sizes {sorted(image_sizes)} differ from the Pinhole's {sorted(resolutions)}")
    else:
        print(f"ok pinhole {sorted(resolutions)} matches the images")

    metrics = sorted(e for e in seen if e.startswith("/metrics/"))
    if "--no-prediction" not in flags and not metrics:
        failures.append("no /metrics/* scalars")
    for e in metrics:
        if "Scalars:scalars" not in seen[e]:
            failures.append(f"{e}: no Scalars component")
    print(f"scalars: {metrics}")
    if "--ground-truth-scalars" in flags:
        for e, (lo, hi) in GROUND_TRUTH_SCALARS.items():
            values = scalars.get(e, [])
            bad = [v for v in values if not (lo <= v <= hi) or math.isnan(v)]
            if len(values) < min_frames:
                failures.append(f"{e}: {len(values)} values, expected at least {min_frames}")
            elif bad:
                failures.append(f"{e}: values out of [{lo}, {hi}]: {bad[:5]}")
            else:
                print(f"ok {e}: {len(values)} values in [{min(values):.4g}, {max(values):.4g}]")
    for f in failures:
        print("FAIL", f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
