"""Non-matching block interfaces: local cubic interpolation from the neighbour's face.

When two blocks meet at an axial face with different section lattices, a value at a
receiving face node is taken from the donor face by local bicubic interpolation in the
donor's face coordinates (η, ζ):

1. locate: solve X_d(η, ζ) = p for the receiving node p, where X_d is the *same* local
   cubic (4×4-point tensor Lagrange) interpolant of the donor's node coordinates —
   isoparametric, so the located (η, ζ) are fourth-order accurate and the field
   interpolation keeps its order (a bilinear location would cap it at second order).
   Gauss–Newton on the 3×2 system (the face may be curved in 3D); a few nodes of the
   receiving wall ring lie outside the donor's discrete wall by O(h⁴) and are reached by
   the slight extrapolation of the boundary stencil.
2. interpolate: f(p) = Σ w_ab f_d[s_η + a, s_ζ + b], 16 weights per node, stencil shifted
   inward at the face edges. The weights sum to one, so constants are exact.

Fluxes: point values reproduce constants, but the two discrete faces have slightly
different areas (two polygonal approximations of one wall), so a constant flux density
does not carry the same total through both. :func:`conservative_scale` returns the
factor that makes the receiver's integrated flux equal the donor's; apply it to fluxes,
never to interpolated state.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from solver.grid.locate import _lagrange4


@njit(cache=True)
def _dlagrange4(u, w):
    """Derivatives of the cubic Lagrange weights at u (nodes 0..3)."""
    w[0] = -((u - 2) * (u - 3) + (u - 1) * (u - 3) + (u - 1) * (u - 2)) / 6.0
    w[1] = ((u - 2) * (u - 3) + u * (u - 3) + u * (u - 2)) / 2.0
    w[2] = -((u - 1) * (u - 3) + u * (u - 3) + u * (u - 1)) / 2.0
    w[3] = ((u - 1) * (u - 2) + u * (u - 2) + u * (u - 1)) / 6.0


@njit(cache=True)
def _face_eval(face, eta, zeta, X, Xe, Xz):
    n1, n2, _ = face.shape
    c1 = min(max(int(np.floor(eta)), 0), n1 - 2)
    c2 = min(max(int(np.floor(zeta)), 0), n2 - 2)
    s1 = min(max(c1 - 1, 0), n1 - 4)
    s2 = min(max(c2 - 1, 0), n2 - 4)
    wa = np.empty(4)
    wb = np.empty(4)
    da = np.empty(4)
    db = np.empty(4)
    _lagrange4(eta - s1, wa)
    _lagrange4(zeta - s2, wb)
    _dlagrange4(eta - s1, da)
    _dlagrange4(zeta - s2, db)
    for q in range(3):
        X[q] = 0.0
        Xe[q] = 0.0
        Xz[q] = 0.0
        for a in range(4):
            for b in range(4):
                v = face[s1 + a, s2 + b, q]
                X[q] += wa[a] * wb[b] * v
                Xe[q] += da[a] * wb[b] * v
                Xz[q] += wa[a] * db[b] * v
    return s1, s2


@njit(cache=True)
def face_weights(donor: np.ndarray, points: np.ndarray, stencil: np.ndarray,
                 weights: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """Interpolation stencils of receiving points on a donor face.

    Parameters
    ----------
    donor : (n1, n2, 3) donor face node coordinates, m (n1, n2 >= 4).
    points : (m, 3) receiving face nodes, m.
    stencil : (m, 2) int64 out: lower corner (s_η, s_ζ) of each 4×4 stencil.
    weights : (m, 4, 4) float64 out: tensor Lagrange weights.
    coords : (m, 2) float64 out: located donor face coordinates (η, ζ).

    Returns
    -------
    residual : (m,) final |X_d(η, ζ) − p|, m (the projection distance of a point off a
        curved donor face; ~0 on a planar face).
    """
    n1, n2, _ = donor.shape
    m = points.shape[0]
    res = np.empty(m)
    X = np.empty(3)
    Xe = np.empty(3)
    Xz = np.empty(3)
    wa = np.empty(4)
    wb = np.empty(4)
    for t in range(m):
        p = points[t]
        # start at the nearest donor node
        best = 1e300
        eta = 0.0
        zeta = 0.0
        for a in range(n1):
            for b in range(n2):
                d = 0.0
                for q in range(3):
                    d += (donor[a, b, q] - p[q]) ** 2
                if d < best:
                    best = d
                    eta = float(a)
                    zeta = float(b)
        # off the degenerate corner nodes (there X_η ∥ X_ζ) before the first step
        eta = min(max(eta, 0.5), n1 - 1.5)
        zeta = min(max(zeta, 0.5), n2 - 1.5)
        for _ in range(60):
            _face_eval(donor, eta, zeta, X, Xe, Xz)
            r0 = 0.0
            a11 = 0.0
            a12 = 0.0
            a22 = 0.0
            b1 = 0.0
            b2 = 0.0
            for q in range(3):
                r = p[q] - X[q]
                a11 += Xe[q] * Xe[q]
                a12 += Xe[q] * Xz[q]
                a22 += Xz[q] * Xz[q]
                b1 += Xe[q] * r
                b2 += Xz[q] * r
                r0 += r * r
            det = a11 * a22 - a12 * a12
            if det <= 0.0:
                break
            de = (a22 * b1 - a12 * b2) / det
            dz = (a11 * b2 - a12 * b1) / det
            # backtracking: accept the first of step, step/2, … that lowers |r|
            lam = 1.0
            for _ls in range(20):
                e1 = min(max(eta + lam * de, -0.5), n1 - 0.5)
                z1 = min(max(zeta + lam * dz, -0.5), n2 - 0.5)
                _face_eval(donor, e1, z1, X, Xe, Xz)
                r1 = 0.0
                for q in range(3):
                    r1 += (p[q] - X[q]) ** 2
                if r1 <= r0:
                    break
                lam *= 0.5
            eta, zeta = e1, z1
            if lam * (abs(de) + abs(dz)) < 1e-13:
                break
        s1, s2 = _face_eval(donor, eta, zeta, X, Xe, Xz)
        r0 = 0.0
        for q in range(3):
            r0 += (p[q] - X[q]) ** 2
        res[t] = np.sqrt(r0)
        _lagrange4(eta - s1, wa)
        _lagrange4(zeta - s2, wb)
        stencil[t, 0] = s1
        stencil[t, 1] = s2
        coords[t, 0] = eta
        coords[t, 1] = zeta
        for a in range(4):
            for b in range(4):
                weights[t, a, b] = wa[a] * wb[b]
    return res


@njit(cache=True)
def apply_weights(values: np.ndarray, stencil: np.ndarray, weights: np.ndarray,
                  out: np.ndarray) -> None:
    """out[t, c] = Σ_ab weights[t, a, b] values[s_η + a, s_ζ + b, c].

    values : (n1, n2, c) donor face node values; out : (m, c)."""
    for t in range(stencil.shape[0]):
        s1, s2 = stencil[t, 0], stencil[t, 1]
        for c in range(values.shape[2]):
            acc = 0.0
            for a in range(4):
                for b in range(4):
                    acc += weights[t, a, b] * values[s1 + a, s2 + b, c]
            out[t, c] = acc


class FaceInterpolator:
    """Precomputed donor → receiver interpolation for one non-matching face.

    Parameters
    ----------
    donor_face : (n1, n2, 3) donor face nodes, m.
    receiver_face : (r1, r2, 3) receiving face nodes, m.
    """

    def __init__(self, donor_face: np.ndarray, receiver_face: np.ndarray) -> None:
        self.donor_shape = donor_face.shape[:2]
        self.receiver_shape = receiver_face.shape[:2]
        pts = np.ascontiguousarray(receiver_face.reshape(-1, 3), dtype=np.float64)
        m = pts.shape[0]
        self.stencil = np.empty((m, 2), dtype=np.int64)
        self.weights = np.empty((m, 4, 4))
        self.coords = np.empty((m, 2))
        self.residual = face_weights(np.ascontiguousarray(donor_face, dtype=np.float64), pts,
                                     self.stencil, self.weights, self.coords)

    def __call__(self, donor_values: np.ndarray) -> np.ndarray:
        """Interpolate (n1, n2[, c]) donor node values to (r1, r2[, c]) receiver nodes."""
        v = np.asarray(donor_values, dtype=np.float64)
        squeeze = v.ndim == 2
        v = np.ascontiguousarray(v[..., None] if squeeze else v)
        out = np.empty((self.stencil.shape[0], v.shape[2]))
        apply_weights(v, self.stencil, self.weights, out)
        out = out.reshape(self.receiver_shape + (v.shape[2],))
        return out[..., 0] if squeeze else out


def face_integral(face: np.ndarray, values: np.ndarray) -> float:
    """∫ f dA over a face of bilinear quads (corner average × quad area), f (n1, n2)."""
    a = face[1:, :-1] - face[:-1, :-1]
    b = face[:-1, 1:] - face[:-1, :-1]
    c = face[1:, 1:] - face[1:, :-1]
    d = face[1:, 1:] - face[:-1, 1:]
    area = 0.5 * (np.linalg.norm(np.cross(a, b), axis=-1) + np.linalg.norm(np.cross(c, d), axis=-1))
    fm = 0.25 * (values[1:, 1:] + values[:-1, 1:] + values[1:, :-1] + values[:-1, :-1])
    return float((area * fm).sum())


def conservative_scale(donor_face: np.ndarray, donor_flux: np.ndarray,
                       receiver_face: np.ndarray, receiver_flux: np.ndarray) -> float:
    """Factor making Σ receiver fluxes equal Σ donor fluxes (see module docstring)."""
    total_d = face_integral(donor_face, donor_flux)
    total_r = face_integral(receiver_face, receiver_flux)
    return total_d / total_r if total_r != 0.0 else 1.0
