"""Best rotations of many 3x3 correlation matrices at once (Kabsch by Horn's quaternion; no bpy).

best_rotations(H) is the batched Kabsch fit: for H (n, 3, 3) = sum_i p_i q_i^T (centred
point pairs), the rotation R (det +1) maximising tr(R H), i.e. carrying the p onto the q in
the least-squares sense. Numpy's batched SVD runs LAPACK once per 3x3 matrix (about 7 us
each: 2.1 s for X Bot's 297K patch fits); here every step is an array operation over all
matrices (Theobald's QCP): the largest eigenvalue of Horn's traceless 4x4 matrix K(H) by
Newton's method on its characteristic polynomial from an upper bound, its eigenvector (the
rotation's quaternion) from a column of the adjugate of K - lambda I. Measured on X Bot's
fits: 0.2-0.3 s, max |R - R_svd| 1.6e-14. Matrices whose top eigenvalue is (nearly) double
(a collinear or empty patch: the rotation is not determined) take the SVD path, as before.
"""
from __future__ import annotations

import numpy as np

NEWTON_TOL = 1e-13  # relative Newton step at which the eigenvalue is taken as converged
NEWTON_MAX = 60
DEGENERATE = 1e-9  # s2 below this times s1 (H of rank <= 1: a collinear or empty patch): the SVD path


def svd_rotations(H: np.ndarray) -> np.ndarray:
    """(n, 3, 3) R = V U^T from H = U S V^T with the last column of U flipped when
    det(U V^T) < 0 (the reference Kabsch fit)."""
    U, _, Vt = np.linalg.svd(H)
    flip = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= np.where(flip == 0, 1.0, flip)[:, None]
    return np.einsum("nij,njk->nki", U, Vt)


def _det3(a, b, c, d, e, f, g, h, i):
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def _det4(k) -> np.ndarray:
    """Determinant of the 4x4 matrices given entrywise (k[i][j] arrays), by 2x2 minors."""
    s0 = k[0][0] * k[1][1] - k[1][0] * k[0][1]
    s1 = k[0][0] * k[1][2] - k[1][0] * k[0][2]
    s2 = k[0][0] * k[1][3] - k[1][0] * k[0][3]
    s3 = k[0][1] * k[1][2] - k[1][1] * k[0][2]
    s4 = k[0][1] * k[1][3] - k[1][1] * k[0][3]
    s5 = k[0][2] * k[1][3] - k[1][2] * k[0][3]
    c5 = k[2][2] * k[3][3] - k[3][2] * k[2][3]
    c4 = k[2][1] * k[3][3] - k[3][1] * k[2][3]
    c3 = k[2][1] * k[3][2] - k[3][1] * k[2][2]
    c2 = k[2][0] * k[3][3] - k[3][0] * k[2][3]
    c1 = k[2][0] * k[3][2] - k[3][0] * k[2][2]
    c0 = k[2][0] * k[3][1] - k[3][0] * k[2][1]
    return s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0


