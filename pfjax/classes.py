"""nuScenes class lists, category mapping and ranges (docs/METHOD.md §1.4, §7)."""
from __future__ import annotations

# The 10 detection classes, nuScenes order; the label index the model predicts.
DETECTION_CLASSES = (
    "car", "truck", "construction_vehicle", "bus", "trailer",
    "barrier", "motorcycle", "bicycle", "pedestrian", "traffic_cone",
)
# The 7 tracking classes (tracking_nips_2019).
TRACKING_CLASSES = ("car", "truck", "bus", "trailer", "motorcycle", "bicycle", "pedestrian")
TRACKING_LABELS = tuple(DETECTION_CLASSES.index(c) for c in TRACKING_CLASSES)

# Evaluation class ranges in metres (tracking_nips_2019 / detection_cvpr_2019).
CLASS_RANGE = {
    "car": 50, "truck": 50, "bus": 50, "trailer": 50, "construction_vehicle": 50,
    "pedestrian": 40, "motorcycle": 40, "bicycle": 40, "traffic_cone": 30, "barrier": 30,
}

# Point-cloud range the reference points are normalised by, and PETR's position range.
PC_RANGE = (-51.2, -51.2, -5.0, 51.2, 51.2, 3.0)
POSITION_RANGE = (-61.2, -61.2, -10.0, 61.2, 61.2, 10.0)


def category_to_detection_name(category_name: str) -> str | None:
    """nuScenes category name -> detection class, as the devkit's ``category_to_detection_name``."""
    mapping = {
        "movable_object.barrier": "barrier",
        "vehicle.bicycle": "bicycle",
        "vehicle.bus.bendy": "bus",
        "vehicle.bus.rigid": "bus",
        "vehicle.car": "car",
        "vehicle.construction": "construction_vehicle",
        "vehicle.motorcycle": "motorcycle",
        "human.pedestrian.adult": "pedestrian",
        "human.pedestrian.child": "pedestrian",
        "human.pedestrian.construction_worker": "pedestrian",
        "human.pedestrian.police_officer": "pedestrian",
        "movable_object.trafficcone": "traffic_cone",
        "vehicle.trailer": "trailer",
        "vehicle.truck": "truck",
    }
    return mapping.get(category_name)


# The camera channels, in the order the loader stacks them.
CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
