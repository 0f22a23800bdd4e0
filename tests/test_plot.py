"""``segsim plot OUT`` on a synthetic output directory: metrics written by the real writer
from hand-made arrangements, particles by the real snapshot writer."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np
import pytest

from solver.cli import main
from solver.diagnostics import segregation as seg
from solver.io.metrics import MetricsWriter
from solver.io.snapshots import SnapshotWriter
from solver.plot import COLOURS, FIGURES, plot_run, top_view_image

R, L = 0.025, 0.09
D = np.array([0.002, 0.003])
PERIOD = 0.18
FILES = ("top_view.png", "distribution_S.png", "distribution_L.png",
         "distribution_change.png", "segregation.png", "surface_profile.png")


def lattice(spacing, z_b, rows, species):
    nx = round(L / spacing)
    i, j = np.meshgrid(np.arange(nx), np.arange(rows), indexing="ij")
    pos = np.stack([(i.ravel() + 0.5) * spacing, (j.ravel() - (rows - 1) / 2) * spacing,
                    np.full(i.size, z_b - R)], axis=1)
    return pos, species(i.ravel(), j.ravel()).astype(np.int64)


def mixed():
    a = lattice(2.5e-3, 1.5e-3, 8, lambda i, j: (i + j) % 2)
    b = lattice(2.5e-3, 4.5e-3, 8, lambda i, j: (i + j + 1) % 2)
    return np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]])


def segregated():
    a = lattice(3e-3, 1.0e-3, 8, lambda i, j: 0 * i)
    b = lattice(3e-3, 3.5e-3, 8, lambda i, j: 0 * i + 1)
    return np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]])


def write_run(out, particles=True, times=(0.0, 0.5, 1.0)):
    beds = [mixed(), mixed(), segregated()][:len(times)]
    with MetricsWriter(out, species=["S", "L"], species_diameter=D, pipe_diameter=2 * R,
                       pipe_length=L, band=seg.band_centres(R),
                       x=seg.axial_bin_centres(L, D.max()), case={"case": {"name": "t"}},
                       period=PERIOD, attrs={"large_species": "L", "small_species": "S"}
                       ) as w:
        first = None
        for t, (pos, sp) in zip(times, beds, strict=True):
            m = seg.segregation_metrics(pos, sp, D, R, L, initial=first)
            first = m["distribution"] if first is None else first
            w.append(t, m)
    if particles:
        with SnapshotWriter(out, {"species_names": ["S", "L"], "species_diameter": D}) as s:
            for t, (pos, sp) in zip((0.0, 1.0), (mixed(), segregated()), strict=True):
                n = len(sp)
                s.write(t, 0, {"gid": np.arange(n), "species": sp, "radius": D[sp] / 2,
                               "pos": pos, "vel": np.zeros((n, 3)), "omega": np.zeros((n, 3))})


def assert_not_blank(path):
    img = mpimg.imread(path)[..., :3]
    assert img.shape[0] > 300 and img.shape[1] > 300
    # Something is drawn: a good share of the pixels is neither white nor one flat colour.
    flat = img.reshape(-1, 3)
    background = np.median(flat, axis=0)
    assert np.mean(np.abs(flat - background).sum(axis=1) > 0.1) > 0.01


def test_plot_writes_every_figure(tmp_path, capsys):
    write_run(tmp_path)
    assert main(["plot", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(printed) == sorted(str(tmp_path / FIGURES / f) for f in FILES)
    for f in FILES:
        assert_not_blank(tmp_path / FIGURES / f)


def test_the_top_view_shows_the_species_seen_from_above():
    # With the L layer on top only L's colour (shaded) shows; a mixed top shows both.
    for bed, colours in ((segregated(), {1}), (mixed(), {0, 1})):
        pos, sp = bed
        rgb, view = top_view_image({"pos": pos, "species": sp, "species_diameter": D}, R, L)
        # x along the image's columns, y along its rows, pixels square to 1 %.
        assert rgb.shape[:2] == view.owner.shape[::-1]
        assert view.pixel_x == pytest.approx(view.pixel_y, rel=0.01)
        grain = rgb[view.owner.T >= 0]
        hue = grain / grain.max(axis=1, keepdims=True)
        found = {s for s, c in enumerate(COLOURS[:2])
                 if np.isclose(hue, np.array(c) / max(c), atol=1e-9).all(axis=1).any()}
        assert found == colours
        shade = grain.max(axis=1) / max(COLOURS[1])
        assert shade.min() < 0.6 and shade.max() > 0.99       # darker towards the rims


def test_without_particles_the_top_view_is_left_out(tmp_path):
    write_run(tmp_path, particles=False)
    paths = plot_run(tmp_path)
    assert {p.name for p in paths} == set(FILES) - {"top_view.png"}


def test_one_time_is_enough(tmp_path):
    write_run(tmp_path, times=(0.0,))
    assert {p.name for p in plot_run(tmp_path)} == set(FILES)


def test_no_metrics_is_a_clear_error(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "metrics.zarr") in err and "no metrics store" in err
    write_run(tmp_path, particles=False, times=())
    with pytest.raises(FileNotFoundError, match="no times"):
        plot_run(tmp_path)
