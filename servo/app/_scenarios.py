"""The teach scenario matrix: scheme x features x scene, three starts each, and its acceptance limits.

Used by the rendered-scene tests (tests/app/test_teach.py), by bench/teach_matrix.py and for
the table in the README. Starts are (x [m], y [m], phi [deg]).
"""

from __future__ import annotations

import math
from dataclasses import replace

STARTS = {
    "default": [(0.2, 0.8, -15.0), (0.3, -0.7, 20.0), (0.7, 0.2, 0.0)],
    "tags": [(0.3, -0.7, 20.0), (0.3, 0.6, -20.0), (0.6, 0.0, 0.0)],
    "lines": [(0.4, 0.6, -10.0), (0.3, -0.5, 15.0), (0.5, 0.1, 5.0)],
    "poster": [(0.4, 0.5, -10.0), (0.4, -0.5, 10.0), (0.6, 0.1, 0.0)],
}

#: (name, scene, scheme, features)
MATRIX = [
    ("ibvs-dots", "default", "ibvs", "dots"),
    ("ibvs-tags", "tags", "ibvs", "tags"),
    ("ibvs-lines", "lines", "ibvs", "lines"),
    ("ibvs-regions", "default", "ibvs", "regions"),
    ("pbvs-tags", "tags", "pbvs", "tags"),
    ("hybrid-tags", "default", "hybrid", "tags"),
    ("hybrid-keypoints", "poster", "hybrid", "keypoints"),
    ("ibvs-keypoints", "poster", "ibvs", "keypoints"),
    ("ibvs-ellipse", "default", "ibvs", "ellipse"),
    ("ibvs-segments", "default", "ibvs", "segments"),
    ("ibvs-luminance", "poster", "ibvs", "luminance"),
    ("ibvs-dots-pan", "default", "ibvs", "dots"),
]

#: a row's robot when it is not its scene's: the fields changed on the scene's robot. The pan row:
#: a pan joint under the camera, ±60° (the bearing of the target from the starts below reaches
#: 33-54°), 90°/s
ROW_ROBOT: dict[str, dict] = {
    "ibvs-dots-pan": {"pan_joint": True, "pan_limit": math.radians(60.0), "pan_rate_max": math.radians(90.0)},
}

#: a row's starts when they are not its scene's. The pan row: starts whose approach path turns
#: the fixed camera away from the dots (they leave the image for 27-64 steps of the base-only
#: run; ``tests/app/test_teach.py`` checks it)
ROW_STARTS: dict[str, list[tuple[float, float, float]]] = {
    "ibvs-dots-pan": [(0.2, 0.8, -15.0), (0.5, 1.0, -15.0), (0.8, -1.0, 15.0)],
}


def row_starts(name: str, scene: str) -> list[tuple[float, float, float]]:
    """The three starts of a row (x [m], y [m], phi [deg])."""
    return ROW_STARTS.get(name, STARTS[scene])


def row_robot(name: str, scene):
    """The robot of a row on ``scene`` (a :class:`vservo.scenes.Scene`): the scene's, or as ``ROW_ROBOT`` says."""
    return replace(scene.robot, **ROW_ROBOT.get(name, {}))


