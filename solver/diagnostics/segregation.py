"""The reference case's segregation metrics (docs/model.md §6, defined in docs/metrics.md).

The only place in segsim that computes them. Every function is a pure function of particle
positions ``pos`` (n, 3) m, species indices ``species`` (n,) (0 .. S-1), the diameter of each
species ``species_diameter`` (S,) m, the pipe radius R (m) and length L (m): no solver
objects.

Geometry: the pipe axis is x (periodic, 0 ≤ x < L), y is horizontal, z up, the axis at
y = z = 0. Heights are measured from the pipe bottom: z_b = z + R.

Metrics (per output time):

- ``vertical_distribution``: per species, the share (%) of its grains whose centre lies in
  each height band [k w, (k + 1) w) of z_b, w = 1 mm, bands from 0 up to the diameter 2R;
  ``distribution_change``: its difference from t = 0 (percentage points);
- ``mean_heights``: per species, the mean centre height z_b (m);
- ``segregation_index``: (h̄_large − h̄_small) / ((d_large + d_small) / 2), the rise of the
  large grains' mean height above the small grains', in mean grain diameters;
- ``top_view`` (a z-buffer of the spheres seen from above) and from it
  ``visible_fraction`` (share of each species among the grains whose top point is seen),
  ``visible_area_fraction`` (share of the seen area) and ``surface_profile`` (median
  height of the seen surface per axial bin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

#: Height band of the vertical distributions (m): the paper's 1 mm.
BAND_WIDTH = 1e-3

#: Top-view pixels per smallest diameter: at d/16 the centre of the pixel under a grain's
#: top point lies within d/23 of it, where the sphere is only d/500 below its top.
PIXELS_PER_DIAMETER = 16

#: The keys of :func:`segregation_metrics`, in the order the store lists them.
METRIC_NAMES = ("distribution", "distribution_change", "mean_height", "segregation_index",
                "visible_fraction", "visible_area_fraction", "surface_height")


def heights(pos: ArrayLike, pipe_radius: float) -> np.ndarray:
    """Centre heights above the pipe bottom, z_b = z + R (m), shape (n,)."""
    return np.asarray(pos, dtype=np.float64).reshape(-1, 3)[:, 2] + pipe_radius


# ------------------------------------------------------------------------ vertical bands
def band_edges(pipe_radius: float, band_width: float = BAND_WIDTH) -> np.ndarray:
    """Edges 0, w, 2w, ... (m) of the height bands, up to (at least) the pipe diameter 2R.

    Returns
    -------
    (nb + 1,) float64, nb = ceil(2R / w)
    """
    if band_width <= 0:
        raise ValueError(f"band_width must be > 0, got {band_width}")
    # The tolerance keeps 50 mm / 1 mm at 50 bands despite rounding.
    nb = max(1, int(np.ceil(2.0 * pipe_radius / band_width - 1e-9)))
    return band_width * np.arange(nb + 1)


def band_centres(pipe_radius: float, band_width: float = BAND_WIDTH) -> np.ndarray:
    """Centre heights z_b (m) of the bands of :func:`band_edges`, shape (nb,)."""
    e = band_edges(pipe_radius, band_width)
    return 0.5 * (e[:-1] + e[1:])


def vertical_distribution(pos: ArrayLike, species: ArrayLike, n_species: int,
                          pipe_radius: float, band_width: float = BAND_WIDTH) -> np.ndarray:
    """Per species, the share of its grains whose centre lies in each height band (%).

    Band k holds k w ≤ z_b < (k + 1) w. Each row sums to 100 when every grain's centre is
    inside the pipe (a centre below the bottom or above the top is in no band, so a row
    summing to less says so); a species with no grains is all NaN.

    Parameters
    ----------
    pos : (n, 3) m
    species : (n,) int, 0 .. n_species - 1
    n_species : S
    pipe_radius : R (m)
    band_width : w (m)

    Returns
    -------
    (S, nb) float64 %, nb as in :func:`band_edges`
    """
    zb = heights(pos, pipe_radius)
    sp = np.asarray(species, dtype=np.int64).ravel()
    nb = band_edges(pipe_radius, band_width).size - 1
    k = np.floor(zb / band_width).astype(np.int64)
    inside = (k >= 0) & (k < nb)
    counts = np.zeros((n_species, nb))
    np.add.at(counts, (sp[inside], k[inside]), 1.0)
    total = np.bincount(sp, minlength=n_species)[:n_species].astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return 100.0 * counts / total[:, None]


def distribution_change(distribution: ArrayLike, initial: ArrayLike) -> np.ndarray:
    """Change of the vertical distributions from t = 0 (percentage points), (S, nb)."""
    return np.asarray(distribution, dtype=np.float64) - np.asarray(initial, dtype=np.float64)


# ------------------------------------------------------------------ mean heights, index
def mean_heights(pos: ArrayLike, species: ArrayLike, n_species: int,
                 pipe_radius: float) -> np.ndarray:
    """Per species, the mean centre height z_b (m), shape (S,); NaN for an absent species."""
    zb = heights(pos, pipe_radius)
    sp = np.asarray(species, dtype=np.int64).ravel()
    total = np.bincount(sp, minlength=n_species)[:n_species].astype(np.float64)
    sums = np.bincount(sp, weights=zb, minlength=n_species)[:n_species]
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums / total


def size_pair(species_diameter: ArrayLike, large: int | None = None,
              small: int | None = None) -> tuple[int, int]:
    """The species the segregation index compares: (large, small) indices.

    By default the largest and the smallest diameter; with several species of one size
    (or to compare others) name them.

    Raises
    ------
    ValueError
        if the two are the same species, or the default is ambiguous (a tie).
    """
    d = np.asarray(species_diameter, dtype=np.float64).ravel()
    if large is None:
        if np.count_nonzero(d == d.max()) > 1:
            raise ValueError(f"several species have the largest diameter {d.max()} m: name "
                             "the large one")
        large = int(np.argmax(d))
    if small is None:
        if np.count_nonzero(d == d.min()) > 1:
            raise ValueError(f"several species have the smallest diameter {d.min()} m: "
                             "name the small one")
        small = int(np.argmin(d))
    if not (0 <= large < d.size and 0 <= small < d.size) or large == small:
        raise ValueError(f"large={large}, small={small}: need two different species of "
                         f"0 .. {d.size - 1}")
    return int(large), int(small)


def segregation_index(mean_height: ArrayLike, species_diameter: ArrayLike,
                      large: int | None = None, small: int | None = None) -> float:
    """(h̄_large − h̄_small) / d̄, d̄ = (d_large + d_small) / 2 (dimensionless).

    How far, in mean grain diameters, the large grains' mean centre height lies above the
    small grains': 0 for a well-mixed bed, > 0 with the large grains on top, < 0 below. The
    diameter rather than the bed depth scales it because it needs no estimate of the bed
    surface (which itself moves as the bed becomes uneven) and reads as a migration
    distance in grains; times the ratio d̄ / H it becomes the fraction of the depth H.

    Parameters
    ----------
    mean_height : (S,) m, from :func:`mean_heights`
    species_diameter : (S,) m
    large, small : species indices (default: the largest and the smallest diameter)
    """
    large, small = size_pair(species_diameter, large, small)
    h = np.asarray(mean_height, dtype=np.float64).ravel()
    d = np.asarray(species_diameter, dtype=np.float64).ravel()
    return float((h[large] - h[small]) / (0.5 * (d[large] + d[small])))


# ---------------------------------------------------------------------------- top view
@dataclass(frozen=True)
class TopView:
    """The bed seen from above: per pixel of the (x, y) plane, the grain seen and how high.

    Pixel (i, j) covers x in [i px, (i + 1) px) and y in [−R + j py, −R + (j + 1) py);
    px = L / nx and py = 2R / ny, so that the raster tiles the periodic length exactly.

    Attributes
    ----------
    owner : (nx, ny) int64, the index of the grain seen at the pixel centre, −1 for none
    height : (nx, ny) float64 m, height z_b of the sphere surface seen there (NaN for none)
    pixel_x, pixel_y : px, py (m)
    pipe_radius, pipe_length : R, L (m)
    """

    owner: np.ndarray
    height: np.ndarray
    pixel_x: float
    pixel_y: float
    pipe_radius: float
    pipe_length: float

    @property
    def x_centres(self) -> np.ndarray:
        """(nx,) m."""
        return (np.arange(self.owner.shape[0]) + 0.5) * self.pixel_x

    @property
    def y_centres(self) -> np.ndarray:
        """(ny,) m."""
        return -self.pipe_radius + (np.arange(self.owner.shape[1]) + 0.5) * self.pixel_y

    def pixel_of(self, x: ArrayLike, y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Pixel indices (i, j) of points (x, y) (m), x taken modulo L, j clipped."""
        nx, ny = self.owner.shape
        i = np.floor(np.mod(np.asarray(x, dtype=np.float64), self.pipe_length)
                     / self.pixel_x).astype(np.int64) % nx
        j = np.floor((np.asarray(y, dtype=np.float64) + self.pipe_radius)
                     / self.pixel_y).astype(np.int64)
        return i, np.clip(j, 0, ny - 1)


