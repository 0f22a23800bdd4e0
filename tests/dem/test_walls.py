"""Wall contacts on triangulated faces: each contact counts once, wherever it falls."""

import numpy as np
import pytest

from solver.dem.contact import ContactModel, Species
from solver.dem.particles import ParticleBox
from solver.dem.system import DemSystem
from solver.dem.walls import WallMesh, box_walls, cylinder_walls, plane_wall, prepare_triangles

S = Species(0.002, 2000.0)


def _resting_force(x, y, floor_cell):
    """Normal force of the floor on a sphere held at a fixed small overlap at (x, y)."""
    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=0.0)
    walls = box_walls(0.02, 0.02, None, floor_cell)
    system = DemSystem([S], contact, ParticleBox(0.0, 0.02, True), walls=walls, gravity=(0, 0, 0),
                       dt=1e-9)
    overlap = 1e-5
    system.add_particles([[x, y, 0.001 - overlap]], [0])
    system.run(1)
    return system.gather()["force"][0], contact.k_n * overlap


@pytest.mark.parametrize("where", ["face", "diagonal", "edge", "vertex"])
def test_floor_contact_counts_once(where):
    # 1 mm faces under a 2 mm sphere: faces two rings away are within its radius too
    cell = 0.001
    x, y = {"face": (0.0102, 0.0107), "diagonal": (0.0105, 0.0105),
            "edge": (0.0105, 0.010), "vertex": (0.010, 0.010)}[where]
    force, expected = _resting_force(x, y, cell)
    # exactly k_n δ upward: one contact, normal to the floor (round-off only)
    assert force[2] == pytest.approx(expected, rel=1e-9)
    assert abs(force[0]) < 1e-12 and abs(force[1]) < 1e-12


def test_box_corner_touches_both_walls():
    # a sphere pressed into the floor-side-wall corner feels both walls, once each
    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=0.0)
    system = DemSystem([S], contact, ParticleBox(0.0, 0.02, True),
                       walls=box_walls(0.02, 0.02, None, 0.002), gravity=(0, 0, 0), dt=1e-9)
    system.add_particles([[0.01, 0.001 - 1e-5, 0.001 - 2e-5]], [0])
    system.run(1)
    f = system.gather()["force"][0]
    assert f[1] == pytest.approx(5000.0 * 1e-5, rel=1e-9)
    assert f[2] == pytest.approx(5000.0 * 2e-5, rel=1e-9)


def test_convex_edge_is_one_contact():
    # a roof ridge: two faces meeting at a convex edge along x, sphere right above it
    ridge = WallMesh(np.array([[0, -0.01, 0], [0.02, -0.01, 0], [0.02, 0, 0.005],
                               [0, 0, 0.005], [0.02, 0.01, 0], [0, 0.01, 0]], float),
                     np.array([[0, 1, 2, 3], [3, 2, 4, 5]]))
    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=0.0)
    system = DemSystem([S], contact, ParticleBox(0.0, 0.02, True), walls=ridge, gravity=(0, 0, 0),
                       dt=1e-9)
    system.add_particles([[0.01, 0.0, 0.005 + 0.001 - 1e-5]], [0])
    system.run(1)
    f = system.gather()["force"][0]
    assert f[2] == pytest.approx(5000.0 * 1e-5, rel=1e-6)
    assert abs(f[1]) < 1e-9


def test_cylinder_normals_point_inward():
    mesh = cylinder_walls(0.025, 0.09, 32, 10)
    tri = prepare_triangles(mesh, length=0.09)
    centroid = tri.points.mean(axis=1)
    radial = -centroid[:, 1:] / np.linalg.norm(centroid[:, 1:], axis=1)[:, None]
    assert np.all(np.sum(tri.normals[:, 1:] * radial, axis=1) > 0.99)


def test_periodic_images_weld_the_seam():
    mesh = plane_wall([0, 0, 0], [0.02, 0, 0], [0, 0.02, 0], 4, 4)
    tri = prepare_triangles(mesh, x0=0.0, length=0.02, reach=0.002)
    assert tri.count > 2 * len(mesh.quads)        # images of the faces at both ends
    # no open edge along the seam once x = 0 and x = L are welded: only y = 0, y = L edges
    open_edges = np.all(tri.edge_neighbour_dir[: 2 * len(mesh.quads)] == 0.0, axis=2)
    assert open_edges.sum() == 2 * 4


