"""Loads an `rsu label --format kitti` export the way OpenPCDet's KITTI readers do and checks it
against the labels.json of the same run. Written from reading OpenPCDet's code
(pcdet/utils/object3d_kitti.py, calibration_kitti.py, box_utils.boxes3d_kitti_camera_to_lidar,
kitti_dataset.get_lidar); it imports nothing of OpenPCDet.

usage: check_kitti.py DIR/kitti LABELS_JSON

Prints one JSON line with what it loaded; exits non-zero naming the first convention broken.
"""
import json
import math
import sys
from pathlib import Path

import numpy as np


def fail(msg):
    print(f"check_kitti: {msg}", file=sys.stderr)
    sys.exit(1)


def get_calib(path):
    # calibration_kitti.get_calib_from_file: by line position, the key before ':' is ignored.
    lines = path.read_text().splitlines()
    if len(lines) < 7:
        fail(f"{path}: {len(lines)} lines, KITTI has 7")
    val = lambda i: np.array(lines[i].strip().split(" ")[1:], dtype=np.float32)
    p2 = val(2).reshape(3, 4)
    r0 = val(4).reshape(3, 3)
    v2c = val(5).reshape(3, 4)
    return p2, r0, v2c


def rect_to_lidar(pts_rect, r0, v2c):
    # Calibration.rect_to_lidar: invert [R0 | 0; 0 1] @ [V2C; 0 0 0 1].
    r0_ext = np.eye(4, dtype=np.float32)
    r0_ext[:3, :3] = r0
    v2c_ext = np.eye(4, dtype=np.float32)
    v2c_ext[:3, :] = v2c
    hom = np.hstack([pts_rect, np.ones((pts_rect.shape[0], 1), dtype=np.float32)])
    return (hom @ np.linalg.inv((r0_ext @ v2c_ext).T))[:, :3]


def get_objects(path):
    # object3d_kitti.Object3d: split on ' '; h, w, l = [8:11]; loc = [11:14]; ry = [14].
    objs = []
    for line in path.read_text().splitlines():
        f = line.strip().split(" ")
        if len(f) not in (15, 16):
            fail(f"{path}: line {line!r} has {len(f)} fields, KITTI has 15 (16 with a score)")
        box2d = [float(x) for x in f[4:8]]
        if box2d[3] - box2d[1] < 40:  # kitti eval MIN_HEIGHT (easy): lower boxes are ignored
            fail(f"{path}: 2D box {box2d} is lower than 40 px, the KITTI eval would ignore it")
        objs.append((f[0], float(f[3]), [float(x) for x in f[8:11]], [float(x) for x in f[11:14]],
                     float(f[14])))
    return objs


def main():
    root = Path(sys.argv[1])
    results = json.loads(Path(sys.argv[2]).read_text())["results"]
    manifest = json.loads((root / "manifest.json").read_text())
    if manifest["format"] != "kitti_object":
        fail(f"manifest format {manifest['format']}")
    ids = []
    for split in ("train", "val"):
        ids += [x.strip() for x in (root / "ImageSets" / f"{split}.txt").read_text().splitlines()]
    n_points = n_boxes = 0
    for seq, entry in manifest["sequences"].items():
        for sid, stamp in entry["frames"].items():
            pts = np.fromfile(root / "velodyne" / f"{sid}.bin", dtype=np.float32)
            if pts.size % 4:
                fail(f"{sid}.bin: {pts.size} floats, not rows of 4")
            pts = pts.reshape(-1, 4)
            if not np.isfinite(pts).all():
                fail(f"{sid}.bin: non-finite values")
            _, r0, v2c = get_calib(root / "calib" / f"{sid}.txt")
            objs = get_objects(root / "label_2" / f"{sid}.txt")
            ref = results.get(str(stamp), [])
            if len(objs) != len(ref):
                fail(f"{sid}: {len(objs)} objects, labels.json has {len(ref)}")
            if objs and sid not in ids:
                fail(f"{sid} has boxes but is in no ImageSets split")
            if not objs and sid in ids:
                fail(f"{sid} has no boxes but is listed (OpenPCDet's info generation fails)")
            for (name, alpha, hwl, loc, ry), r in zip(objs, ref):
                if r["detection_name"] == "car" and name != "Car":
                    fail(f"{sid}: type {name} for a car")
                h, w, l = hwl
                # box_utils.boxes3d_kitti_camera_to_lidar: bottom centre -> centre, heading.
                xyz = rect_to_lidar(np.array([loc], dtype=np.float32), r0, v2c)[0]
                xyz[2] += h / 2
                heading = -(ry + math.pi / 2)
                rw, rl, rh = r["size"]
                qw, qx, qy, qz = r["rotation"]
                yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
                if not np.allclose(list(xyz) + [l, w, h], list(r["translation"]) + [rl, rw, rh],
                                   atol=2e-3):
                    fail(f"{sid}: box {list(xyz) + [l, w, h]} is not labels.json's {r}")
                d = (heading - yaw + math.pi) % (2 * math.pi) - math.pi
                if abs(d) > 1e-4 or not -math.pi <= ry <= math.pi:
                    fail(f"{sid}: rotation_y {ry} gives heading {heading}, labels.json has {yaw}")
                want_alpha = -math.atan2(-r["translation"][1], r["translation"][0]) + ry
                da = (alpha - want_alpha + math.pi) % (2 * math.pi) - math.pi
                if abs(da) > 1e-4:
                    fail(f"{sid}: alpha {alpha}, OpenPCDet's formula gives {want_alpha}")
            n_points += pts.shape[0]
            n_boxes += len(objs)
    print(json.dumps({"frames": sum(len(e["frames"]) for e in manifest["sequences"].values()),
                      "listed": len(ids), "points": n_points, "boxes": n_boxes}))


if __name__ == "__main__":
    main()
