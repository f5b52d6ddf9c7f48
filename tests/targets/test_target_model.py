"""The reference feature model from target + reference image + calibration (PnP, then the
targets' geometry), against the truth-based one (the same geometry at the renderer's true
camera pose), on every built-in scene and feature kind; and a target file in its own frame."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vservo.scenes import builtin_scenes, load_scene, load_targets, render
from vservo.servo.app import reference_from_targets, servo_config_for
from vservo.servo.kinds import KINDS
from vservo.vision import inv_T

ROOT = Path(__file__).resolve().parents[2]
CASES = [
    (s, k)
    for s in builtin_scenes()
    for k, kind in KINDS.items()
    if {t.kind for t in load_scene(s).targets} & set(kind.scene_targets)
]
#: numerical slack of the comparison (float64 round-off through PnP and the projections)
EPS = 1e-9


def _pose_error(wTc_a, wTc_b) -> tuple[float, float]:
    """(camera position difference [m], rotation angle [rad]) between two camera poses."""
    dR = wTc_a[:3, :3].T @ wTc_b[:3, :3]
    ang = math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1) / 2)))
    return float(np.linalg.norm(wTc_a[:3, 3] - wTc_b[:3, 3])), ang


def model_difference(ref_a, ref_b) -> dict:
    """Max difference between two references' models on the features both tied (same ids):
    3D points in the desired camera frame [m] (``points_m``; ``points_scaled_m``: each divided by
    the cosine of its ray's incidence on the target plane), the planes' normals [rad] and offsets
    [m]; ``common`` the number of shared features."""
    ma, mb = ref_a.model, ref_b.model
    ia = {fid: i for i, fid in enumerate(ma.ids)}
    ib = {fid: i for i, fid in enumerate(mb.ids)}
    common = [fid for fid in ma.ids if fid in ib]
    ka, kb = np.array([ia[f] for f in common], int), np.array([ib[f] for f in common], int)
    out = {"common": len(common), "points_m": 0.0, "points_scaled_m": 0.0, "normal_rad": 0.0, "offset_m": 0.0}
    if ma.points_t is not None:
        Pa_t, Pb_t = ma.points_t[ka], mb.points_t[kb]
        fin = np.isfinite(Pa_t).all(axis=1) & np.isfinite(Pb_t).all(axis=1)
        Pa = Pa_t[fin] @ ma.cdTt[:3, :3].T + ma.cdTt[:3, 3]
        Pb = Pb_t[fin] @ mb.cdTt[:3, :3].T + mb.cdTt[:3, 3]
        d = np.linalg.norm(Pa - Pb, axis=1)
        # a point found as the intersection of its ray with the target plane (keypoints) moves
        # along the ray: 1 / cos(incidence) times the plane's displacement
        cos_inc = np.abs(Pb @ mb.cdTt[:3, 2]) / np.linalg.norm(Pb, axis=1)
        out["points_m"] = float(d.max())
        out["points_scaled_m"] = float((d * cos_inc).max())
    if ma.planes_cd is not None:
        na, nb = ma.planes_cd[ka, :3], mb.planes_cd[kb, :3]
        cos = np.clip(np.sum(na * nb, axis=1) / np.linalg.norm(na, axis=1) / np.linalg.norm(nb, axis=1), -1, 1)
        out["normal_rad"] = float(np.arccos(cos).max())
        out["offset_m"] = float(np.abs(ma.planes_cd[ka, 3] - mb.planes_cd[kb, 3]).max())
    return out


@pytest.mark.render
@pytest.mark.parametrize("scene_name, features", CASES, ids=[f"{s}-{k}" for s, k in CASES])
def test_target_model_agrees_with_truth_within_the_localization_error(scene_name, features, record_property):
    scene = load_scene(scene_name)
    wTc_true = scene.rig.wTc(scene.goal)
    image = render(scene, wTc_true).rgb
    cfg = servo_config_for(scene, "ibvs", features, 0.05)
    targets = scene.target_set()
    ref, wTcd, how = reference_from_targets(image, scene.camera, targets, cfg)  # PnP on the targets
    truth, _, _ = reference_from_targets(image, scene.camera, targets, cfg, tTcd=wTc_true)  # renderer's pose
    assert how != "given"
    # the features tied at the estimated pose are tied at the true one too (a far, grazing line
    # may be tied only at the true pose: the tie gate is tight), in the same order
    assert set(ref.ids) <= set(truth.ids) and len(ref.ids) >= 0.8 * len(truth.ids)
    dc, dth = _pose_error(wTcd, wTc_true)
    diff = model_difference(ref, truth)
    record_property("localization", {"position_m": dc, "rotation_rad": dth})
    record_property("model_difference", diff)
    print(f"{scene_name}/{features}: PnP error {dc * 1e3:.3f} mm, {math.degrees(dth):.4f} deg; model {diff}")
    # the model differs from the truth-based one by the rigid motion of the localization error:
    # |dP| <= |dc| + dtheta |P - c| (along the ray: / cos incidence), normals by dtheta, plane
    # offsets by |dc|
    reach = max(float(np.linalg.norm(P - wTc_true[:3, 3])) for t in scene.targets for _, P in t.points)
    assert diff["common"] == len(ref.ids)
    assert diff["points_scaled_m"] <= dc + dth * reach + EPS
    assert diff["normal_rad"] <= dth + 1e-7  # arccos near 1 loses half the digits
    assert diff["offset_m"] <= dc + EPS
    # and the localization error itself is small (the PnP of a rendered goal view)
    assert dc < 0.01 and dth < math.radians(0.5)


@pytest.mark.render
@pytest.mark.parametrize("features", ["tags", "dots", "lines", "regions"])
def test_target_file_in_its_own_frame_gives_the_scene_model(features):
    """data/targets/dock.toml is the default scene's dock placed in the tag's frame: the model
    (points and planes in the desired camera frame) is the scene's, to round-off."""
    scene = load_scene("default")
    image = render(scene, scene.rig.wTc(scene.goal)).rgb
    cfg = servo_config_for(scene, "ibvs", features, 0.05)
    dock = load_targets(ROOT / "data" / "targets" / "dock.toml")
    ref_file, tTcd, _ = reference_from_targets(image, scene.camera, dock, cfg)
    ref_scene, wTcd, _ = reference_from_targets(image, scene.camera, scene.target_set(), cfg)
    assert ref_file.ids == ref_scene.ids
    assert model_difference(ref_file, ref_scene)["common"] == len(ref_scene.ids)
    diff = model_difference(ref_file, ref_scene)
    assert diff["points_m"] < 1e-6 and diff["normal_rad"] < 1e-6 and diff["offset_m"] < 1e-6, diff
    # the tag's frame in the world is where the scene put the tag
    wTt = wTcd @ inv_T(tTcd)
    np.testing.assert_allclose(wTt[:3, 3], scene.target("tag").wTt[:3, 3], atol=1e-3)
