"""Walls as triangulated quadrilateral faces, and the closest-point geometry on them.

The DEM walls are the boundary grid's wall cell faces: quadrilaterals over shared vertices,
each ordered so that ``(v1 - v0) x (v3 - v0)`` points into the domain. Each quad is split
along its diagonal into two triangles, so that a (possibly non-planar) grid face is an exact
union of planar pieces. A particle touches a triangle when the distance from its centre to
the triangle is less than its radius.

Edge and vertex contacts are deduplicated by *feature*: a contact whose closest point lies on
an edge (or a vertex) shared with another face is counted once, and not at all if a face that
contains that edge (vertex) already gives a face-interior contact (see
:func:`solver.dem.kernels.wall_contacts_of`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from solver.build import CACHE, FASTMATH

# Closest-point feature codes returned by closest_point_triangle.
FEATURE_FACE = 0
FEATURE_EDGE_AB, FEATURE_EDGE_BC, FEATURE_EDGE_CA = 1, 2, 3
FEATURE_VERTEX_A, FEATURE_VERTEX_B, FEATURE_VERTEX_C = 4, 5, 6


@dataclass(frozen=True)
class WallMesh:
    """Wall surface as quads over shared vertices.

    Attributes
    ----------
    vertices : (nv, 3) float64, m
    quads : (nq, 4) int64, indices into ``vertices``, ordered so that
        ``(v1 - v0) x (v3 - v0)`` points into the domain.
    """

    vertices: np.ndarray
    quads: np.ndarray

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        q = np.ascontiguousarray(self.quads, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"wall vertices must have shape (nv, 3), got {v.shape}")
        if q.ndim != 2 or q.shape[1] != 4:
            raise ValueError(f"wall quads must have shape (nq, 4), got {q.shape}")
        if q.size and (q.min() < 0 or q.max() >= len(v)):
            raise ValueError("wall quads index vertices out of range")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "quads", q)

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """Split each quad into two triangles (v0 v1 v2) and (v0 v2 v3).

        Returns
        -------
        tri_vertex_ids : (2 nq, 3) int64
        tri_normals : (2 nq, 3) float64, unit normals into the domain
        """
        q = self.quads
        tri = np.empty((2 * len(q), 3), dtype=np.int64)
        tri[0::2] = q[:, [0, 1, 2]]
        tri[1::2] = q[:, [0, 2, 3]]
        p = self.vertices[tri]
        nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        length = np.linalg.norm(nrm, axis=1)
        if np.any(length <= 0.0):
            raise ValueError("wall mesh has a degenerate (zero-area) face")
        return tri, nrm / length[:, None]

    @staticmethod
    def merge(*meshes: WallMesh) -> WallMesh:
        verts, quads, offset = [], [], 0
        for m in meshes:
            verts.append(m.vertices)
            quads.append(m.quads + offset)
            offset += len(m.vertices)
        return WallMesh(np.concatenate(verts), np.concatenate(quads))


def plane_wall(origin, edge_u, edge_v, nu: int, nv: int) -> WallMesh:
    """A planar rectangle ``origin + s edge_u + t edge_v`` (s, t in [0, 1]) as nu x nv quads.

    The inward normal is ``edge_u x edge_v``.
    """
    origin, edge_u, edge_v = (np.asarray(a, dtype=np.float64) for a in (origin, edge_u, edge_v))
    s = np.linspace(0.0, 1.0, nu + 1)
    t = np.linspace(0.0, 1.0, nv + 1)
    ss, tt = np.meshgrid(s, t, indexing="ij")
    verts = origin + ss[..., None] * edge_u + tt[..., None] * edge_v
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1)
    return WallMesh(verts.reshape(-1, 3), quads.reshape(-1, 4))


def box_walls(length: float, width: float, height: float | None, cell: float,
              x0: float = 0.0) -> WallMesh:
    """Floor z = 0 and side walls y = 0, y = width of a box periodic along x.

    With ``height`` given, a lid at z = height closes the box.
    """
    nx = max(1, round(length / cell))
    ny = max(1, round(width / cell))
    h = height if height is not None else 4.0 * width
    nz = max(1, round(h / cell))
    parts = [
        plane_wall([x0, 0, 0], [length, 0, 0], [0, width, 0], nx, ny),            # floor, +z
        plane_wall([x0, 0, 0], [0, 0, h], [length, 0, 0], nz, nx),                 # y = 0, +y
        plane_wall([x0, width, 0], [length, 0, 0], [0, 0, h], nx, nz),             # y = w, -y
    ]
    if height is not None:
        parts.append(plane_wall([x0, 0, height], [0, width, 0], [length, 0, 0], ny, nx))
    return WallMesh.merge(*parts)


def closed_box_walls(lx: float, ly: float, lz: float, cell: float) -> WallMesh:
    """All six faces of the box [0, lx] x [0, ly] x [0, lz], normals inward."""
    n = [max(1, round(a / cell)) for a in (lx, ly, lz)]
    return WallMesh.merge(
        plane_wall([0, 0, 0], [0, ly, 0], [0, 0, lz], n[1], n[2]),        # x = 0, +x
        plane_wall([lx, 0, 0], [0, 0, lz], [0, ly, 0], n[2], n[1]),       # x = lx, -x
        plane_wall([0, 0, 0], [0, 0, lz], [lx, 0, 0], n[2], n[0]),        # y = 0, +y
        plane_wall([0, ly, 0], [lx, 0, 0], [0, 0, lz], n[0], n[2]),       # y = ly, -y
        plane_wall([0, 0, 0], [lx, 0, 0], [0, ly, 0], n[0], n[1]),        # z = 0, +z
        plane_wall([0, 0, lz], [0, ly, 0], [lx, 0, 0], n[1], n[0]),       # z = lz, -z
    )


def cylinder_walls(radius: float, length: float, n_around: int, n_along: int,
                   x0: float = 0.0, centre=(0.0, 0.0)) -> WallMesh:
    """Inner surface of a circular pipe along x, as n_along x n_around quads.

    Vertices lie on the circle; the axis is at (y, z) = ``centre``. Normals point inward.
    """
    theta = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    xs = np.linspace(x0, x0 + length, n_along + 1)
    yy = centre[0] + radius * np.cos(theta)
    zz = centre[1] + radius * np.sin(theta)
    verts = np.empty((n_along + 1, n_around, 3))
    verts[..., 0] = xs[:, None]
    verts[..., 1] = yy[None, :]
    verts[..., 2] = zz[None, :]
    idx = np.arange((n_along + 1) * n_around).reshape(n_along + 1, n_around)
    nxt = np.roll(idx, -1, axis=1)
    # (v1 - v0) along +x, (v3 - v0) along +theta: x̂ × θ̂ = -r̂ points inward.
    quads = np.stack([idx[:-1], idx[1:], nxt[1:], nxt[:-1]], axis=-1)
    return WallMesh(verts.reshape(-1, 3), quads.reshape(-1, 4))


@njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy", inline="always")
def closest_point_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point on triangle abc to p, and its feature (Ericson, RTCD 5.1.5).

    Returns (qx, qy, qz, feature) with feature one of the FEATURE_* codes.
    """
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 4
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 5
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 1
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 6
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 3
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 2
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return (ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0)