@njit(cache=True)
def _zbuffer(x, y, zb, r, length, y0, px, py, owner, height):
    """Per pixel, keep the sphere whose surface z_b + sqrt(r² − ρ²) above the pixel centre
    is highest (ρ: horizontal distance to the centre); x periodic with period ``length``."""
    nx, ny = owner.shape
    for p in range(x.size):
        xp = x[p] % length
        rp = r[p]
        i0 = int(np.floor((xp - rp) / px))
        i1 = int(np.floor((xp + rp) / px))
        j0 = max(0, int(np.floor((y[p] - rp - y0) / py)))
        j1 = min(ny - 1, int(np.floor((y[p] + rp - y0) / py)))
        for a in range(i0, i1 + 1):
            dx = (a + 0.5) * px - xp           # unwrapped, so the distance is the short one
            ia = a % nx                        # the pixel it is, across the seam
            for b in range(j0, j1 + 1):
                dy = y0 + (b + 0.5) * py - y[p]
                q = rp * rp - dx * dx - dy * dy
                if q > 0.0:
                    h = zb[p] + np.sqrt(q)
                    if h > height[ia, b]:
                        height[ia, b] = h
                        owner[ia, b] = p


def top_view(pos: ArrayLike, species: ArrayLike, species_diameter: ArrayLike,
             pipe_radius: float, pipe_length: float, pixel: float | None = None) -> TopView:
    """The bed seen from above (looking down −z), as a z-buffer of the spheres.

    A pixel shows the grain whose sphere surface above the pixel centre is highest, as an
    orthographic camera above the bed would: a grain on the flank of a larger one shows
    where its surface is above the larger one's, even if its top point is lower.

    Parameters
    ----------
    pos : (n, 3) m
    species : (n,) int
    species_diameter : (S,) m
    pipe_radius, pipe_length : R, L (m); the raster spans 0 ≤ x < L, −R ≤ y < R
    pixel : target pixel size (m), default the smallest diameter / 16; the actual pixels
        are L / ceil(L / pixel) by 2R / ceil(2R / pixel)
    """
    p = np.asarray(pos, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(species_diameter, dtype=np.float64).ravel()
    if pixel is None:
        pixel = float(d.min()) / PIXELS_PER_DIAMETER
    nx = max(1, int(np.ceil(pipe_length / pixel - 1e-9)))
    ny = max(1, int(np.ceil(2.0 * pipe_radius / pixel - 1e-9)))
    px, py = pipe_length / nx, 2.0 * pipe_radius / ny
    owner = np.full((nx, ny), -1, dtype=np.int64)
    height = np.full((nx, ny), -np.inf)
    r = 0.5 * d[np.asarray(species, dtype=np.int64).ravel()]
    _zbuffer(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]),
             np.ascontiguousarray(p[:, 2] + pipe_radius), np.ascontiguousarray(r),
             float(pipe_length), -float(pipe_radius), px, py, owner, height)
    height[owner < 0] = np.nan
    return TopView(owner, height, px, py, float(pipe_radius), float(pipe_length))


