"""Plane entries (classify_wall_entries) give the wall forces of the full triangle test.

Between rebuilds a particle moves at most half the skin. Particles are set near the walls
(the pipe grid's own faces, a box of faces smaller than the spheres, a convex ridge), their
lists classified there, then moved by random displacements of up to half the skin: the
wall pass over the classified entries must give the force, torque, energy and wall springs
of the same pass with every listed triangle tested in full (the springs compared by
normal, not by slot: the slot a new contact takes depends on the order of candidates).
"""

import numpy as np
import pytest

from solver.dem import kernels as K
from solver.dem.contact import ContactModel, Species
from solver.dem.particles import ParticleBox
from solver.dem.system import DemSystem
from solver.dem.walls import WallMesh, box_walls
from solver.grid.pipe import make_pipe
from solver.grid.walls import periodic_extent, wall_quads

S, L = Species(0.002, 2000.0), Species(0.003, 2000.0)
SKIN = 0.0005


def _ridge() -> WallMesh:
    # a floor with a convex ridge along x (two faces meeting at 160 degrees), 1 mm faces
    xs = np.linspace(0.0, 0.02, 21)
    ys = np.array([-0.01, -0.005, -0.001, 0.0, 0.001, 0.005, 0.01])
    zs = 0.002 - np.abs(ys) * np.tan(np.radians(10.0))
    verts = np.array([[x, y, z] for x in xs for y, z in zip(ys, zs, strict=True)])
    ny = len(ys)
    quads = [[i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1]
             for i in range(len(xs) - 1) for j in range(ny - 1)]
    return WallMesh(verts, np.array(quads))


def _case(name):
    if name == "pipe":
        grid = make_pipe(n_axial=8, n_cross=12, first_cell=0.003)
        mesh = WallMesh(*wall_quads(grid))
        x0, length = periodic_extent(grid)
    elif name == "box":
        mesh, x0, length = box_walls(0.02, 0.012, 0.01, 0.0015), 0.0, 0.02
    else:
        mesh, x0, length = _ridge(), 0.0, 0.02
    return mesh, x0, length


def _near_wall_points(mesh, rng, n, reach):
    """Points within ``reach`` of the mesh's faces, on the domain side, near edges too."""
    tri, nrm = mesh.triangles()
    pts = mesh.vertices[tri]
    t = rng.integers(0, len(tri), n)
    # barycentric points biased toward edges and corners
    w = rng.dirichlet([0.3, 0.3, 0.3], n)
    base = np.einsum("nk,nkj->nj", w, pts[t])
    return base + nrm[t] * rng.uniform(-0.1 * reach, reach, n)[:, None]


@pytest.mark.parametrize("name", ["pipe", "box", "ridge"])
def test_plane_entries_match_the_full_test(name):
    rng = np.random.default_rng(7)
    mesh, x0, length = _case(name)
    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=0.5)
    system = DemSystem([S, L], contact, ParticleBox(x0, length, True), walls=mesh,
                       skin=SKIN, gravity=(0.0, 0.0, 0.0))
    n = 400
    sp = rng.integers(0, 2, n)
    pos = _near_wall_points(mesh, rng, n, 0.0015 + SKIN)
    pos[:, 0] = x0 + np.mod(pos[:, 0] - x0, length)
    system.add_particles(pos, sp, vel=rng.normal(0.0, 0.05, (n, 3)),
                         omega=rng.normal(0.0, 20.0, (n, 3)))
    system.rebuild()
    p, w, t = system.p, system.walls, system.tables
    m = p.n_own
    assert system.wall_plane_start[-1] > 0           # some entries did become planes
    cand_start, cand_tri = K.build_wall_list(m, p.pos, p.radius, system.skin, w.points,
                                             *system._grid())
    no_planes = np.zeros(m + 1, dtype=np.int64)
    moved = 0
    for _ in range(6):
        d = rng.normal(size=(m, 3))
        d *= (0.5 * SKIN * rng.uniform(0.0, 1.0, m) ** (1 / 3)
              / np.linalg.norm(d, axis=1))[:, None]
        x = np.ascontiguousarray(p.pos_ref[:m] + d)
        out = []
        for entries in ((system.wall_plane_start, system.wall_plane, system.wall_start,
                         system.wall_tri),
                        (no_planes, system.wall_plane[:0], cand_start, cand_tri)):
            force, torque = np.zeros((m, 3)), np.zeros((m, 3))
            slot_n, slot_hist = p.slot_n[:m].copy(), p.slot_hist[:m].copy()
            e = K.wall_pass(m, x, p.vel_c, p.omega_c, p.radius, p.species, force, torque,
                            *entries, w.points, w.normals, w.corner_vertex,
                            w.edge_neighbour_dir, w.vertex_start, w.vertex_dir, slot_n,
                            slot_hist, t.law, system.dt, system._scratch_f,
                            system._scratch_i)
            # slots in a canonical order: which slot a contact takes depends on the order
            # its candidates come in, and a contact finds its slot by normal each step
            slots = np.concatenate([slot_n, slot_hist], axis=2)
            keys = np.round(slots[:, :, :3], 9)
            order = np.lexsort((keys[:, :, 2], keys[:, :, 1], keys[:, :, 0]), axis=1)
            out.append((force, torque, e, np.take_along_axis(slots, order[:, :, None], 1)))
        (f1, t1, e1, s1), (f2, t2, e2, s2) = out
        scale = np.abs(f2).max()
        assert scale > 0.0
        np.testing.assert_allclose(f1, f2, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(t1, t2, rtol=0, atol=1e-9 * max(np.abs(t2).max(), 1e-30))
        assert e1 == pytest.approx(e2, rel=1e-9)
        np.testing.assert_allclose(s1[:, :, :3], s2[:, :, :3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(s1[:, :, 3:], s2[:, :, 3:], rtol=0,
                                   atol=1e-9 * max(np.abs(s2[:, :, 3:]).max(), 1e-30))
        moved += int(np.count_nonzero(np.abs(f2).sum(axis=1)))
    assert moved > 100    # many of the moved particles touch a wall
