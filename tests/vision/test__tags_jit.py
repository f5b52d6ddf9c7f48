"""The compiled tag refinement (``vision/_tags_jit.py``) against the numpy implementation it
replaced (``tests/vision/_tags_numpy.py``): the same corners bit for bit.

Compared: the iterated refinement of ``detect_tags`` from OpenCV's corners, one pass from
arbitrary quads (robust and not), and ``refine_quad_edges`` from shifted corners, on rendered
approach views (clean, noisy, blurred, in shadow), synthetic tags (tilted, at the image border,
tiny, axis-aligned on whole pixels), the real photos of data/ and random quads on all of them;
and the kernels' building blocks (numpy's pairwise sum, complex ``abs``, the profile search)
against numpy itself.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import vservo.vision as V
from tests.vision import _tags_numpy as REF
from tests.vision._synth import degrade, tag_image
from vservo.vision import _tags as T

ROOT = Path(__file__).resolve().parents[2]
PHOTOS = [
    *sorted((ROOT / "data" / "real").glob("*.png")),
    *sorted((ROOT / "data" / "real").glob("*.jpg")),
    ROOT / "data" / "real" / "chessboard" / "left01.jpg",
    ROOT / "data" / "sample" / "reference.png",
]


def _same(a, b, what):
    """Bit-identical arrays (a NaN nowhere), with the count and size of any difference."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, what
    assert np.isfinite(a).all(), f"{what}: non-finite corners"
    diff = a.view(np.uint64) != b.view(np.uint64)
    assert not diff.any(), f"{what}: {diff.sum()} of {diff.size} values differ, max {np.abs(a - b).max()!r} px"


def _check_image(gray, families=("apriltag_36h11",), rng=None, n_random=0, quads=()):
    """Compiled vs numpy on ``gray``: OpenCV's quads of each family refined as ``detect_tags``
    does, each quad's ``refine_quad_edges`` from 0.4 px off, and with ``rng`` as many again
    with their corners moved by 0.3-6 px, and ``n_random`` random quads (one pass, robust and
    not, and iterated). Returns the number of quads compared."""
    n = 0
    found = [np.asarray(quads, float).reshape(-1, 4, 2)]
    for fam in families:
        corners, ids, _ = T._detector(fam, "subpix", 5).detectMarkers(gray)
        if ids is None or len(ids) == 0:
            continue
        q = np.concatenate(corners).reshape(-1, 4, 2).astype(float)
        cells = 2 + T._BITS[fam]
        _same(T._refine_edges_iterated(gray, q, cells), REF._refine_edges_iterated(gray, q, cells), f"{fam} iterated")
        for quad in q[:3]:
            _same(T.refine_quad_edges(gray, quad + 0.4), REF.refine_quad_edges(gray, quad + 0.4), f"{fam} one quad")
        n += len(q)
        found.append(q)
    q = np.concatenate(found)
    if rng is not None and len(q):  # near the edges: fits, outliers, runaways and rejections
        q = q + rng.normal(0, 1, q.shape) * rng.choice([0.3, 1.0, 3.0, 6.0], (len(q), 1, 1))
        _same(T._refine_edges_iterated(gray, q, 8), REF._refine_edges_iterated(gray, q, 8), "moved quads iterated")
        a, ma = T._refine_pass(gray, q, 8, 24)
        b, mb = REF._refine_pass(gray, q.copy(), 8, 24)
        _same(a, b, "moved quads, one pass")
        np.testing.assert_array_equal(ma, mb)
        n += len(q)
    if n_random:
        q = _random_quads(rng, n_random, gray.shape)
        for robust in (True, False):
            a, ma = T._refine_pass(gray, q, 8, 24, robust)
            b, mb = REF._refine_pass(gray, q.copy(), 8, 24, robust)
            _same(a, b, f"random quads, one pass, robust={robust}")
            np.testing.assert_array_equal(ma, mb)
        _same(T._refine_edges_iterated(gray, q, 8), REF._refine_edges_iterated(gray, q, 8), "random quads iterated")
        n += n_random
    return n


def _random_quads(rng, n, shape):
    """Quads of 2-150 px, rotated, skewed, some outside the image, some tiny or degenerate."""
    h, w = shape[:2]
    c = rng.uniform([-20, -20], [w + 20, h + 20], (n, 1, 2))
    s = np.exp(rng.uniform(np.log(2), np.log(150), (n, 1, 1)))
    a = rng.uniform(0, 2 * np.pi, (n, 1))
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) / 2
    rot = np.stack([np.cos(a), -np.sin(a), np.sin(a), np.cos(a)], -1).reshape(n, 2, 2)
    q = c + s * (sq @ rot.transpose(0, 2, 1)) + rng.normal(0, 0.1, (n, 4, 2)) * s
    q[:2] = q[:2, :1]  # two collapsed to a point
    q[2, 2:] = q[2, 1]  # three corners on one point
    return np.ascontiguousarray(q)


