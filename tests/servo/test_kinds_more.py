"""The ellipse, segments and luminance kinds on rendered references: what they measure and tie.

(The features they build are the finite-difference-tested classes of test_features_more_fd.py;
their teach rows are in the scenario matrix, tests/app/test_teach.py.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vservo.servo.kinds import ELLIPSE, KINDS, LUMINANCE, SEGMENTS, FeatureModel, Reference, get_kind
from vservo.vision import inv_T

pytestmark = pytest.mark.render


def test_registered_once_each():
    for k in (ELLIPSE, SEGMENTS, LUMINANCE):
        assert get_kind(k.name) is k and list(KINDS).count(k.name) == 1
        assert k.defaults.schemes == ("ibvs",)


@pytest.fixture(scope="module")
def default_goal(gl):
    from vservo.scenes import load_scene, render

    sc = load_scene("default")
    wTcd = sc.rig.wTc(np.array(sc.goal, float))
    return sc, wTcd, render(sc, wTcd, depth=False).rgb


def _reference(kind, sc, wTcd, rgb):
    meas, _ = kind.reference(rgb, sc.camera, False)
    tie = kind.from_scene(meas, sc.truth(wTcd), sc, wTcd)
    sub = meas.subset(np.array(tie.keep, int))
    if tie.points_w:
        cdTw = inv_T(wTcd)
        P = np.array(tie.points_w) @ cdTw[:3, :3].T + cdTw[:3, 3]
        model = FeatureModel(ids=sub.ids, Z_star=P[:, 2])
    else:
        model = FeatureModel(ids=sub.ids, planes_cd=np.array(tie.planes_cd))
    return tie, Reference(sub, model, sc.camera, None, kind.name)


def test_ellipse_kind_ties_the_red_disk_only(default_goal):
    sc, wTcd, rgb = default_goal
    tie, ref = _reference(ELLIPSE, sc, wTcd, rgb)
    assert tie.found == 1  # the disk (the dots are not "region" targets)
    s = ELLIPSE.features(ref.measurement, ELLIPSE.geometry(ref, desired=True))
    assert s.dim == 5
    uv, _ = sc.camera.project_world(wTcd, sc.target("disk").wTt[:3, 3][None])
    assert np.linalg.norm(ref.measurement.uv_px[0] - uv[0]) < 0.1


def test_segments_kind_finds_the_frame_corners_and_its_sides(default_goal):
    sc, wTcd, rgb = default_goal
    tie, ref = _reference(SEGMENTS, sc, wTcd, rgb)
    assert tie.found == 8  # 4 outer and 4 inner corners of the frame
    uv, _ = sc.camera.project_world(wTcd, np.array(tie.points_w))
    err = np.linalg.norm(ref.measurement.uv_px - uv, axis=1)
    assert err.max() < 0.3  # measured 0.05-0.13 px
    # every corner is the end of two sides: 8 segments
    assert len(SEGMENTS.pairs(ref.measurement)) == 8
    # and the measurement of the same image reproduces the reference (zero error)
    m = SEGMENTS.measure(rgb, sc.camera, ref, None, 0.0)
    assert m.n_valid == 8 and m.error_px(ref.measurement) < 1e-6


def test_luminance_kind_rows_follow_the_image_motion(gl):
    from vservo.scenes import load_scene, render

    sc = load_scene("poster")
    cam = sc.camera
    wTcd = sc.rig.wTc(np.array(sc.goal, float))
    tie, ref = _reference(LUMINANCE, sc, wTcd, render(sc, wTcd, depth=False).rgb)
    assert tie.found >= 20
    wTc = sc.rig.wTc(np.array([sc.goal[0] - 0.02, 0.01, math.radians(1.0)]))
    m = LUMINANCE.measure(render(sc, wTc, depth=False).rgb, cam, ref, None, 0.0)
    # truth: the reference rows' points on the poster plane, seen from the current pose
    poster = sc.target("poster")
    cTt = inv_T(wTcd) @ poster.wTt
    xy = cam.pixel_to_normalized(ref.measurement.uv_px)
    d = np.column_stack([xy, np.ones(len(xy))])
    n = cTt[:3, 2]
    P_cd = d * ((n @ cTt[:3, 3]) / (d @ n))[:, None]
    P_w = P_cd @ wTcd[:3, :3].T + wTcd[:3, 3]
    uv_true, _ = cam.project_world(wTc, P_w)
    assert m.n_valid == tie.found
    assert np.abs(m.uv_px - uv_true).max() < 0.2  # measured 0.06 px for a 17 px motion
    s = LUMINANCE.features(m, LUMINANCE.geometry(ref))
    s_star = LUMINANCE.features(ref.measurement, LUMINANCE.geometry(ref, desired=True))
    assert s.dim == s_star.dim > 1000