#: The acceptance limits of each row: final position [m] and heading [deg] errors against the true
#: goal (no IBVS or 2½D stop rule looks at them; PBVS's heading limit is tighter than its heading
#: test), and the stop rules that may end the row's runs (a run ended by another rule fails). The
#: final feature error is checked against the threshold of the rule that ended the run (the
#: summary's figure must be the one the rule checked), not against a tighter pixel limit: a run
#: stops at the first step under the threshold, so its final error lies anywhere from one step's
#: decrease below the threshold up to the threshold itself. In the rendered atlas (docs/atlas.md,
#: 500 runs a row, measured on an AVX-512 CPU) up to 45 % of a row's ``feature_threshold`` stops
#: end above 0.27 px (the threshold is 0.3; lines 45 %, segments 22 %, hybrid tags 21 %, dots 8 %)
#: and up to 63 % of its ``settled`` ones above 0.8 px (1 px; hybrid tags 63 %, segments 18 %,
#: lines 13 %): the pixel limits that stood here
#: until session 15 tested the phase of the last step, and six runs of unchanged code failed them
#: when the CPU changed (AVX2 instead of AVX-512: other last bits, another draw of the chaotic
#: approach; README).
ACCEPT = {
    # points (the matrix's runs measured 0.22-0.24 px at the stop)
    "ibvs-dots": {"position_m": 0.005, "heading_deg": 0.5, "stop_rules": ("feature_threshold",)},
    "ibvs-tags": {"position_m": 0.005, "heading_deg": 0.5, "stop_rules": ("feature_threshold",)},
    # lines mostly settle (the command dies out at 0.3-0.86 px: a local minimum of the 2-DOF law)
    "ibvs-lines": {
        "position_m": 0.005,
        "heading_deg": 0.5,
        "stop_rules": ("feature_threshold", "settled"),
    },
    "ibvs-regions": {"position_m": 0.005, "heading_deg": 0.5, "stop_rules": ("feature_threshold",)},
    # PBVS stops on its estimated pose (2 mm, 0.17 deg); pixels are a sanity bound of 1 px
    "pbvs-tags": {"position_m": 0.005, "heading_deg": 0.15, "stop_rules": ("pose_threshold",)},
    "hybrid-tags": {
        "position_m": 0.005,
        "heading_deg": 0.5,
        "stop_rules": ("feature_threshold", "settled"),
    },
    # ORB keypoints are ~0.8 px noisy: the error hovers just below the 0.8 px stop threshold
    "hybrid-keypoints": {
        "position_m": 0.01,
        "heading_deg": 0.5,
        "stop_rules": ("feature_threshold", "settled"),
    },
    "ibvs-keypoints": {
        "position_m": 0.01,
        "heading_deg": 0.5,
        "stop_rules": ("feature_threshold", "settled"),
    },
    # the disk's ellipse: as regions (measured 1.1-2.0 mm, 0.05-0.15 deg, 0.23-0.25 px at the stop)
    "ibvs-ellipse": {"position_m": 0.005, "heading_deg": 0.5, "stop_rules": ("feature_threshold",)},
    # frame corners from edge intersections: a start may settle at 0.32 px (the 2-DOF local minimum)
    # (measured: 0.68-1.95 mm, 0.04-0.13 deg, 0.22-0.32 px)
    "ibvs-segments": {
        "position_m": 0.005,
        "heading_deg": 0.5,
        "stop_rules": ("feature_threshold", "settled"),
    },
    # photometric: the lateral offset the poster localization leaves at the handoff stays
    # (measured 2.6-5.3 mm, 0.08-0.28 deg, 0.20-0.29 px of ECC misalignment at the stop)
    "ibvs-luminance": {
        "position_m": 0.01,
        "heading_deg": 0.5,
        "stop_rules": ("feature_threshold", "settled"),
    },
    # dots with the pan keeping them in view on the approach, back at 0 for the handoff: as the
    # dots row (the 2-DOF servo phase), the pan within 0.01 deg of 0 at the stop (measured
    # 0.8-1.8 mm, 0.04-0.13 deg, 0.07-0.21 px)
    "ibvs-dots-pan": {"position_m": 0.005, "heading_deg": 0.5, "stop_rules": ("feature_threshold",)},
}

#: (row, start index) -> why the row fails from that start (tests: xfail(strict=True); README)
#: (empty: hybrid-keypoints start 0 timed out at ~1.3 px while the approach localized on the
#: poster's keypoints alone, which left a lateral offset at the handoff; with the aligned
#: homography every start converges, 6 of 6 seeds each)
XFAIL: dict[tuple[str, int], str] = {}
