"""Validates `rsu label --format openlabel` files against the ASAM OpenLABEL 1.0.0 JSON schema (the
one Vicomtech's VCD library ships as vcd/schema.py; loaded from that file alone, without importing
the library) and compares their cuboids with the labels.json of the same run.

usage: check_openlabel.py FILE.json LABELS_JSON

Prints one JSON line with what it checked; exits non-zero naming the first problem.
"""
import importlib.util
import json
import math
import sys
from pathlib import Path

import jsonschema


def fail(msg):
    print(f"check_openlabel: {msg}", file=sys.stderr)
    sys.exit(1)


def openlabel_schema():
    spec = importlib.util.find_spec("vcd")
    if spec is None or not spec.submodule_search_locations:
        fail("the vcd package is not installed (tests/python/nodeps-requirements.txt)")
    path = Path(list(spec.submodule_search_locations)[0]) / "schema.py"
    mod_spec = importlib.util.spec_from_file_location("vcd_schema_only", path)
    mod = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(mod)
    if mod.openlabel_schema_version != "1.0.0":
        fail(f"vcd ships OpenLABEL schema {mod.openlabel_schema_version}, not 1.0.0")
    return mod.openlabel_schema


def main():
    doc = json.loads(Path(sys.argv[1]).read_text())
    results = json.loads(Path(sys.argv[2]).read_text())["results"]
    validator = jsonschema.Draft7Validator(openlabel_schema())
    errors = sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        fail(f"{len(errors)} schema errors; first at /{'/'.join(map(str, e.absolute_path))}: {e.message}")
    ol = doc["openlabel"]
    frames = ol["frames"]
    if sorted(f["frame_properties"]["sample_token"] for f in frames.values()) != sorted(results):
        fail("the frames are not labels.json's frames")
    n_boxes = 0
    tracks = {}
    for f in frames.values():
        token = f["frame_properties"]["sample_token"]
        if abs(f["frame_properties"]["timestamp"] - int(token) * 1e-9) > 1e-6:
            fail(f"frame {token}: timestamp {f['frame_properties']['timestamp']}")
        ref = results[token]
        objs = f.get("objects", {})
        if len(objs) != len(ref):
            fail(f"frame {token}: {len(objs)} objects, labels.json has {len(ref)}")
        # Match by centre (order inside a frame is not kept by a JSON object).
        for uid, o in objs.items():
            (c,) = o["object_data"]["cuboid"]
            x, y, z, qx, qy, qz, qw, l, w, h = c["val"]
            yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
            match = [r for r in ref if max(abs(a - b) for a, b in zip(r["translation"], (x, y, z))) < 1e-6]
            if not match:
                fail(f"frame {token}: cuboid at {(x, y, z)} is in no labels.json box")
            r = match[0]
            rw, rl, rh = r["size"]
            rq = r["rotation"]
            ryaw = math.atan2(2 * (rq[0] * rq[3] + rq[1] * rq[2]), 1 - 2 * (rq[2] ** 2 + rq[3] ** 2))
            d = (yaw - ryaw + math.pi) % (2 * math.pi) - math.pi
            if max(abs(l - rl), abs(w - rw), abs(h - rh)) > 1e-9 or abs(d) > 1e-9:
                fail(f"frame {token}: cuboid {c['val']} is not {r}")
            if uid not in ol["objects"]:
                fail(f"object {uid} of frame {token} is not in openlabel.objects")
            if r.get("track_id") is not None:
                if tracks.setdefault(r["track_id"], uid) != uid:
                    fail(f"track {r['track_id']} has two object uuids")
            n_boxes += 1
    print(json.dumps({"frames": len(frames), "objects": len(ol["objects"]), "boxes": n_boxes,
                      "tracks": len(tracks)}))


if __name__ == "__main__":
    main()
