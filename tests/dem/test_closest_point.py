"""walls.closest_point_triangle against independent computations.

Two references that share nothing with Ericson's region tests in the routine:
- brute force over the features: the projection onto the plane if it falls inside, the
  projections clamped onto the three edge segments, the three corners; the nearest wins;
- a numerical minimisation of |p - (a + s (b - a) + t (c - a))|² over the barycentric
  triangle s, t >= 0, s + t <= 1 (scipy SLSQP).
Points are drawn in each of the seven Voronoi regions of random triangles (thin and
obtuse ones included), by construction, and at random around them.
"""

import numpy as np
import pytest

from solver.dem.walls import (
    FEATURE_EDGE_AB,
    FEATURE_EDGE_BC,
    FEATURE_EDGE_CA,
    FEATURE_FACE,
    FEATURE_VERTEX_A,
    FEATURE_VERTEX_B,
    FEATURE_VERTEX_C,
    closest_point_triangle,
)

EDGES = {FEATURE_EDGE_AB: (0, 1), FEATURE_EDGE_BC: (1, 2), FEATURE_EDGE_CA: (2, 0)}
VERTICES = {FEATURE_VERTEX_A: 0, FEATURE_VERTEX_B: 1, FEATURE_VERTEX_C: 2}


def routine(p, tri):
    """(q (3,), feature) from the routine under test; p (3,), tri (3, 3) corners (m)."""
    qx, qy, qz, feat = closest_point_triangle(*p, *tri[0], *tri[1], *tri[2])
    return np.array([qx, qy, qz]), int(feat)


def brute_force(p, tri):
    """Nearest point of triangle tri to p by trying every feature (m)."""
    a, b, c = tri
    cands = list(tri)
    for u, v in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - u, v - u) / np.dot(v - u, v - u), 0.0, 1.0)
        cands.append(u + t * (v - u))
    # plane projection, kept when its barycentric coordinates are all >= 0
    m = np.array([b - a, c - a]).T
    st = np.linalg.lstsq(m, p - a, rcond=None)[0]
    if st[0] >= 0.0 and st[1] >= 0.0 and st.sum() <= 1.0:
        cands.append(a + m @ st)
    cands = np.array(cands)
    return cands[np.argmin(np.linalg.norm(cands - p, axis=1))]


def minimised(p, tri):
    """Nearest point by minimising over the barycentric triangle (scipy SLSQP) (m)."""
    from scipy.optimize import minimize

    a, b, c = tri
    scale = np.linalg.norm(b - a) + np.linalg.norm(c - a)

    def f(st):
        r = (a + st[0] * (b - a) + st[1] * (c - a) - p) / scale
        return r @ r

    def grad(st):
        r = (a + st[0] * (b - a) + st[1] * (c - a) - p) / scale
        return 2.0 * np.array([r @ (b - a), r @ (c - a)]) / scale

    best = None
    for start in ([1 / 3, 1 / 3], [0.05, 0.05], [0.9, 0.05], [0.05, 0.9]):
        res = minimize(f, start, jac=grad, method="SLSQP", bounds=[(0, 1), (0, 1)],
                       constraints=[{"type": "ineq", "fun": lambda st: 1.0 - st[0] - st[1],
                                     "jac": lambda st: np.array([-1.0, -1.0])}],
                       options={"ftol": 1e-16, "maxiter": 200})
        if best is None or res.fun < best.fun:
            best = res
    return a + best.x[0] * (b - a) + best.x[1] * (c - a)


def random_triangle(rng):
    """Corners (3, 3) in m, a few mm across; every fourth one thin or obtuse."""
    tri = rng.normal(0.0, 0.003, (3, 3))
    kind = rng.integers(4)
    if kind == 1:      # thin: c close to the line ab
        tri[2] = tri[0] + 0.6 * (tri[1] - tri[0]) + 0.03 * rng.normal(0.0, 0.003, 3)
    elif kind == 2:    # obtuse at a
        tri[2] = tri[0] - 0.4 * (tri[1] - tri[0]) + 0.5 * rng.normal(0.0, 0.003, 3)
    return tri


