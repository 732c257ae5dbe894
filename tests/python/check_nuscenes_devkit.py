"""Loads `rsu label` output with nuscenes-devkit 1.2.0's own loader and box classes, the first
step of its detection and tracking evaluations: `load_prediction` with `DetectionBox` on
labels.json and with `TrackingBox` (under the tracking_nips_2019 config) on
nuscenes-tracking/results.json. Every box passes the devkit's field checks or the script fails.

The devkit's top-level package imports its rendering stack (opencv, matplotlib, scikit-learn,
Pillow, tqdm, cachetools), which loading results never calls; those modules are replaced by empty
stand-ins so the test venv needs none of them. The loaders and box classes are the devkit's own.

usage: check_nuscenes_devkit.py LABELS_JSON TRACKING_JSON   (prints one JSON line)
"""
import json
import sys
import types

RENDERING_ONLY = ["cv2", "matplotlib", "matplotlib.pyplot", "matplotlib.axes", "matplotlib.patches",
                  "matplotlib.backends", "matplotlib.backends.backend_agg", "sklearn",
                  "sklearn.metrics", "PIL", "tqdm", "cachetools"]


class StandIn(types.ModuleType):
    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return StandIn(f"{self.__name__}.{name}")

    def __call__(self, *args, **kwargs):
        return StandIn("call")

    def __mro_entries__(self, bases):
        return (object,)


for name in RENDERING_ONLY:
    sys.modules.setdefault(name, StandIn(name))

from nuscenes.eval.common.config import config_factory  # noqa: E402
from nuscenes.eval.common.loaders import load_prediction  # noqa: E402
from nuscenes.eval.detection.data_classes import DetectionBox  # noqa: E402
from nuscenes.eval.tracking.data_classes import TrackingBox  # noqa: E402


def main():
    det_cfg = config_factory("detection_cvpr_2019")
    det, det_meta = load_prediction(sys.argv[1], det_cfg.max_boxes_per_sample, DetectionBox, verbose=False)
    trk_cfg = config_factory("tracking_nips_2019")  # sets the tracking names TrackingBox accepts
    trk, _ = load_prediction(sys.argv[2], trk_cfg.max_boxes_per_sample, TrackingBox, verbose=False)
    tracks = {b.tracking_id for t in trk.sample_tokens for b in trk[t]}
    print(json.dumps({
        "detection_samples": len(det.sample_tokens),
        "detection_boxes": sum(len(det[t]) for t in det.sample_tokens),
        "tracking_samples": len(trk.sample_tokens),
        "tracking_boxes": sum(len(trk[t]) for t in trk.sample_tokens),
        "tracks": len(tracks),
        "meta_use_lidar": det_meta.get("use_lidar"),
    }))


if __name__ == "__main__":
    main()
