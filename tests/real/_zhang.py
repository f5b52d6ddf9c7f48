r"""An independent planar calibration for the tests: Zhang's closed form, then Levenberg-Marquardt.

Written for the test (no OpenCV calibration routine is used): from the board corners of each
view,

1. the homography board -> image by normalized DLT;
2. Zhang's constraints on :math:`B = K^{-T} K^{-1}` (two per view), solved by SVD, and K
   from B in closed form (Zhang 2000, appendix B);
3. poses from K and each homography, then a joint least-squares refinement
   (``scipy.optimize.least_squares``) of fx, fy, cx, cy, the plumb-bob distortion
   (k1, k2, p1, p2, k3) and all poses, on the reprojection error.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


def _normalizer(p):
    c = p.mean(axis=0)
    s = np.sqrt(2) / np.mean(np.linalg.norm(p - c, axis=1))
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]])


def homography_dlt(src, dst) -> np.ndarray:
    """H with ``dst ~ H src`` from (N, 2) correspondences, normalized DLT."""
    Ts, Td = _normalizer(src), _normalizer(dst)
    s = np.column_stack([src, np.ones(len(src))]) @ Ts.T
    d = np.column_stack([dst, np.ones(len(dst))]) @ Td.T
    A = []
    for (x, y, _), (u, v, _) in zip(s, d):
        A.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        A.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, Vt = np.linalg.svd(np.array(A))
    Hn = Vt[-1].reshape(3, 3)
    H = np.linalg.inv(Td) @ Hn @ Ts
    return H / H[2, 2]


def _v(H, i, j):
    h = H.T
    return np.array(
        [
            h[i, 0] * h[j, 0],
            h[i, 0] * h[j, 1] + h[i, 1] * h[j, 0],
            h[i, 1] * h[j, 1],
            h[i, 2] * h[j, 0] + h[i, 0] * h[j, 2],
            h[i, 2] * h[j, 1] + h[i, 1] * h[j, 2],
            h[i, 2] * h[j, 2],
        ]
    )


def zhang_closed_form(Hs) -> np.ndarray:
    """K (3, 3) from >= 3 homographies (zero skew imposed by an extra row)."""
    V = []
    for H in Hs:
        V.append(_v(H, 0, 1))
        V.append(_v(H, 0, 0) - _v(H, 1, 1))
    V.append([0, 1, 0, 0, 0, 0])  # skew = 0
    _, _, Vt = np.linalg.svd(np.array(V))
    b11, b12, b22, b13, b23, b33 = Vt[-1]
    v0 = (b12 * b13 - b11 * b23) / (b11 * b22 - b12**2)
    lam = b33 - (b13**2 + v0 * (b12 * b13 - b11 * b23)) / b11
    alpha = np.sqrt(lam / b11)
    beta = np.sqrt(lam * b11 / (b11 * b22 - b12**2))
    u0 = -b13 * alpha**2 / lam
    return np.array([[alpha, 0, u0], [0, beta, v0], [0, 0, 1]])


def _pose_from_H(K, H):
    A = np.linalg.inv(K) @ H
    lam = 1.0 / np.linalg.norm(A[:, 0])
    r1, r2, t = lam * A[:, 0], lam * A[:, 1], lam * A[:, 2]
    if t[2] < 0:
        r1, r2, t = -r1, -r2, -t
    R = np.column_stack([r1, r2, np.cross(r1, r2)])
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    return Rotation.from_matrix(R).as_rotvec(), t


def _project(params, P, rvec, t):
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = params
    Pc = Rotation.from_rotvec(rvec).apply(P) + t
    x, y = Pc[:, 0] / Pc[:, 2], Pc[:, 1] / Pc[:, 2]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([fx * xd + cx, fy * yd + cy])


def calibrate_zhang(object_points, image_points):
    """Calibrate from per-view board points (N_i, 3) with z = 0 and pixels (N_i, 2).

    Returns
    -------
    K : ndarray (3, 3)
    dist : ndarray (5,)
        k1, k2, p1, p2, k3 (OpenCV's order).
    rms : float
        RMS reprojection error [px].
    converged : bool
        The optimizer reported convergence.
    """
    Hs = [homography_dlt(P[:, :2], uv) for P, uv in zip(object_points, image_points)]
    K0 = zhang_closed_form(Hs)
    poses = [_pose_from_H(K0, H) for H in Hs]
    x0 = np.concatenate([[K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2]], np.zeros(5)] + [np.r_[r, t] for r, t in poses])
    n = len(Hs)

    def resid(x):
        out = []
        for k in range(n):
            rv, t = x[9 + 6 * k : 12 + 6 * k], x[12 + 6 * k : 15 + 6 * k]
            out.append((_project(x[:9], object_points[k], rv, t) - image_points[k]).ravel())
        return np.concatenate(out)

    sol = least_squares(resid, x0, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=20000)
    fx, fy, cx, cy = sol.x[:4]
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    r = sol.fun.reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    return K, sol.x[4:9].copy(), rms, bool(sol.success)