def outward_edge_normals(tri):
    """Unit in-plane normals of edges ab, bc, ca pointing away from the triangle."""
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    n /= np.linalg.norm(n)
    out = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        m = np.cross(tri[j] - tri[i], n)
        m /= np.linalg.norm(m)
        k = 3 - i - j
        if np.dot(m, tri[k] - tri[i]) > 0.0:
            m = -m
        out.append(m)
    return n, out


def point_in_region(rng, tri, feature):
    """A point p whose closest point is in ``feature``, and that closest point (m)."""
    n, m = outward_edge_normals(tri)
    size = np.linalg.norm(tri[1] - tri[0])
    h = rng.uniform(-1.0, 1.0) * size      # off the plane, either side
    if feature == FEATURE_FACE:
        s, t = rng.dirichlet([1.0, 1.0, 1.0])[:2]
        q = tri[0] + s * (tri[1] - tri[0]) + t * (tri[2] - tri[0])
        return q + h * n, q
    if feature in EDGES:
        i, j = EDGES[feature]
        e = {(0, 1): 0, (1, 2): 1, (2, 0): 2}[(i, j)]
        q = tri[i] + rng.uniform(0.02, 0.98) * (tri[j] - tri[i])
        return q + rng.uniform(0.01, 1.0) * size * m[e] + h * n, q
    v = VERTICES[feature]
    # the vertex region is the cone of positive combinations of its two edges' normals
    e1, e2 = {0: (0, 2), 1: (0, 1), 2: (1, 2)}[v]
    w = rng.uniform(0.01, 1.0) * m[e1] + rng.uniform(0.01, 1.0) * m[e2]
    return tri[v] + size * w + h * n, tri[v]


def test_every_voronoi_region_gives_its_feature_and_point():
    rng = np.random.default_rng(42)
    features = [FEATURE_FACE, *EDGES, *VERTICES]
    seen = dict.fromkeys(features, 0)
    for _ in range(300):
        tri = random_triangle(rng)
        for feature in features:
            p, q_expected = point_in_region(rng, tri, feature)
            q, feat = routine(p, tri)
            scale = np.linalg.norm(tri[1] - tri[0])
            assert feat == feature, (p, tri)
            assert np.linalg.norm(q - q_expected) < 1e-12 * scale + 1e-15
            assert np.linalg.norm(q - brute_force(p, tri)) < 1e-12 * scale + 1e-15
            seen[feat] += 1
    assert all(count == 300 for count in seen.values()), seen


def test_random_points_against_brute_force():
    rng = np.random.default_rng(7)
    hits = dict.fromkeys(range(7), 0)
    for _ in range(3000):
        tri = random_triangle(rng)
        p = tri.mean(axis=0) + rng.normal(0.0, 0.004, 3)
        q, feat = routine(p, tri)
        ref = brute_force(p, tri)
        # the same nearest point, and so the same distance, to round-off
        assert np.linalg.norm(q - ref) < 1e-12 * np.abs(tri).max() + 1e-15
        # the feature says where q is: a corner, on an edge, or inside the face
        if feat in VERTICES:
            assert np.array_equal(q, tri[VERTICES[feat]])
        elif feat in EDGES:
            i, j = EDGES[feat]
            u = tri[j] - tri[i]
            t = np.dot(q - tri[i], u) / np.dot(u, u)
            assert -1e-12 <= t <= 1 + 1e-12
            assert np.linalg.norm(q - tri[i] - t * u) < 1e-12 * np.linalg.norm(u)
        hits[feat] += 1
    assert min(hits.values()) > 50, hits     # random points fell in all seven regions


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_against_numerical_minimisation(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        tri = random_triangle(rng)
        p = tri.mean(axis=0) + rng.normal(0.0, 0.004, 3)
        q, _ = routine(p, tri)
        ref = minimised(p, tri)
        d, d_ref = np.linalg.norm(p - q), np.linalg.norm(p - ref)
        # the minimiser converges to ~1e-8 of the triangle size; it never beats the routine
        assert abs(d - d_ref) < 1e-8 * np.abs(tri).max()
        assert d <= d_ref + 1e-14
        assert np.linalg.norm(q - ref) < 1e-6 * np.abs(tri).max()
