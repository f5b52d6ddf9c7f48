"""Errors and warnings raised by the servo loop (they carry the values that caused them)."""

from __future__ import annotations

import numpy as np

__all__ = ["ServoError", "FeatureLost", "SingularInteraction", "StabilityWarning"]


class ServoError(RuntimeError):
    """A failure inside the servo loop (not a bad argument: those are ``ValueError``)."""


class FeatureLost(ServoError):
    """Features went behind the camera or left the image.

    Attributes
    ----------
    behind : ndarray of bool, (N,)
        True where the point has depth Z <= 0 [camera frame].
    outside : ndarray of bool, (N,)
        True where the projection is outside the image (or its margin).
    """

    def __init__(self, message: str, behind=None, outside=None):
        super().__init__(message)
        self.behind = None if behind is None else np.asarray(behind, dtype=bool)
        self.outside = None if outside is None else np.asarray(outside, dtype=bool)


class SingularInteraction(ServoError):
    """The (robot) interaction matrix is rank deficient: no pseudo-inverse with a rank check.

    Attributes
    ----------
    singular_values : ndarray, (min(K, M),)
        Singular values of the matrix, descending.
    rank : int
        Numerical rank found.
    expected_rank : int
        ``min(K, M)``.
    matrix : ndarray, (K, M)
        The matrix itself.
    """

    def __init__(self, message: str, singular_values, rank: int, expected_rank: int, matrix):
        super().__init__(message)
        self.singular_values = np.asarray(singular_values, dtype=float)
        self.rank = int(rank)
        self.expected_rank = int(expected_rank)
        self.matrix = np.asarray(matrix, dtype=float)


class StabilityWarning(RuntimeWarning):
    """The stability margin (smallest eigenvalue of sym(L L̂⁺)) is <= 0 at this step."""
