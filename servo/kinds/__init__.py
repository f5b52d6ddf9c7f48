"""Feature kinds as objects, and THE registry that maps a name to a kind (or scheme).

Each kind is one module (``dots``, ``tags``, ``lines``, ``regions``, ``keypoints``) with the
protocol of :class:`FeatureKind` and its defaults next to it; the pose kinds (PBVS, 2½D) and
IBVS are the schemes of ``pose``. A new kind is one file plus one line in ``KINDS`` below;
nothing else branches on a kind's name (see docs/DEVELOPING.md).
"""

from __future__ import annotations

from ._base import (
    Depth,
    FeatureKind,
    FeatureModel,
    KindDefaults,
    Reference,
    SceneTie,
    border_weights,
    plane_depths,
    pnp_pose,
    point_depths,
)
from .dots import DOTS
from .ellipse import ELLIPSE
from .keypoints import KEYPOINTS
from .lines import LINES
from .luminance import LUMINANCE
from .pose import HYBRID, IBVS_SCHEME, PBVS_SCHEME, LawStep, Scheme, hybrid_geometry
from .regions import REGIONS
from .segments import SEGMENTS
from .tags import TAGS

__all__ = [
    "DOTS",
    "ELLIPSE",
    "KEYPOINTS",
    "LINES",
    "LUMINANCE",
    "REGIONS",
    "SEGMENTS",
    "TAGS",
    "KINDS",
    "SCHEMES",
    "Depth",
    "FeatureKind",
    "FeatureModel",
    "KindDefaults",
    "LawStep",
    "Reference",
    "SceneTie",
    "Scheme",
    "border_weights",
    "get_kind",
    "get_scheme",
    "hybrid_geometry",
    "plane_depths",
    "pnp_pose",
    "point_depths",
    "register_kind",
]

#: THE registry: feature-kind name -> kind object (the only place a name maps to a kind)
KINDS: dict[str, FeatureKind] = {
    k.name: k for k in (DOTS, TAGS, LINES, REGIONS, KEYPOINTS, ELLIPSE, SEGMENTS, LUMINANCE)
}
#: scheme name -> scheme object
SCHEMES: dict[str, Scheme] = {s.name: s for s in (IBVS_SCHEME, PBVS_SCHEME, HYBRID)}


def get_kind(name: str) -> FeatureKind:
    """The kind registered as ``name``; ``ValueError`` naming the known ones otherwise."""
    try:
        return KINDS[name]
    except KeyError:
        raise ValueError(f"features: expected one of {', '.join(KINDS)}, got {name!r}") from None


def get_scheme(name: str) -> Scheme:
    """The scheme registered as ``name``; ``ValueError`` naming the known ones otherwise."""
    try:
        return SCHEMES[name]
    except KeyError:
        raise ValueError(f"scheme: expected one of {', '.join(SCHEMES)}, got {name!r}") from None


def register_kind(kind: FeatureKind) -> FeatureKind:
    """Add a kind to the registry (a new kind's module calls this, or is listed in ``KINDS``)."""
    if not kind.name or kind.name in KINDS:
        raise ValueError(f"register_kind: name {kind.name!r} is empty or taken")
    KINDS[kind.name] = kind
    return kind
