"""vision: SE(3) geometry, the camera model and calibration files, image -> measurements, pose.

Imports nothing else of vservo: usable alone.
"""

from typing import TYPE_CHECKING

from ._lazy import attach

# The public names, one list: imported for type checkers here, and on first use at run time
# (PEP 562 __getattr__ below), so importing the package loads no submodule yet.
if TYPE_CHECKING:
    from ._calibrate import (
        CHARUCO_DICTS,
        BoardSpec,
        CalibrationFailed,
        CalibrationResult,
        calibrate_views,
        detect_board,
        parse_board,
    )
    from ._camera import CalibrationError, Camera, load_camera, save_camera
    from ._dots import DotSet, circle_centre, detect_dots, ellipse_conic
    from ._ellipse import EllipseMeasure, ellipse_of_region, measure_ellipse
    from ._frames import (
        BAG_SUFFIXES,
        IMAGE_SUFFIXES,
        BagSource,
        FolderSource,
        Frame,
        FrameSource,
        InputError,
        VideoSource,
        camera_from_camera_info,
        decode_image_message,
        open_source,
        read_image,
    )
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
    from ._keypoints import (
        GATE_MIN_INLIERS,
        GATE_MIN_RATIO,
        KEYPOINT_BUDGET,
        KEYPOINT_METHODS,
        KeypointMatcher,
        KeypointMatches,
        detect_keypoints,
    )
    from ._klt import KLTTracker, TrackState
    from ._lines import (
        MERGE_GAP_PX,
        LineMatch,
        LineSet,
        detect_lines,
        line_error_px,
        line_from_points,
        line_px_scales,
        match_lines,
        nearest_representative,
    )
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
    from ._registration import (
        AMBIGUITY_RATIO,
        LINE_ANCHORS,
        localize_points,
        pose_from_points,
        register_lines,
        register_points,
    )
    from ._tags import TAG_FAMILIES, TagSet, detect_tags, refine_quad_edges, tag_corner_ids, tag_families_in
    from ._vanishing import line_intersections, segments_from_corners, vanishing_point

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "BAG_SUFFIXES",
    "IMAGE_SUFFIXES",
    "BagSource",
    "FolderSource",
    "Frame",
    "FrameSource",
    "InputError",
    "VideoSource",
    "camera_from_camera_info",
    "decode_image_message",
    "open_source",
    "read_image",
    "AMBIGUITY_RATIO",
    "localize_points",
    "pose_from_points",
    "register_lines",
    "LINE_ANCHORS",
    "register_points",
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
    "BoardSpec",
    "CalibrationFailed",
    "CalibrationResult",
    "CHARUCO_DICTS",
    "calibrate_views",
    "detect_board",
    "parse_board",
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
    "tag_families_in",
    "KeypointMatcher",
    "KeypointMatches",
    "detect_keypoints",
    "KEYPOINT_BUDGET",
    "GATE_MIN_INLIERS",
    "GATE_MIN_RATIO",
    "KEYPOINT_METHODS",
    "KLTTracker",
    "TrackState",
    "LineSet",
    "LineMatch",
    "detect_lines",
    "match_lines",
    "line_from_points",
    "nearest_representative",
    "line_error_px",
    "MERGE_GAP_PX",
    "line_px_scales",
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