# Edge kinds (WallTriangles.edge_kind), as seen from the domain side of a face.
EDGE_FLAT = 0        # the face across is coplanar (within FLAT_SIN): never a closest point
EDGE_CONCAVE = 1     # the face across bends toward the domain by at most 90 degrees
EDGE_OTHER = 2       # convex, sharper than 90 degrees concave, or open (no face across)
FLAT_SIN = 1e-7      # |sin| of the angle between coplanar neighbours' planes at most this


@dataclass(frozen=True)
class WallTriangles:
    """Kernel-ready wall geometry: triangles with the adjacency the contact test needs.

    Attributes
    ----------
    points : (nt, 3, 3) float64, corner coordinates (m), periodic images included
    normals : (nt, 3) float64, unit normals into the domain
    corner_vertex : (nt, 3) int64, welded vertex id of each corner (images share ids)
    edge_neighbour_dir : (nt, 3, 3) float64, for edge e (corners e, e+1) the unit in-plane
        direction from the edge into the face across it; zero on an open boundary edge
    vertex_start : (nv + 1,) int64 and vertex_dir : (m, 3) float64, CSR list of the unit
        directions from each vertex along its edges
    offset : (nt,) float64, n·a of each face's plane (m)
    edge_inward : (nt, 3, 3) float64, for edge e the unit in-plane normal pointing into
        the face (a point x projects inside the face's half-plane of e iff
        (x - corner e)·edge_inward >= 0)
    edge_kind : (nt, 3) int64, EDGE_FLAT / EDGE_CONCAVE / EDGE_OTHER
    edge_lift : (nt, 3) float64, edge_neighbour_dir · normal: how fast the face across
        rises toward the domain (> 0 concave)
    patch : (nt,) int64, flat patch id: faces connected through flat edges share it
    vertex_flat : (nv,) int64, 1 if every edge at the vertex is flat (a vertex inside a
        flat patch, never a closest point of the surface)
    """

    points: np.ndarray
    normals: np.ndarray
    corner_vertex: np.ndarray
    edge_neighbour_dir: np.ndarray
    vertex_start: np.ndarray
    vertex_dir: np.ndarray
    offset: np.ndarray | None = None
    edge_inward: np.ndarray | None = None
    edge_kind: np.ndarray | None = None
    edge_lift: np.ndarray | None = None
    patch: np.ndarray | None = None
    vertex_flat: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.offset is None:     # built from the first six fields alone
            extra = _edge_classes(self.points, self.normals, self.corner_vertex,
                                  self.edge_neighbour_dir, len(self.vertex_start) - 1)
            for name, value in extra.items():
                object.__setattr__(self, name, value)

    @property
    def count(self) -> int:
        return len(self.points)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _edge_classes(pts, normals, corner, edge_nbr, nv, images=None) -> dict[str, np.ndarray]:
    """Plane offsets, in-plane edge normals, edge kinds, flat patches and flat vertices.

    ``images``: for the last len(images) faces, periodic images, the index of the face
    each copies (an image continues that face's patch); None: every face is the mesh's.
    """
    nt = len(pts)
    nb = nt if images is None else nt - len(images)
    offset = np.einsum("ij,ij->i", normals, pts[:, 0]) if nt else np.zeros(0)
    inward = np.zeros((nt, 3, 3))
    for e in range(3):
        a, b = pts[:, e], pts[:, (e + 1) % 3]
        inward[:, e] = _unit(np.cross(normals, b - a))
    lift = np.einsum("tej,tj->te", edge_nbr, normals) if nt else np.zeros((0, 3))
    has_nbr = np.linalg.norm(edge_nbr, axis=-1) > 0.5
    # coplanar: the face across continues the plane, its inward direction opposite to ours
    cont = np.einsum("tej,tej->te", edge_nbr, inward) if nt else np.zeros((0, 3))
    flat = has_nbr & (np.abs(lift) <= FLAT_SIN) & (cont < -1.0 + FLAT_SIN)
    concave = has_nbr & ~flat & (lift > 0.0) & (cont <= 0.0)
    kind = np.full((nt, 3), EDGE_OTHER, dtype=np.int64)
    kind[concave] = EDGE_CONCAVE
    kind[flat] = EDGE_FLAT
    # flat patches: union-find over the mesh's own faces joined by flat edges (by vertex ids)
    parent = np.arange(nb)

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    owner: dict[tuple[int, int], int] = {}
    for t in range(nb):
        for e in range(3):
            if not flat[t, e]:
                continue
            key = (min(corner[t, e], corner[t, (e + 1) % 3]),
                   max(corner[t, e], corner[t, (e + 1) % 3]))
            o = owner.setdefault(key, t)
            if o != t:
                parent[find(t)] = find(o)
    patch = np.array([find(t) for t in range(nb)], dtype=np.int64)
    if images is not None:
        patch = np.concatenate([patch, patch[images]])
    vflat = np.ones(max(nv, 0), dtype=np.int64)
    for e in range(3):
        bad = kind[:, e] != EDGE_FLAT
        vflat[corner[bad, e]] = 0
        vflat[corner[bad, (e + 1) % 3]] = 0
    return {"offset": np.ascontiguousarray(offset),
            "edge_inward": np.ascontiguousarray(inward),
            "edge_kind": np.ascontiguousarray(kind), "edge_lift": np.ascontiguousarray(lift),
            "patch": patch, "vertex_flat": vflat}