def _top_eigenvalue(a: np.ndarray, b: np.ndarray, c: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Largest root of l^4 + a l^2 + b l + c (all roots real) by Newton from start >= it
    (monotone from above)."""
    lam = start.copy()
    act = np.arange(len(lam))
    for _ in range(NEWTON_MAX):
        x = lam[act]
        x2 = x * x
        p = (x2 + a[act]) * x2 + b[act] * x + c[act]
        dp = 4.0 * x2 * x + 2.0 * a[act] * x + b[act]
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(dp > 0, p / dp, 0.0)
        lam[act] = x - step
        act = act[np.abs(step) > NEWTON_TOL * np.abs(x)]
        if len(act) == 0:
            break
    return lam


def quaternion_rotations(q: np.ndarray) -> np.ndarray:
    """(n, 3, 3) the rotations of unit quaternions q (n, 4) = (w, x, y, z)."""
    w, x, y, z = np.ascontiguousarray(np.asarray(q, float).T)
    R = np.empty((len(w), 3, 3))
    R[:, 0, 0] = w * w + x * x - y * y - z * z
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = w * w - x * x + y * y - z * z
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = w * w - x * x - y * y + z * z
    return R


def rotation_quaternions(R: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions (w, x, y, z) of rotations R (n, 3, 3) (quaternion_rotations'
    inverse, up to the sign of q), from the largest of 1 + tr R and 1 + 2 R_ii - tr R."""
    R = np.asarray(R, float)
    tr = np.einsum("nii->n", R)
    d = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    k = np.argmax(d, axis=1)
    q = np.empty((len(R), 4))
    a = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)  # 4 w (x, y, z)
    b = np.stack([R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]], axis=1)  # 4 (xy, xz, yz)
    for c in range(4):
        m = k == c
        if not m.any():
            continue
        if c == 0:
            r = np.sqrt(np.maximum(1 + tr[m], 1e-300))
            q[m] = np.column_stack([r * r, a[m]]) / (2 * r[:, None])
        else:
            r = np.sqrt(np.maximum(1 + 2 * d[m, c] - tr[m], 1e-300))
            i = c - 1
            v = np.empty((int(m.sum()), 4))
            v[:, 0] = a[m, i]
            v[:, 1 + i] = r * r
            j, l = [x for x in range(3) if x != i]
            v[:, 1 + j] = b[m, i + j - 1]  # (i, j) pair: xy=0, xz=1, yz=2
            v[:, 1 + l] = b[m, i + l - 1]
            q[m] = v / (2 * r[:, None])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _fit(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((n, 4) quaternions (w, x, y, z) of the best rotations of H (n, 3, 3), (n,) bool the
    fits that are not determined (H of rank <= 1, NaN): their quaternion is not set)."""
    H = np.asarray(H, float)
    return _fit_entries(np.ascontiguousarray(H.reshape(len(H), 9).T))


def _fit_entries(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """_fit of H given entrywise: h (9, n), row 3 a + b the entries H[:, a, b]."""
    sxx, sxy, sxz, syx, syy, syz, szx, szy, szz = h
    o01, o02, o03 = syz - szy, szx - sxz, sxy - syx
    o12, o13, o23 = sxy + syx, szx + sxz, syz + szy
    K = [[sxx + syy + szz, o01, o02, o03], [o01, sxx - syy - szz, o12, o13],
         [o02, o12, -sxx + syy - szz, o23], [o03, o13, o23, -sxx - syy + szz]]
    f2 = sxx * sxx + sxy * sxy + sxz * sxz + syx * syx + syy * syy + syz * syz + szx * szx + szy * szy + szz * szz
    # det(K - l I) = l^4 - 2 |H|^2 l^2 - 8 det(H) l + det(K); its top root <= s1 + s2 + s3 <= sqrt(3) |H|
    lam = _top_eigenvalue(-2.0 * f2, -8.0 * _det3(sxx, sxy, sxz, syx, syy, syz, szx, szy, szz), _det4(K),
                          np.sqrt(3.0 * f2))
    M = [[K[i][j] - lam if i == j else K[i][j] for j in range(4)] for i in range(4)]
    rest = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]
    # adj(M) = mu v v^T for the rank-3 M: its column with the largest diagonal entry is the best-conditioned v
    adj = np.stack([np.stack([(-1) ** (i + j) * _det3(*[M[p][q] for p in rest[i] for q in rest[j]])
                              for i in range(4)]) for j in range(4)])  # (column j, row i, n)
    col = np.argmax(np.abs(np.stack([adj[j, j] for j in range(4)])), axis=0)
    V = np.take_along_axis(adj, col[None, None, :], axis=0)[0]  # (4, n)
    norm = np.sqrt(np.einsum("in,in->n", V, V))
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (V / norm).T
    # |cof(H)|^2 = s1^2 s2^2 + s1^2 s3^2 + s2^2 s3^2: H of rank <= 1 (and NaN) is not determined
    cof2 = ((syy * szz - syz * szy) ** 2 + (syx * szz - syz * szx) ** 2 + (syx * szy - syy * szx) ** 2
            + (sxy * szz - sxz * szy) ** 2 + (sxx * szz - sxz * szx) ** 2 + (sxx * szy - sxy * szx) ** 2
            + (sxy * syz - sxz * syy) ** 2 + (sxx * syz - sxz * syx) ** 2 + (sxx * syy - sxy * syx) ** 2)
    return q, ~((np.sqrt(cof2) > DEGENERATE * f2) & (norm > 0))


def best_quaternions(H: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions (w, x, y, z; quaternion_rotations) of best_rotations(H) for H
    (n, 3, 3), or given entrywise as (9, n) (row 3 a + b: H[:, a, b]; no copy): the angle
    between two fits i, j is 2 arccos |q_i . q_j| (tr(R_i R_j^T) = 4 (q_i . q_j)^2 - 1)."""
    H = np.asarray(H, float)
    entrywise = H.ndim == 2
    q, bad = _fit_entries(H) if entrywise else _fit(H)
    if bad.any():
        q[bad] = rotation_quaternions(svd_rotations(H[:, bad].T.reshape(-1, 3, 3) if entrywise else H[bad]))
    return q


def best_rotations(H: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations R maximising tr(R H) for H (n, 3, 3) (module docstring); the
    same as svd_rotations(H) to rounding (1e-14) where the fit is determined."""
    q, bad = _fit(H)
    R = quaternion_rotations(np.where(bad[:, None], 0.0, q))
    if bad.any():
        R[bad] = svd_rotations(np.asarray(H, float)[bad])
    return R
