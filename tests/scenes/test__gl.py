"""The colour-only readback of ``scenes._gl`` (``render(depth=False)``)."""

import numpy as np
import pytest

from vservo.scenes import load_scene, render

pytestmark = pytest.mark.render


def test_colour_only_render_is_the_same_image_without_depth():
    scene = load_scene("default")
    wTc = scene.rig.wTc((1.2, 0.3, -0.1))
    for w, h in [(320, 240), (640, 480)]:
        cam = scene.camera.scaled(w, h)
        full = render(scene, wTc, cam)
        rgb = render(scene, wTc, cam, depth=False)
        assert rgb.depth is None and full.depth is not None
        assert rgb.rgb.shape == (h, w, 3) and rgb.rgb.flags.c_contiguous
        np.testing.assert_array_equal(rgb.rgb, full.rgb)
    # the renderer's own method is back in place: depth renders still work after colour-only ones
    again = render(scene, wTc, scene.camera.scaled(320, 240))
    assert again.depth is not None and np.isfinite(again.depth).all()
