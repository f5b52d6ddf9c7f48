"""The teach scenario matrix: scheme x features x scene, three starts each.

Used by the rendered-scene tests (tests/app/test_teach_matrix.py), by bench/teach_matrix.py and
for the table in the README. Starts are (x [m], y [m], phi [deg]).
"""

from __future__ import annotations

STARTS = {
    "default": [(0.2, 0.8, -15.0), (0.3, -0.7, 20.0), (0.7, 0.2, 0.0)],
    "tags": [(0.3, -0.7, 20.0), (0.3, 0.6, -20.0), (0.6, 0.0, 0.0)],
    "lines": [(0.4, 0.6, -10.0), (0.3, -0.5, 15.0), (0.5, 0.1, 5.0)],
    "poster": [(0.4, 0.5, -10.0), (0.4, -0.5, 10.0), (0.6, 0.1, 0.0)],
}

#: (name, scene, scheme, features); every row must converge from every start of its scene to
#: <= 1 cm, <= 1 deg and <= 1 px (the acceptance criterion of the teach issue)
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
]

LIMITS = {"position_m": 0.01, "heading_deg": 1.0, "feature_px": 1.0}