def visible_particles(view: TopView, pos: ArrayLike) -> np.ndarray:
    """Which grains are visible from above: (n,) bool.

    A grain is visible when it is the one seen at its own top point (x, y): no other grain's
    surface is above its top there. A grain that only shows a sliver beside the grains
    covering its top does not count.
    """
    p = np.asarray(pos, dtype=np.float64).reshape(-1, 3)
    i, j = view.pixel_of(p[:, 0], p[:, 1])
    return view.owner[i, j] == np.arange(p.shape[0])


def visible_fraction(view: TopView, pos: ArrayLike, species: ArrayLike,
                     n_species: int) -> np.ndarray:
    """Share of each species among the grains visible from above (:func:`visible_particles`).

    Returns
    -------
    (S,) float64, summing to 1; NaN if no grain is visible
    """
    sp = np.asarray(species, dtype=np.int64).ravel()
    seen = np.bincount(sp[visible_particles(view, pos)], minlength=n_species)[:n_species]
    with np.errstate(invalid="ignore", divide="ignore"):
        return seen / seen.sum()


def visible_area_fraction(view: TopView, species: ArrayLike, n_species: int) -> np.ndarray:
    """Share of the top view's covered area that shows each species, (S,), summing to 1.

    What the eye sees in a photograph from above; it weights a large grain by its area, so
    a mixed surface shows more of the large species than its share of visible grains.
    """
    sp = np.asarray(species, dtype=np.int64).ravel()
    seen = view.owner[view.owner >= 0]
    area = np.bincount(sp[seen], minlength=n_species)[:n_species]
    with np.errstate(invalid="ignore", divide="ignore"):
        return area / area.sum()


