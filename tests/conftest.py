"""Shared test setup: the ``render`` marker skips without GL for users, but fails in CI."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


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