# ------------------------------------------------------------------ building blocks
def test_pairwise_sum_is_numpys():
    from vservo.vision._tags_jit import _pairwise

    rng = np.random.default_rng(0)
    for n in [*range(0, 300), 1000, 4097, 10001]:
        x = rng.normal(size=n) * 10.0 ** rng.integers(-8, 8, n)
        assert np.add.reduce(x) == 0.0 + _pairwise(x, 0, n), n


def test_complex_abs_is_numpys():
    from vservo.vision._tags_jit import NUMPY_FUSES, _cabs

    rng = np.random.default_rng(1)
    z = rng.normal(size=5000) * 10.0 ** rng.integers(-3, 4, 5000) + 1j * rng.normal(size=5000)
    z[:4] = [0, 3 + 0j, -4j, 5 + 2j]
    got = np.array([_cabs(v.real, v.imag, NUMPY_FUSES[0]) for v in z])
    np.testing.assert_array_equal(got, np.abs(z))


@pytest.mark.parametrize("seed", range(3))
def test_crossings_are_the_numpy_search(seed):
    """The compiled profile search against numpy's (which test__tags.py checks against plain
    loops): random step edges, blurred, noisy, flat, and the half-integer centres that tie."""
    from vservo.vision._tags_jit import crossings

    rng = np.random.default_rng(seed)
    half = np.array([4.0, 1.0, 2.5, 1.3, 3.75, 1.9])
    ns = np.floor(2.0 * half / REF._PROFILE_STEP + 1e-9).astype(int) + 1
    K, r = int(ns.max()), 96
    prof = np.zeros((K, len(ns), r), np.uint8)
    for m in range(len(ns)):
        s = -half[m] + REF._PROFILE_STEP * np.minimum(np.arange(K), ns[m] - 1)
        for i in range(r):
            edge = rng.uniform(-0.8, 0.8) * half[m]
            dark, light = rng.integers(10, 80), rng.integers(120, 250)
            v = dark + (light - dark) / (1 + np.exp(-(s - edge) / rng.uniform(0.2, 0.8)))
            v = v + rng.normal(0, rng.choice([0.0, 2.0, 8.0]), K)
            if rng.random() < 0.1:
                v[:] = dark
            if rng.random() < 0.1:  # two changes at the same distance from the centre
                v[:] = dark
                c = int(half[m] / REF._PROFILE_STEP)
                v[c:] = light
                v[c + 1] = dark
            prof[:, m, i] = np.clip(np.round(v), 0, 255)
    off, ok = crossings(prof, half, ns, 15.0)
    ref_off, ref_ok = REF._crossings(prof, half, ns, 15.0)
    assert ok.any() and not ok.all()
    np.testing.assert_array_equal(ok, ref_ok)
    np.testing.assert_array_equal(off.view(np.uint64), ref_off.view(np.uint64))


# ------------------------------------------------------------------ images
def test_synthetic_tags_and_edge_cases():
    rng = np.random.default_rng(2)
    n = 0
    for k in range(12):  # tilted, perspective, 20-200 px
        size = 20 + 180 * k / 11
        c = rng.uniform([size, size], [640 - size, 480 - size])
        a = rng.uniform(0, 2 * np.pi)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        dst = c + (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * size / 2) @ R.T
        dst += rng.normal(0, 0.05 * size, (4, 2))
        img = tag_image(dst)
        for g in (img, degrade(img, rng, sigma_noise=3.0, blur=1.0)):
            n += _check_image(g, rng=rng, n_random=6 if k % 3 == 0 else 0)
    assert n > 12

    # axis-aligned on whole pixels (the sums of exact zeros), touching the border, beyond it
    for dst in (
        [[100, 100], [180, 100], [180, 180], [100, 180]],
        [[0, 0], [60, 0], [60, 60], [0, 60]],
        [[600, 430], [660, 430], [660, 500], [600, 500]],
        [[-10, 200], [40, 200], [40, 250], [-10, 250]],
    ):
        img = tag_image(np.array(dst, float))
        q = np.array(dst, float)
        _check_image(img)
        _same(T.refine_quad_edges(img, q), REF.refine_quad_edges(img, q), f"quad {dst}")
        _same(T.refine_quad_edges(img, q + 0.5), REF.refine_quad_edges(img, q + 0.5), f"quad {dst} + 0.5")

    # degenerate: a point, a line, a bow tie, a 1 px quad, one larger than the image
    img = tag_image(np.array([[100, 100], [180, 100], [180, 180], [100, 180]], float))
    for q in (
        np.full((4, 2), 140.0),
        np.array([[100, 100], [140, 100], [180, 100], [120, 100]], float),
        np.array([[100, 100], [180, 180], [180, 100], [100, 180]], float),
        np.array([[140, 140], [141, 140], [141, 141], [140, 141]], float),
        np.array([[-100, -100], [800, -100], [800, 600], [-100, 600]], float),
    ):
        a, b = T.refine_quad_edges(img, q), REF.refine_quad_edges(img, q)
        _same(a, b, f"degenerate {q.tolist()}")
        np.testing.assert_array_equal(a, q)  # none can be fitted: the input comes back

    # several profile counts and cell sizes of the public function
    q = np.array([[100, 100], [180, 100], [180, 180], [100, 180]], float) + 0.3
    for n_samples in (1, 5, 8, 9, 24, 130):
        for cells in (4, 8, 10):
            a = T.refine_quad_edges(img, q, cells=cells, n_samples=n_samples)
            _same(a, REF.refine_quad_edges(img, q, cells=cells, n_samples=n_samples), f"n={n_samples} cells={cells}")