def prepare_triangles(mesh: WallMesh, *, x0: float = 0.0, length: float | None = None,
                      reach: float = 0.0) -> WallTriangles:
    """Triangulate ``mesh``, weld its vertices and find the adjacency of edges and vertices.

    With ``length`` (a periodic axis along x from x0), vertices at x0 and x0 + length are
    the same vertex, and faces within ``reach`` of either end get an image shifted by one
    period, so a particle at the seam sees the wall across it.
    """
    tri, normals = mesh.triangles()
    pts = mesh.vertices[tri]                       # (nt, 3, 3)
    key = mesh.vertices.copy()
    if length is not None:
        key[:, 0] = np.mod(key[:, 0] - x0, length)
        key[np.isclose(key[:, 0], length, rtol=0, atol=1e-9), 0] = 0.0
    # Weld on a 1 nm lattice: grid generators produce bit-different copies of shared points.
    _, weld = np.unique(np.round(key / 1e-9).astype(np.int64), axis=0, return_inverse=True)
    corner = weld.reshape(-1)[tri]
    nt = len(tri)

    # In-plane direction from edge (c, c+1) into the face, toward its third corner.
    inward = np.zeros((nt, 3, 3))
    for e in range(3):
        a, b, c = pts[:, e], pts[:, (e + 1) % 3], pts[:, (e + 2) % 3]
        u = _unit(b - a)
        w = c - a
        inward[:, e] = _unit(w - np.sum(w * u, axis=1, keepdims=True) * u)
    edge_nbr = np.zeros((nt, 3, 3))
    edges: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for t in range(nt):
        for e in range(3):
            va, vb = corner[t, e], corner[t, (e + 1) % 3]
            edges.setdefault((min(va, vb), max(va, vb)), []).append((t, e))
    for sharing in edges.values():
        if len(sharing) < 2:
            continue
        for t, e in sharing:
            other_t, other_e = next(s for s in sharing if s[0] != t)
            edge_nbr[t, e] = inward[other_t, other_e]

    nv = int(weld.max()) + 1 if len(weld) else 0
    dirs: list[list[np.ndarray]] = [[] for _ in range(nv)]
    for t in range(nt):
        for c in range(3):
            v = corner[t, c]
            for o in (1, 2):
                dirs[v].append(pts[t, (c + o) % 3] - pts[t, c])
    vstart = np.zeros(nv + 1, dtype=np.int64)
    vstart[1:] = np.cumsum([len(d) for d in dirs])
    vdir = _unit(np.array([d for ds in dirs for d in ds]).reshape(-1, 3))

    sel = np.zeros(0, dtype=np.int64)
    if length is not None:
        xmin = pts[:, :, 0].min(axis=1)
        xmax = pts[:, :, 0].max(axis=1)
        lo = np.nonzero(xmin < x0 + reach)[0]
        hi = np.nonzero(xmax > x0 + length - reach)[0]
        shift = np.zeros(3)
        extra_pts = []
        for idx, sign in ((lo, 1.0), (hi, -1.0)):
            shift[0] = sign * length
            extra_pts.append(pts[idx] + shift)
        sel = np.concatenate([lo, hi])
        pts = np.concatenate([pts, *extra_pts])
        normals = np.concatenate([normals, normals[sel]])
        corner = np.concatenate([corner, corner[sel]])
        edge_nbr = np.concatenate([edge_nbr, edge_nbr[sel]])
    extra = _edge_classes(pts, normals, corner, edge_nbr, nv, images=sel)
    return WallTriangles(np.ascontiguousarray(pts), np.ascontiguousarray(normals),
                         np.ascontiguousarray(corner), np.ascontiguousarray(edge_nbr),
                         vstart, np.ascontiguousarray(vdir), **extra)


def no_walls() -> WallTriangles:
    """An empty wall set (a particle gas with periodic or no boundaries)."""
    return WallTriangles(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3), np.int64),
                         np.zeros((0, 3, 3)), np.zeros(1, np.int64), np.zeros((0, 3)))
