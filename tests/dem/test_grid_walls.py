"""DEM walls made of the boundary grid's wall cell faces (solver.grid.walls)."""

import math

import numpy as np
import pytest

from solver.dem.contact import ContactModel, Species
from solver.dem.particles import ParticleBox
from solver.dem.system import DemSystem
from solver.dem.walls import WallMesh, closest_point_triangle
from solver.grid.pipe import make_pipe
from solver.grid.walls import periodic_extent, wall_quads

S = Species(0.002, 2000.0)


@pytest.fixture(scope="module")
def pipe_walls():
    grid = make_pipe(n_axial=12, n_cross=16)
    vertices, quads = wall_quads(grid)
    return WallMesh(vertices, quads), periodic_extent(grid)


def test_sphere_rests_on_the_pipe_bottom(pipe_walls):
    # At rest at the bottom of the faceted pipe the sphere sinks until the wall carries
    # m g. Recount its contacts by brute force over every face (distinct closest points
    # closer than r): k_n Σ δ n must be m g. Were an edge or vertex counted twice by the
    # kernel, the sphere would sit higher and this sum would fall short.
    mesh, (x0, length) = pipe_walls
    # frictionless, so that the normal forces alone carry the weight
    contact = ContactModel(k_n=5000.0, restitution=0.3, friction=0.0)
    system = DemSystem([S], contact, ParticleBox(x0, length, True), walls=mesh)
    bottom = mesh.vertices[:, 2].min()
    system.add_particles([[x0 + 0.3 * length, 0.0, bottom + 0.0011]], [0])   # in the crease
    system.run(round(0.05 / system.dt))
    p = system.gather()["pos"][0]
    tri, _ = mesh.triangles()
    pts = mesh.vertices[tri]
    r = 0.5 * S.diameter
    points = []
    total = np.zeros(3)
    for a, b, c in pts:
        q = np.array(closest_point_triangle(*p, *a, *b, *c)[:3])
        d = np.linalg.norm(p - q)
        if d < r and not any(np.allclose(q, o, atol=1e-12) for o in points):
            points.append(q)
            total += contact.k_n * (r - d) * (p - q) / d
    assert len(points) >= 1
    assert total[2] == pytest.approx(S.mass * 9.81, rel=1e-3)
    assert np.hypot(total[0], total[1]) < 1e-3 * S.mass * 9.81


def test_particles_stay_inside_the_pipe(pipe_walls):
    mesh, (x0, length) = pipe_walls
    rng = np.random.default_rng(4)
    from solver.dem.insertion import pipe_bed

    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=0.5)
    system = DemSystem([S], contact, ParticleBox(x0, length, True), walls=mesh)
    radius = float(np.max(np.hypot(mesh.vertices[:, 1], mesh.vertices[:, 2])))
    pos, idx = pipe_bed([S], [150], radius - 0.0003, length, rng, x0=x0)
    system.add_particles(pos, idx, vel=rng.normal(0, 0.2, (len(pos), 3)))
    system.run(round(0.05 / system.dt))
    g = system.gather()
    r_centre = np.hypot(g["pos"][:, 1], g["pos"][:, 2])
    # inscribed radius of the faceted wall: cos(π / faces around) of the vertex radius
    n_around = 4 * 16
    assert np.all(r_centre + 0.001 <= radius * math.cos(math.pi / n_around) + 1e-4)
    assert len(g["gid"]) == 150