def test_no_quads():
    img = np.full((60, 80), 128, np.uint8)
    assert T._refine_edges_iterated(img, np.zeros((0, 4, 2)), 8).shape == (0, 4, 2)
    q, moved = T._refine_pass(img, np.zeros((0, 4, 2)), 8, 24)
    assert q.shape == (0, 4, 2) and moved.shape == (0,)
    assert len(V.detect_tags(img)) == 0


def test_runaway_quads_keep_opencvs_corners():
    """A tag corner 8.5 px off refined with 20 cells (limit 0.8 cell ~ 7.9 px): the passes move
    it by 5.0, 1.0 and 0.005 px, each within the limit, 8.5 px in all: the iterated refinement
    keeps the corners it was given, as numpy's did."""
    dst = np.array([[100, 100], [300, 100], [300, 300], [100, 300]], float)
    img = tag_image(dst)
    q = dst[None].copy()
    q[0, 0] += 6.0
    a, b = T._refine_edges_iterated(img, q, 20), REF._refine_edges_iterated(img, q, 20)
    _same(a, b, "runaway")
    np.testing.assert_array_equal(a, q)
    one, moved = T._refine_pass(img, q, 20, 24)
    assert moved[0] and np.abs(one - q).max() > 3  # a single pass does move it


@pytest.mark.parametrize("photo", PHOTOS, ids=lambda p: p.name)
def test_real_photos(photo):
    gray = V.as_gray(cv2.imread(str(photo))[..., ::-1])
    rng = np.random.default_rng(len(photo.name))
    quads = []
    if photo.parent.name == "chessboard":  # its squares, dark and light (the wrong polarity)
        found, uv = cv2.findChessboardCorners(gray, (9, 6))
        assert found
        g = uv.reshape(6, 9, 2).astype(float)
        quads = np.stack([g[:-1, :-1], g[:-1, 1:], g[1:, 1:], g[1:, :-1]], axis=2).reshape(-1, 4, 2)
    n = _check_image(gray, tuple(T.TAG_FAMILIES), rng=rng, n_random=40, quads=quads)
    assert n >= 40
    if photo.name == "charuco_board.jpg":
        assert len(V.detect_tags(gray, "aruco_6x6_250")) == 17


@pytest.mark.render
def test_rendered_approach_views():
    """The views ``bench/tags_identity.py`` compares (fewer poses), clean, noisy, blurred, and
    in shadow as ``bench/tags_accuracy.py`` darkens them, with random quads on some."""
    from vservo.scenes import load_scene, render

    noise = np.random.default_rng(11)
    rng = np.random.default_rng(3)
    n = 0
    for name, seed in (("tags", 5), ("default", 6)):
        scene = load_scene(name)
        g = np.asarray(scene.goal, float)
        poses = np.random.default_rng(seed)
        for k in range(6):
            back = 0.4 + 1.2 * k / 5
            q = g + np.array([-back, poses.uniform(-0.1, 0.1), np.radians(poses.uniform(-8, 8))])
            gray = V.as_gray(render(scene, scene.rig.wTc(q), depth=False).rgb)
            noisy = np.clip(gray + noise.normal(0, 4, gray.shape), 0, 255).astype(np.uint8)
            light = np.ones(gray.shape)
            light[:, rng.integers(100, 540) :] = 0.45
            shadow = np.clip(gray * cv2.GaussianBlur(light, (0, 0), 1.0), 0, 255).astype(np.uint8)
            for img in (gray, noisy, cv2.GaussianBlur(gray, (0, 0), 1.2), shadow):
                n += _check_image(img, rng=rng, n_random=10 if k % 2 == 0 else 0)
    assert n > 100


def test_the_disk_cache_holds_the_kernels_after_a_refinement():
    """A refinement leaves every kernel in numba's disk cache, so the next process loads them
    (where no cache is writable, numba compiles at each start and this cannot hold)."""
    J = T._kernels()
    if not J._DISK_CACHE:
        pytest.skip("numba found no writable cache folder here")
    gray = tag_image(np.array([[200.0, 150.0], [420.0, 160.0], [410.0, 370.0], [190.0, 360.0]]))
    assert len(V.detect_tags(gray)) == 1
    assert J.cached_on_disk() is True


@pytest.mark.parametrize("cached", [False, True, None])
def test_a_compile_is_announced_only_when_the_kernels_are_not_cached(monkeypatch, caplog, cached):
    J = T._kernels()
    monkeypatch.setattr(J, "cached_on_disk", lambda: cached)
    T._kernels.cache_clear()
    try:
        with caplog.at_level("INFO", logger="vservo"):
            T._kernels()
    finally:
        T._kernels.cache_clear()
    said = [r.getMessage() for r in caplog.records if "compiling the tag edge-fit kernels" in r.getMessage()]
    assert len(said) == (1 if cached is False else 0)
