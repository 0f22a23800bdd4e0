"""Wall contacts on triangulated faces: each contact counts once, wherever it falls."""

import numpy as np
import pytest

from solver.dem.contact import ContactModel, Species
from solver.dem.system import DemSystem, Domain
from solver.dem.walls import WallMesh, box_walls, cylinder_walls, plane_wall, prepare_triangles

S = Species(0.002, 2000.0)


def _resting_force(x, y, floor_cell):
    """Normal force of the floor on a sphere held at a fixed small overlap at (x, y)."""
    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=0.0)
    walls = box_walls(0.02, 0.02, None, floor_cell)
    system = DemSystem([S], contact, Domain(0.0, 0.02, True), walls=walls, gravity=(0, 0, 0),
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
    system = DemSystem([S], contact, Domain(0.0, 0.02, True),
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
    system = DemSystem([S], contact, Domain(0.0, 0.02, True), walls=ridge, gravity=(0, 0, 0),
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
