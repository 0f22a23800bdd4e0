"""The Verlet list's layout: each particle's touching pairs come first."""

import numpy as np

from solver.validation.problems import bed_system, flowing_bed


def test_touching_pairs_come_first_in_each_list():
    # At a rebuild every particle's entries are ordered touching (d < r_i + r_j) first,
    # then the rest, so that the step's contact test changes direction once per particle.
    # A settled bed: enduring contacts, and non-touching entries within the skin.
    system = bed_system(None)
    system.restore(flowing_bed())
    system.rebuild()
    p = system.p
    start, nbr = system.nbr_start, system.nbr_j
    touching_entries = other_entries = mixed_particles = 0
    for i in range(p.n_own):
        j = nbr[start[i]:start[i + 1]]
        d = np.linalg.norm(p.pos[i] - p.pos[j], axis=1)
        touching = d < p.radius[i] + p.radius[j]
        # once a non-touching entry appears, no touching one follows
        assert not np.any(touching[1:] & ~touching[:-1]), i
        touching_entries += int(touching.sum())
        other_entries += int((~touching).sum())
        mixed_particles += int(touching.any() and not touching.all())
    # the half list holds each pair once: 182 touching entries for 400 grains here
    assert touching_entries >= 100 and other_entries > 0 and mixed_particles >= 50
