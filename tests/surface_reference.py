"""Readable numpy float64 references of Laplacian smoothing, shared by the surface tests."""

import numpy as np
import scipy.sparse
import scipy.sparse.linalg


def adjacency(mesh):
    """Symmetric 0/1 vertex adjacency (scipy CSR) from the faces."""
    f = mesh.faces
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    shape = (mesh.vertex_count,) * 2
    a = scipy.sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=shape).tocsr()
    a.data[:] = 1.0
    return a


def cotan_weights(points, faces, clamp=True):
    """w_ij = (cot α + cot β) / 2 as a symmetric scipy matrix, float64."""
    p = np.asarray(points, dtype=np.float64)
    rows, cols, vals = [], [], []
    for face in faces:
        for c in range(3):
            i, j, k = face[c], face[(c + 1) % 3], face[(c + 2) % 3]
            u, v = p[i] - p[k], p[j] - p[k]
            cot = np.dot(u, v) / np.linalg.norm(np.cross(u, v))
            rows += [i, j]
            cols += [j, i]
            vals += [cot / 2, cot / 2]
    w = scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(len(p),) * 2).tocsr()
    if clamp:
        w.data = np.maximum(w.data, 0.0)
    return w


def reference_step(points, w, lam):
    """y = (1 − λ)x + λ D⁻¹W x; a vertex with no weight (isolated) keeps its position."""
    x = np.asarray(points, dtype=np.float64)
    d = np.asarray(w.sum(axis=1)).ravel()
    y = x.copy()
    has = d > 0
    y[has] = (1 - lam) * x[has] + lam * (w @ x)[has] / d[has, None]
    return y


def reference_smooth(points, w, lam, iterations, mu=None):
    """``iterations`` explicit steps, or λ|μ Taubin pairs when ``mu`` is given."""
    y = np.asarray(points, dtype=np.float64)
    for _ in range(iterations):
        y = reference_step(y, w, lam)
        if mu is not None:
            y = reference_step(y, w, mu)
    return y


def reference_implicit(points, w, lam):
    """Solve (D + λ(D − W)) y = D x in float64."""
    d = scipy.sparse.diags(np.asarray(w.sum(axis=1)).ravel())
    return scipy.sparse.linalg.spsolve((d + lam * (d - w)).tocsc(), d @ points)