# ------------------------------------------------------------------------------ surface
def _n_bins(pipe_length: float, bin_width: float) -> int:
    if bin_width <= 0:
        raise ValueError(f"bin_width must be > 0, got {bin_width}")
    return max(1, int(round(pipe_length / bin_width)))


def axial_bin_edges(pipe_length: float, bin_width: float) -> np.ndarray:
    """Edges (m) of the axial bins: round(L / w) equal bins tiling 0 ≤ x ≤ L, (nx + 1,)."""
    return np.linspace(0.0, pipe_length, _n_bins(pipe_length, bin_width) + 1)


def axial_bin_centres(pipe_length: float, bin_width: float) -> np.ndarray:
    """Centres (m) of the bins of :func:`axial_bin_edges`, (nx,)."""
    e = axial_bin_edges(pipe_length, bin_width)
    return 0.5 * (e[:-1] + e[1:])


def surface_profile(view: TopView, bin_width: float) -> np.ndarray:
    """Height of the bed surface above the pipe bottom per axial bin (m), (nx,).

    The median, over the bin's pixels that show a grain, of the height of the surface seen
    from above (:func:`top_view`). The median ignores the few pixels of a grain lifted
    above the bed and of the gaps between surface grains; on a layer of touching spheres it
    lies about 0.3 r below their tops (the median of sqrt(r² − ρ²) over a disc is r/√2). A
    bin with no grain is NaN. Bins as in :func:`axial_bin_edges` (about ``bin_width``).
    """
    nbin = _n_bins(view.pipe_length, bin_width)
    col_bin = np.minimum((view.x_centres / (view.pipe_length / nbin)).astype(np.int64),
                         nbin - 1)
    out = np.full(nbin, np.nan)
    for b in range(nbin):
        h = view.height[col_bin == b]
        h = h[np.isfinite(h)]
        if h.size:
            out[b] = np.median(h)
    return out


# --------------------------------------------------------------------------- all at once
def segregation_metrics(pos: ArrayLike, species: ArrayLike, species_diameter: ArrayLike,
                        pipe_radius: float, pipe_length: float, *,
                        initial: ArrayLike | None = None, band_width: float = BAND_WIDTH,
                        bin_width: float | None = None, pixel: float | None = None,
                        large: int | None = None, small: int | None = None
                        ) -> dict[str, np.ndarray]:
    """Every metric of one arrangement, keyed by :data:`METRIC_NAMES`.

    Parameters
    ----------
    pos : (n, 3) m
    species : (n,) int, 0 .. S - 1
    species_diameter : (S,) m
    pipe_radius, pipe_length : R, L (m)
    initial : (S, nb) %, the distribution at t = 0; None: this arrangement is t = 0
    band_width : height band (m)
    bin_width : axial bin of the surface profile (m), default the largest diameter
    pixel : top-view pixel (m), default the smallest diameter / 16
    large, small : the species the index compares (default by diameter, see
        :func:`size_pair`); with a single species the index is NaN

    Returns
    -------
    dict: ``distribution`` and ``distribution_change`` (S, nb) %, ``mean_height`` (S,) m,
    ``segregation_index`` () 1, ``visible_fraction`` and ``visible_area_fraction`` (S,) 1,
    ``surface_height`` (nx,) m
    """
    d = np.asarray(species_diameter, dtype=np.float64).ravel()
    ns = d.size
    if bin_width is None:
        bin_width = float(d.max())
    dist = vertical_distribution(pos, species, ns, pipe_radius, band_width)
    h = mean_heights(pos, species, ns, pipe_radius)
    index = segregation_index(h, d, large, small) if ns > 1 else np.nan
    view = top_view(pos, species, d, pipe_radius, pipe_length, pixel)
    return {
        "distribution": dist,
        "distribution_change": distribution_change(dist, dist if initial is None
                                                   else initial),
        "mean_height": h,
        "segregation_index": np.asarray(index, dtype=np.float64),
        "visible_fraction": visible_fraction(view, pos, species, ns),
        "visible_area_fraction": visible_area_fraction(view, species, ns),
        "surface_height": surface_profile(view, bin_width),
    }
