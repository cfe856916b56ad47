"""Independent check of a scenefilter .rrd with the rerun-sdk Python package (0.36).

Usage: python3 tests/python/check_rrd.py FILE.rrd MIN_FRAMES [--ground-truth]

Asserts that the recording holds the entities scenefilter logs, each with the archetype
components it should have, on the `frame` and `ros_time` timelines, with at least
MIN_FRAMES rows of the per-frame entities. Prints one line per entity and exits non-zero
on the first missing piece.
"""

import sys

from rerun.experimental import RrdReader

EXPECTED = {
    # entity: (components that must appear, static?)
    "/world": (["ViewCoordinates:xyz"], True),
    "/world/camera": (["Transform3D:translation", "Transform3D:quaternion", "Pinhole:image_from_camera",
                       "Pinhole:resolution"], False),
    "/world/camera/image": (["Image:buffer", "Image:format"], False),
    "/world/camera/segmentation": (["SegmentationImage:buffer", "SegmentationImage:format",
                                    "AnnotationContext:context"], None),
    "/world/camera/depth": (["DepthImage:buffer", "DepthImage:format", "DepthImage:meter"], False),
    "/world/trajectory/predicted": (["LineStrips3D:strips"], False),
}
GROUND_TRUTH = {"/world/trajectory/ground_truth": (["LineStrips3D:strips"], False)}


def main() -> int:
    path, min_frames = sys.argv[1], int(sys.argv[2])
    expected = dict(EXPECTED)
    if "--ground-truth" in sys.argv:
        expected.update(GROUND_TRUTH)
    seen: dict[str, set[str]] = {}
    rows: dict[str, int] = {}
    timelines: dict[str, set[str]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        entity = str(chunk.entity_path)
        names = {f.name for f in chunk.to_record_batch().schema}
        seen.setdefault(entity, set()).update(names)
        if not chunk.is_static:
            rows[entity] = rows.get(entity, 0) + chunk.num_rows
            timelines.setdefault(entity, set()).update(chunk.timeline_names)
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
    metrics = [e for e in seen if e.startswith("/metrics/")]
    if not metrics:
        failures.append("no /metrics/* scalars")
    for e in metrics:
        if "Scalars:scalars" not in seen[e]:
            failures.append(f"{e}: no Scalars component")
    print(f"scalars: {sorted(metrics)}")
    for f in failures:
        print("FAIL", f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
