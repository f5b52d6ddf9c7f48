"""vision: SE(3) geometry, the camera model and calibration files, image -> measurements, pose.

Imports nothing else of vservo: usable alone.
"""

from ._camera import CalibrationError, Camera, load_camera, save_camera
from ._dots import DotSet, circle_centre, detect_dots, ellipse_conic
from ._ellipse import EllipseMeasure, ellipse_of_region, measure_ellipse
from ._geometry import (
    SE3,
    Mat,
    Vec,
    as_pose,
    exp_twist,
    inv_T,
    log_T,
    make_T,
    rot_x,
    rot_y,
    rot_z,
    skew,
    thetau,
    thetau_to_R,
    twist_transform,
    wrap_angle,
)
from ._image import as_gray, check_image
from ._keypoints import KeypointMatcher, KeypointMatches, detect_keypoints
from ._klt import KLTTracker, TrackState
from ._lines import LineMatch, LineSet, detect_lines, line_from_points, match_lines, nearest_representative
from ._measurement import (
    Measurement,
    associate_nearest,
    keypoint_reference,
    measure_dots,
    measure_keypoints,
    measure_lines,
    measure_regions,
    measure_tags,
    predict_uv,
)
from ._pose import (
    HomographySolution,
    PnPResult,
    PoseSolution,
    decompose_homography,
    estimate_homography,
    solve_pnp,
    solve_pnp_tag,
    tag_object_points,
)
from ._regions import Region, match_regions, normalized_area_features, segment_regions
from ._tags import TAG_FAMILIES, TagSet, detect_tags, refine_quad_edges, tag_corner_ids
from ._vanishing import line_intersections, segments_from_corners, vanishing_point

__all__ = [
    "SE3",
    "Mat",
    "Vec",
    "CalibrationError",
    "Camera",
    "as_pose",
    "exp_twist",
    "inv_T",
    "load_camera",
    "log_T",
    "make_T",
    "rot_x",
    "rot_y",
    "rot_z",
    "save_camera",
    "skew",
    "thetau",
    "thetau_to_R",
    "twist_transform",
    "wrap_angle",
    # image features (issue 3)
    "as_gray",
    "check_image",
    "DotSet",
    "detect_dots",
    "circle_centre",
    "ellipse_conic",
    "TAG_FAMILIES",
    "TagSet",
    "detect_tags",
    "refine_quad_edges",
    "tag_corner_ids",
    "KeypointMatcher",
    "KeypointMatches",
    "detect_keypoints",
    "KLTTracker",
    "TrackState",
    "LineSet",
    "LineMatch",
    "detect_lines",
    "match_lines",
    "line_from_points",
    "nearest_representative",
    "Region",
    "segment_regions",
    "match_regions",
    "normalized_area_features",
    "Measurement",
    "measure_dots",
    "measure_tags",
    "measure_lines",
    "measure_regions",
    "measure_keypoints",
    "keypoint_reference",
    "predict_uv",
    "associate_nearest",
    "PoseSolution",
    "PnPResult",
    "solve_pnp",
    "solve_pnp_tag",
    "tag_object_points",
    "HomographySolution",
    "estimate_homography",
    "decompose_homography",
    # ellipse, vanishing points, line intersections (issue 14)
    "EllipseMeasure",
    "ellipse_of_region",
    "measure_ellipse",
    "vanishing_point",
    "line_intersections",
    "segments_from_corners",
]