def test_bad_wall_mesh_rejected():
    with pytest.raises(ValueError, match="quads"):
        WallMesh(np.zeros((4, 3)), np.array([[0, 1, 2, 9]]))
    with pytest.raises(ValueError, match="degenerate"):
        WallMesh(np.zeros((4, 3)), np.array([[0, 1, 2, 3]])).triangles()


def _force_on(x, y, z, walls, length=0.02, vel=(0.0, 0.0, 0.0)):
    """Contact force (N) on one sphere S at (x, y, z) after one step, x periodic on [0, L)."""
    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=0.0)
    system = DemSystem([S], contact, ParticleBox(0.0, length, True), walls=walls, gravity=(0, 0, 0),
                       dt=1e-9)
    system.add_particles([[x, y, z]], [0], vel=[vel])
    system.run(1)
    return system.gather()["force"][0]


@pytest.mark.parametrize("dx", [0.0, 1e-4, 5e-4, -1e-4, -5e-4, -1e-3])
def test_floor_contact_across_the_seam(dx):
    # 1 mm floor faces under a 2 mm sphere at x = dx (mod L): the faces it reaches lie on
    # both sides of the seam, those across it only as periodic images. Exactly one contact
    # of k_n δ, the same force as the same spot of the face grid in mid-domain.
    length, cell, overlap = 0.02, 0.001, 1e-5
    walls = box_walls(length, 0.02, None, cell)
    z = 0.001 - overlap
    at_seam = _force_on(dx % length, 0.0105, z, walls, length)
    inside = _force_on(0.01 + dx, 0.0105, z, walls, length)
    assert at_seam[2] == pytest.approx(5000.0 * overlap, rel=1e-9)
    assert np.abs(at_seam[:2]).max() < 1e-12
    assert np.allclose(at_seam, inside, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("side", ["face beyond x = L, grain past the seam",
                                  "face beyond x = 0, grain before the seam"])
def test_wall_face_across_the_seam(side):
    # A baffle (a plane x = const facing +x or -x) a little inside one end of the periodic
    # axis; the grain sits just across the seam at the other end: it touches only the
    # baffle's image. One contact, along x, of k_n δ, equal to the same contact in
    # mid-domain, and no force at all with the baffle out of reach.
    length, r, overlap = 0.02, 0.001, 2e-5
    if side.startswith("face beyond x = L"):
        xf, normal, x = length - 3e-4, +1.0, r - 3e-4 - overlap        # grain near x = 0
    else:
        xf, normal, x = 3e-4, -1.0, length - (r - 3e-4 - overlap)      # grain near x = L
    edge_u, edge_v = ([0, 0.02, 0], [0, 0, 0.02]) if normal > 0 else ([0, 0, 0.02],
                                                                       [0, 0.02, 0])
    baffle = plane_wall([xf, 0.0, 0.0], edge_u, edge_v, 5, 5)
    got = _force_on(x, 0.0105, 0.0095, baffle, length)
    assert got[0] == pytest.approx(normal * 5000.0 * overlap, rel=1e-9)
    assert np.abs(got[1:]).max() < 1e-12
    # the same geometry in mid-domain: the grain and the baffle image it touched (at
    # xf - normal L) both moved by normal L/2, so neither is near an end any more
    shifted = plane_wall([xf - 0.5 * normal * length, 0.0, 0.0], edge_u, edge_v, 5, 5)
    x_mid = x + 0.5 * normal * length
    assert 0.25 * length < x_mid < 0.75 * length
    mid = _force_on(x_mid, 0.0105, 0.0095, shifted, length)
    assert np.allclose(got, mid, rtol=1e-9, atol=1e-15)
    # a grain whose gap to the image is just open feels nothing
    away = x + normal * (overlap + 1e-6)
    assert np.abs(_force_on(away % length, 0.0105, 0.0095, baffle, length)).max() == 0.0
