"""The radius of the cylinder inside the faceted wall (solver.grid.walls.inscribed_radius)."""

import numpy as np

from solver.grid.pipe import make_pipe
from solver.grid.walls import inscribed_radius, perimeter_indices


def test_inscribed_radius_is_the_nearest_point_of_the_wall_faces():
    grid = make_pipe(n_axial=4, n_cross=12, first_cell=None, beta=1.2)
    r = inscribed_radius(grid)
    # independent: dense sampling of every perimeter chord of a node plane
    ring = perimeter_indices(*grid.nodes.shape[1:3])
    yz = grid.nodes[0, ring[:, 0], ring[:, 1], 1:]
    t = np.linspace(0.0, 1.0, 2001)[:, None, None]
    pts = yz[None] + t * (np.roll(yz, -1, axis=0) - yz)[None]
    sampled = np.sqrt((pts**2).sum(-1)).min()
    assert r <= sampled <= r + 1e-9
    # the nodes are on the circle, the chords inside it
    assert r < 0.025 and np.allclose(np.hypot(yz[:, 0], yz[:, 1]), 0.025, rtol=1e-12)
    # 48 chords on the circle: the widest spans at least 2 pi / 48, so r <= R cos(pi / 48)
    # (equal only for a regular polygon; the elliptic ring is uneven)
    assert r < 0.025 * np.cos(np.pi / 48)
