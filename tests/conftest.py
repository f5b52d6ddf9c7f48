"""Shared test setup: the ``render`` marker skips without GL for users, but fails in CI."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

# Property tests draw the same examples on every run (deterministic by default, like every
# seeded test here), with no example database carried between runs; HYPOTHESIS_PROFILE=explore
# draws new random examples (what found the subnormal-Jacobian NaN in servo._tasks)
settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


def _in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def gl():
    """Ensures an off-screen GL context; skip (user) or fail (CI) without one."""
    from vservo.scenes import gl_available

    ok, why = gl_available()
    if not ok:
        if _in_ci():
            pytest.fail(f"CI=true but no off-screen GL context: {why}")
        pytest.skip(f"no off-screen GL context: {why}")
    return True


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("render") and "gl" not in getattr(item, "fixturenames", ()):
            item.fixturenames.append("gl")
