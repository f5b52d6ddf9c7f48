"""``vservo target print``: the target file drawn to scale; the drawing's tag and dots are where
and as large as the file says (detected by the vision code, mapped back to the target frame)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from vservo.scenes import load_targets
from vservo.vision import detect_dots, detect_tags, tag_object_points

ROOT = Path(__file__).resolve().parents[2]
DOCK = ROOT / "data" / "targets" / "dock.toml"


def _vservo(*args):
    import contextlib
    import io

    from vservo.servo.app.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def _to_target(uv, tTimg):
    return (np.column_stack([uv, np.ones(len(uv))]) @ tTimg.T)[:, :2]


def test_drawing_puts_tag_and_dots_where_the_file_says():
    px_per_m = 2000.0  # 0.5 mm per pixel
    img, tTimg = load_targets(DOCK).drawing(px_per_m)
    tags = detect_tags(img, "apriltag_36h11")
    assert list(tags.ids) == [0]
    corners = _to_target(tags.corners_px[0], tTimg)
    np.testing.assert_allclose(corners, tag_object_points(0.12)[:, :2], atol=1.0 / px_per_m)
    dots = detect_dots(img)
    centres = _to_target(dots.uv_px, tTimg)
    want = np.array([[-0.30, 0.0], [-0.18, 0.0], [-0.18, -0.12], [-0.30, -0.12]])  # position + spacing
    for w in want:
        assert np.linalg.norm(centres - w, axis=1).min() < 1.0 / px_per_m


def test_target_print_cli_writes_a_png_at_the_dpi_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "dock.png"
    rc, stdout, err = _vservo("target", "print", DOCK, "--out", out, "--dpi", "100", "--json")
    assert rc == 0, err
    d = json.loads(stdout)
    im = Image.open(out)
    assert im.size == (d["width_px"], d["height_px"])
    assert abs(im.info["dpi"][0] - 100) < 0.01
    np.testing.assert_allclose([d["width_m"], d["height_m"]], [0.58, 0.42], atol=0.0254 / 100 + 1e-9)
    rc, _, err = _vservo("target", "print", DOCK, "--out", out)
    assert rc == 2 and "--force" in err
    rc, _, err = _vservo("target", "print", tmp_path / "none.toml", "--out", tmp_path / "x.png")
    assert rc == 2 and "none.toml" in err and "Traceback" not in err
