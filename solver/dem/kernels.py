"""Numba kernels of the DEM step: cell binning, Verlet lists, walls, the fused step.

Conventions
-----------
- Local particles ``0 .. n_own-1`` are owned (integrated here); ``n_own .. n_own+n_ghost-1``
  are ghosts (copies of other ranks' particles, or periodic images), read but not moved.
- Positions, velocities, ... are (capacity, 3) float64; per-particle scalars (capacity,).
- ``vel`` holds the leapfrog half-step velocity v_{n-1/2}; ``vel_c`` the contact velocity
  v_n ≈ v_{n-1/2} + Δt/2 a_{n-1}, used by the dashpots (second order in Δt, and what a
  ghost carries). The same for ``omega``/``omega_c``.
- Half Verlet list in CSR form: ``nbr_start[i] .. nbr_start[i+1]`` are the partners j of
  owned i with j > i (owned) or j a ghost. ``nbr_hist[k]`` is the tangential spring
  ξ (m) of entry k, in i's frame (force on i is -k_t ξ).
- Pair constants come from the (ns+1, ns+1, 5) table ``law`` (contact.PairTables.law)
  indexed by species; index ns is the wall.
"""

import functools

import numpy as np
from numba import njit

from solver.build import CACHE, FASTMATH
from solver.dem.contact import LAW_ETA_N, LAW_ETA_T, LAW_FRICTION, LAW_K_N, LAW_K_T
from solver.dem.walls import EDGE_CONCAVE, EDGE_FLAT, closest_point_triangle

MAX_WALL_SLOTS = 4          # simultaneous wall contacts with tangential history
MAX_WALL_CANDIDATES = 64    # wall faces touching one particle at once (more are ignored)
SLOT_MATCH_COS = 0.7        # a wall contact keeps its history while its normal turns < 45°


# --------------------------------------------------------------------------- cell grid
@njit(cache=CACHE)
def cell_index(x, y, z, origin, inv_h, dims):
    ix = int((x - origin[0]) * inv_h)
    iy = int((y - origin[1]) * inv_h)
    iz = int((z - origin[2]) * inv_h)
    ix = min(max(ix, 0), dims[0] - 1)
    iy = min(max(iy, 0), dims[1] - 1)
    iz = min(max(iz, 0), dims[2] - 1)
    return ix + dims[0] * (iy + dims[1] * iz)


@njit(cache=CACHE)
def bin_particles(pos, n, origin, inv_h, dims):
    """CSR cell lists of particles 0..n-1: (cell_start (ncell+1), cell_items (n))."""
    ncell = dims[0] * dims[1] * dims[2]
    start = np.zeros(ncell + 1, dtype=np.int64)
    cells = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell_index(pos[i, 0], pos[i, 1], pos[i, 2], origin, inv_h, dims)
        cells[i] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(n, dtype=np.int64)
    for i in range(n):
        items[fill[cells[i]]] = i
        fill[cells[i]] += 1
    return start, items


@njit(cache=CACHE)
def sort_order_by_cell(pos, n, origin, inv_h, dims):
    """Counting sort of particles 0..n-1 by cell: the permutation (new -> old)."""
    return bin_particles(pos, n, origin, inv_h, dims)[1]


# --------------------------------------------------------------------------- histories
@njit(cache=CACHE)
def histories_to_partners(n_own, gid, nbr_start, nbr_j, nbr_hist,
                          partner_n, partner_gid, partner_hist):
    """Per-particle tables of the active tangential springs, keyed by partner global id.

    Each owned particle gets (partner gid, ξ in its own frame); an owned-owned pair is
    written to both ends (ξ and -ξ), so that a particle carries its contacts when it
    migrates or is re-sorted. Returns the largest table length needed.
    """
    maxp = partner_gid.shape[1]
    need = 0
    for i in range(n_own):
        partner_n[i] = 0
    for i in range(n_own):
        for k in range(nbr_start[i], nbr_start[i + 1]):
            hx, hy, hz = nbr_hist[k, 0], nbr_hist[k, 1], nbr_hist[k, 2]
            if hx == 0.0 and hy == 0.0 and hz == 0.0:
                continue
            j = nbr_j[k]
            m = partner_n[i]
            if m < maxp:
                partner_gid[i, m] = gid[j]
                partner_hist[i, m, 0] = hx
                partner_hist[i, m, 1] = hy
                partner_hist[i, m, 2] = hz
            partner_n[i] = m + 1
            need = max(need, m + 1)
            if j < n_own:
                m = partner_n[j]
                if m < maxp:
                    partner_gid[j, m] = gid[i]
                    partner_hist[j, m, 0] = -hx
                    partner_hist[j, m, 1] = -hy
                    partner_hist[j, m, 2] = -hz
                partner_n[j] = m + 1
                need = max(need, m + 1)
    return need


# --------------------------------------------------------------------------- lists
@njit(cache=CACHE)
def build_neighbour_list(n_own, n_tot, pos, radius, gid, skin, origin, inv_h, dims,
                         partner_n, partner_gid, partner_hist):
    """Half Verlet list (CSR) of pairs closer than r_i + r_j + skin, histories restored.

    Each particle's entries hold the pairs touching now (d < r_i + r_j) first, then the
    rest. Returns (nbr_start (n_own+1,), nbr_j (m,), nbr_hist (m, 3)).
    """
    cell_start, cell_items = bin_particles(pos, n_tot, origin, inv_h, dims)
    nx, ny, nz = dims[0], dims[1], dims[2]
    counts = np.zeros(n_own + 1, dtype=np.int64)
    for sweep in range(2):
        if sweep == 1:
            for i in range(n_own):
                counts[i + 1] += counts[i]
            nbr_j = np.empty(counts[n_own], dtype=np.int64)
            nbr_hist = np.zeros((counts[n_own], 3))
        for i in range(n_own):
            xi, yi, zi, ri = pos[i, 0], pos[i, 1], pos[i, 2], radius[i]
            c = cell_index(xi, yi, zi, origin, inv_h, dims)
            cx = c % nx
            cy = (c // nx) % ny
            cz = c // (nx * ny)
            k = counts[i] if sweep == 1 else 0
            k_back = counts[i + 1] - 1 if sweep == 1 else 0
            for dz in range(-1, 2):
                jz = cz + dz
                if jz < 0 or jz >= nz:
                    continue
                for dy in range(-1, 2):
                    jy = cy + dy
                    if jy < 0 or jy >= ny:
                        continue
                    for dx in range(-1, 2):
                        jx = cx + dx
                        if jx < 0 or jx >= nx:
                            continue
                        cc = jx + nx * (jy + ny * jz)
                        for q in range(cell_start[cc], cell_start[cc + 1]):
                            j = cell_items[q]
                            if j < n_own and j <= i:
                                continue
                            ddx = xi - pos[j, 0]
                            ddy = yi - pos[j, 1]
                            ddz = zi - pos[j, 2]
                            reach = ri + radius[j] + skin
                            d2 = ddx * ddx + ddy * ddy + ddz * ddz
                            if d2 < reach * reach:
                                if sweep == 0:
                                    k += 1
                                    continue
                                # Touching pairs first, the rest from the end: the step's
                                # contact test then mostly goes one way per particle.
                                rsum = ri + radius[j]
                                if d2 < rsum * rsum:
                                    e = k
                                    k += 1
                                else:
                                    e = k_back
                                    k_back -= 1
                                nbr_j[e] = j
                                gj = gid[j]
                                for m in range(min(partner_n[i], partner_gid.shape[1])):
                                    if partner_gid[i, m] == gj:
                                        nbr_hist[e, 0] = partner_hist[i, m, 0]
                                        nbr_hist[e, 1] = partner_hist[i, m, 1]
                                        nbr_hist[e, 2] = partner_hist[i, m, 2]
                                        break
            if sweep == 0:
                counts[i + 1] = k
    return counts, nbr_j, nbr_hist


@njit(cache=CACHE)
def point_triangle_distance2(px, py, pz, tri_pts, t):
    qx, qy, qz, _ = closest_point_triangle(
        px, py, pz, tri_pts[t, 0, 0], tri_pts[t, 0, 1], tri_pts[t, 0, 2],
        tri_pts[t, 1, 0], tri_pts[t, 1, 1], tri_pts[t, 1, 2],
        tri_pts[t, 2, 0], tri_pts[t, 2, 1], tri_pts[t, 2, 2])
    return (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2


@njit(cache=CACHE)
def build_wall_list(n_own, pos, radius, skin, tri_pts, origin, inv_h, dims):
    """Per owned particle, the wall triangles closer than r + skin (CSR).

    Only the triangles whose reach-expanded bounding box meets the cell grid are binned
    (the grid spans this rank's particles and a cell more, so no other triangle is within
    reach of any of them; on two ranks that is half the pipe's), and each candidate's
    distance is computed once, into a list that grows as it fills.
    """
    ntri = tri_pts.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    ncell = nx * ny * nz
    h = 1.0 / inv_h
    rmax = 0.0
    for i in range(n_own):
        rmax = max(rmax, radius[i])
    reach = rmax + skin
    # Bin each triangle into every cell its reach-expanded bounding box overlaps.
    lo = np.empty((ntri, 3), dtype=np.int64)
    hi = np.empty((ntri, 3), dtype=np.int64)
    near = np.zeros(ntri, dtype=np.bool_)
    cstart = np.zeros(ncell + 1, dtype=np.int64)
    for t in range(ntri):
        near[t] = True
        for a in range(3):
            mn = min(tri_pts[t, 0, a], tri_pts[t, 1, a], tri_pts[t, 2, a]) - reach
            mx = max(tri_pts[t, 0, a], tri_pts[t, 1, a], tri_pts[t, 2, a]) + reach
            if mx < origin[a] or mn > origin[a] + dims[a] * h:
                near[t] = False
            lo[t, a] = min(max(int(np.floor((mn - origin[a]) / h)), 0), dims[a] - 1)
            hi[t, a] = min(max(int(np.floor((mx - origin[a]) / h)), 0), dims[a] - 1)
        if not near[t]:
            continue
        for iz in range(lo[t, 2], hi[t, 2] + 1):
            for iy in range(lo[t, 1], hi[t, 1] + 1):
                for ix in range(lo[t, 0], hi[t, 0] + 1):
                    cstart[ix + nx * (iy + ny * iz) + 1] += 1
    for c in range(ncell):
        cstart[c + 1] += cstart[c]
    fill = cstart[:-1].copy()
    items = np.empty(cstart[ncell], dtype=np.int64)
    for t in range(ntri):
        if not near[t]:
            continue
        for iz in range(lo[t, 2], hi[t, 2] + 1):
            for iy in range(lo[t, 1], hi[t, 1] + 1):
                for ix in range(lo[t, 0], hi[t, 0] + 1):
                    c = ix + nx * (iy + ny * iz)
                    items[fill[c]] = t
                    fill[c] += 1
    counts = np.zeros(n_own + 1, dtype=np.int64)
    wall_tri = np.empty(max(16, 4 * n_own), dtype=np.int64)
    k = 0
    for i in range(n_own):
        c = cell_index(pos[i, 0], pos[i, 1], pos[i, 2], origin, inv_h, dims)
        ri = radius[i] + skin
        for q in range(cstart[c], cstart[c + 1]):
            t = items[q]
            if point_triangle_distance2(pos[i, 0], pos[i, 1], pos[i, 2], tri_pts, t) < ri * ri:
                if k == wall_tri.shape[0]:
                    grown = np.empty(2 * k, dtype=np.int64)
                    grown[:k] = wall_tri
                    wall_tri = grown
                wall_tri[k] = t
                k += 1
        counts[i + 1] = k
    return counts, wall_tri[:k].copy()


# --------------------------------------------------------------------------- contact law
ROTATION_SERIES = 1e-6   # ε below which the spring's rescaling uses its series (5ε³/16 < 4e-19)


@njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy", inline="always")
def spring_dashpot(nx, ny, nz, overlap, vcx, vcy, vcz, hx, hy, hz, kn, kt, etan, etat, mu, dt):
    """Force on the particle, and its new tangential spring, of one contact.

    n points from the partner (or wall) to the particle; ``overlap`` δ_n (m) is r_i + r_j - d
    at this step, negative for a gap; v_c is the particle's contact-point velocity relative
    to the partner; (hx, hy, hz) is the spring ξ before the step.

    Leapfrog applies the force at t_n over the step [t_n - Δt/2, t_n + Δt/2]. A contact
    that begins or ends inside that interval is active over only a fraction f of it, and
    the dashpot force, which does not vanish at δ = 0, would otherwise act for the whole
    step: an error of order η_n v Δt per impact, first order in Δt/t_c and dependent on
    where in a step the impact falls (up to -5% in e at Δt = t_c/50 for e = 0.3). With
    δ(t) = δ_n - v_n (t - t_n) over the step,

        f = clip(1/2 + δ_n / (|v_n| Δt), 0, 1),

    the dashpots and the tangential displacement increment are weighted by f, the
    exact step integrals of a dashpot that acts while δ(t) > 0. The spring k_n max(δ_n, 0)
    is left as it is: it vanishes at δ = 0, its switching error is already second order,
    and of zero mean (leapfrog is time-reversible), which a velocity-weighted spring is
    not (it gained energy in every undamped contact, docs/dem.md). The caller must pass
    every pair with δ_n > -|v_n| Δt / 2. Scalars only, so that the hot loop passes no
    arrays (and no reference counts).
    Returns (fx, fy, fz, ftx, fty, ftz, hx, hy, hz, elastic energy) in N, N, m, J.
    """
    vn = vcx * nx + vcy * ny + vcz * nz
    spring = max(overlap, 0.0)
    fn = kn * spring - etan * vn
    fdt = dt
    fetat = etat
    half = 0.5 * dt * abs(vn)
    if overlap < half:
        # the contact switches on or off within this step (rare: no extra work otherwise)
        f = 0.5 + 0.5 * overlap / half if overlap > -half else 0.0
        fn = kn * spring - f * etan * vn
        fdt = f * dt
        fetat = f * etat
    vtx = vcx - vn * nx
    vty = vcy - vn * ny
    vtz = vcz - vn * nz
    # Rotate the stored spring into the current tangent plane, keeping its length.
    h2 = hx * hx + hy * hy + hz * hz
    if h2 > 0.0:
        hn = hx * nx + hy * ny + hz * nz
        hn2 = hn * hn
        hx -= hn * nx
        hy -= hn * ny
        hz -= hn * nz
        if hn2 < ROTATION_SERIES * h2:
            # |ξ| / |ξ - (ξ·n) n| = (1 - ε)^(-1/2) = 1 + ε/2 + 3ε²/8 + O(ε³), ε = (ξ·n)²/|ξ|²
            # (n turns little in a step): the cut term is below round-off, and there is
            # no square root on the contact's critical path
            eps = hn2 / h2
            scale = 1.0 + eps * (0.5 + 0.375 * eps)
            hx *= scale
            hy *= scale
            hz *= scale
        else:
            p2 = hx * hx + hy * hy + hz * hz
            if p2 > 0.0:
                scale = np.sqrt(h2 / p2)
                hx *= scale
                hy *= scale
                hz *= scale
    hx += vtx * fdt
    hy += vty * fdt
    hz += vtz * fdt
    ftx = -kt * hx - fetat * vtx
    fty = -kt * hy - fetat * vty
    ftz = -kt * hz - fetat * vtz
    fmax = mu * max(fn, 0.0)
    ft2 = ftx * ftx + fty * fty + ftz * ftz
    if ft2 > fmax * fmax:
        # Coulomb slider: cap |F_t| and set the spring to what the capped force implies.
        s = fmax / np.sqrt(ft2)
        ftx *= s
        fty *= s
        ftz *= s
        if kt > 0.0:
            hx = -(ftx + fetat * vtx) / kt
            hy = -(fty + fetat * vty) / kt
            hz = -(ftz + fetat * vtz) / kt
    energy = 0.5 * kn * spring * spring + 0.5 * kt * (hx * hx + hy * hy + hz * hz)
    return fn * nx + ftx, fn * ny + fty, fn * nz + ftz, ftx, fty, ftz, hx, hy, hz, energy


# --------------------------------------------------------------------------- walls
PLANE_WIDTH = 8   # a plane entry: (n, n·a, m, m·b - tol): contact test n·p - n·a, clip m·p - ...
CLIP_TOL = 1e-9   # a clip line is passed at m·p >= m·b - CLIP_TOL r (ties of coplanar faces)
CLASS_DROP, CLASS_FACE, CLASS_GENERAL = 0, 1, 2


@njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy", inline="always")
def _segment_distance2(px, py, pz, ax, ay, az, bx, by, bz):
    abx, aby, abz = bx - ax, by - ay, bz - az
    l2 = abx * abx + aby * aby + abz * abz
    t = ((px - ax) * abx + (py - ay) * aby + (pz - az) * abz) / l2 if l2 > 0.0 else 0.0
    t = min(max(t, 0.0), 1.0)
    dx = px - (ax + t * abx)
    dy = py - (ay + t * aby)
    dz = pz - (az + t * abz)
    return dx * dx + dy * dy + dz * dz


@njit(cache=CACHE)
def classify_wall_entries(n_own, pos, radius, skin, cand_start, cand_tri, tri_pts, tri_nrm,
                          tri_off, edge_inward, edge_kind, edge_lift, tri_vert, vert_start,
                          vert_dir, vertex_flat, patch):
    """Split each particle's wall triangles into plane entries and general entries.

    Between two rebuilds a particle stays within rho = skin/2 of where it is now, so the
    closest point of a triangle stays within rho of today's q0 (the projection onto a
    convex set does not expand distances), and the projection onto the plane within rho
    of today's. A triangle is
    - dropped if its interior cannot become the closest point (the projection is more
      than rho from the triangle) and no edge or vertex that can counts;
    - a face if its interior can, but no edge or vertex that can counts;
    - general (the full closest-point test each step) otherwise.
    An edge within rho never counts when it is flat (the face across continues the plane:
    its points are never the closest of the surface) or concave (the face across rises
    toward the domain, by at most 90 degrees) with the particle in front of the plane by
    more than rho: (p - q)·u = a cos + sd sin > 0, the test of wall_pass. A vertex within
    rho never counts when every edge at it is flat, or when the particle projects onto the
    inside of one of its edges by more than rho.
    The faces of one flat patch (joined by flat edges) become one plane entry when none
    of them is general and the patch's non-flat edges within rho of the projection all
    lie on one line L, with no non-flat vertex within rho: the patch then covers exactly
    the side of L the faces lie on, within rho (a coplanar face not in the list cannot be
    touched before the next rebuild), so the contact is n·p - n·a < r_c on that side of
    L, the face contact of wall_pass. Otherwise the patch's faces stay general.
    Returns (plane_start, plane (m, PLANE_WIDTH), gen_start, gen_tri).
    """
    ntot = cand_tri.shape[0]
    plane_start = np.zeros(n_own + 1, dtype=np.int64)
    plane = np.zeros((ntot, PLANE_WIDTH))
    gen_start = np.zeros(n_own + 1, dtype=np.int64)
    gen_tri = np.empty(ntot, dtype=np.int64)
    cls = np.zeros(ntot, dtype=np.int64)
    depth = np.zeros(ntot)       # how far inside the face the projection is (m)
    done = np.zeros(ntot, dtype=np.bool_)
    n_plane = 0
    n_gen = 0
    rho = 0.5 * skin * (1.0 + 1e-9) + 1e-15
    rho2 = rho * rho
    for i in range(n_own):
        px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
        margin = 1e-6 * (radius[i] + skin)
        c0, c1 = cand_start[i], cand_start[i + 1]
        for k in range(c0, c1):
            t = cand_tri[k]
            done[k] = False
            nx, ny, nz = tri_nrm[t, 0], tri_nrm[t, 1], tri_nrm[t, 2]
            sd = px * nx + py * ny + pz * nz - tri_off[t]
            smin = 1e300
            for e in range(3):
                se = ((px - tri_pts[t, e, 0]) * edge_inward[t, e, 0]
                      + (py - tri_pts[t, e, 1]) * edge_inward[t, e, 1]
                      + (pz - tri_pts[t, e, 2]) * edge_inward[t, e, 2])
                smin = min(smin, se)
            depth[k] = smin
            qx, qy, qz, _ = closest_point_triangle(
                px, py, pz, tri_pts[t, 0, 0], tri_pts[t, 0, 1], tri_pts[t, 0, 2],
                tri_pts[t, 1, 0], tri_pts[t, 1, 1], tri_pts[t, 1, 2],
                tri_pts[t, 2, 0], tri_pts[t, 2, 1], tri_pts[t, 2, 2])
            countable = False
            for e in range(3):
                kind = edge_kind[t, e]
                if kind == EDGE_FLAT:
                    continue
                f = (e + 1) % 3
                if _segment_distance2(qx, qy, qz, tri_pts[t, e, 0], tri_pts[t, e, 1],
                                      tri_pts[t, e, 2], tri_pts[t, f, 0], tri_pts[t, f, 1],
                                      tri_pts[t, f, 2]) > rho2:
                    continue
                if kind == EDGE_CONCAVE and (sd - rho) * edge_lift[t, e] > margin:
                    continue
                countable = True
            for c in range(3):
                v = tri_vert[t, c]
                if vertex_flat[v] == 1:
                    continue
                dx = px - tri_pts[t, c, 0]
                dy = py - tri_pts[t, c, 1]
                dz = pz - tri_pts[t, c, 2]
                if ((qx - tri_pts[t, c, 0]) ** 2 + (qy - tri_pts[t, c, 1]) ** 2
                        + (qz - tri_pts[t, c, 2]) ** 2) > rho2:
                    continue
                inside_edge = False
                for qq in range(vert_start[v], vert_start[v + 1]):
                    if (dx * vert_dir[qq, 0] + dy * vert_dir[qq, 1]
                            + dz * vert_dir[qq, 2]) > rho + margin:
                        inside_edge = True
                        break
                if not inside_edge:
                    countable = True
            # the interior is reachable if the projection is within rho of the triangle
            reach2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2 - sd * sd
            if countable:
                cls[k] = CLASS_GENERAL
            elif reach2 <= rho2:
                cls[k] = CLASS_FACE
            else:
                cls[k] = CLASS_DROP
        # Group by flat patch.
        for k in range(c0, c1):
            if done[k]:
                continue
            pk = patch[cand_tri[k]]
            any_general = False
            any_face = False
            best = -1
            for k2 in range(k, c1):
                if done[k2] or patch[cand_tri[k2]] != pk:
                    continue
                if cls[k2] == CLASS_GENERAL:
                    any_general = True
                elif cls[k2] == CLASS_FACE:
                    any_face = True
                    if best < 0 or depth[k2] > depth[best]:
                        best = k2
            merge = any_face and not any_general
            lmx = lmy = lmz = 0.0
            lc = -1.0
            has_line = False
            if merge:
                tb = cand_tri[best]
                nx, ny, nz = tri_nrm[tb, 0], tri_nrm[tb, 1], tri_nrm[tb, 2]
                sd = px * nx + py * ny + pz * nz - tri_off[tb]
                jx, jy, jz = px - sd * nx, py - sd * ny, pz - sd * nz   # projection
                for k2 in range(k, c1):
                    if not merge:
                        break
                    if done[k2] or patch[cand_tri[k2]] != pk:
                        continue
                    t = cand_tri[k2]
                    for c in range(3):
                        if vertex_flat[tri_vert[t, c]] == 0 and (
                                (jx - tri_pts[t, c, 0]) ** 2 + (jy - tri_pts[t, c, 1]) ** 2
                                + (jz - tri_pts[t, c, 2]) ** 2) <= rho2:
                            merge = False
                    for e in range(3):
                        kind = edge_kind[t, e]
                        if kind == EDGE_FLAT or not merge:
                            continue
                        f = (e + 1) % 3
                        if _segment_distance2(jx, jy, jz, tri_pts[t, e, 0], tri_pts[t, e, 1],
                                              tri_pts[t, e, 2], tri_pts[t, f, 0],
                                              tri_pts[t, f, 1], tri_pts[t, f, 2]) > rho2:
                            continue
                        if kind != EDGE_CONCAVE or (sd - rho) * edge_lift[t, e] <= margin:
                            merge = False
                            continue
                        mx = edge_inward[t, e, 0]
                        my = edge_inward[t, e, 1]
                        mz = edge_inward[t, e, 2]
                        mc = (mx * tri_pts[t, e, 0] + my * tri_pts[t, e, 1]
                              + mz * tri_pts[t, e, 2])
                        if not has_line:
                            has_line = True
                            lmx, lmy, lmz, lc = mx, my, mz, mc
                        elif (abs(mx - lmx) + abs(my - lmy) + abs(mz - lmz) > 1e-7
                              or abs(mc - lc) > margin):
                            merge = False
            if merge:
                tb = cand_tri[best]
                plane[n_plane, 0] = tri_nrm[tb, 0]
                plane[n_plane, 1] = tri_nrm[tb, 1]
                plane[n_plane, 2] = tri_nrm[tb, 2]
                plane[n_plane, 3] = tri_off[tb]
                plane[n_plane, 4] = lmx
                plane[n_plane, 5] = lmy
                plane[n_plane, 6] = lmz
                plane[n_plane, 7] = lc - CLIP_TOL * radius[i] if has_line else -1.0
                n_plane += 1
            for k2 in range(k, c1):
                if done[k2] or patch[cand_tri[k2]] != pk:
                    continue
                done[k2] = True
                if not merge and cls[k2] != CLASS_DROP:
                    gen_tri[n_gen] = cand_tri[k2]
                    n_gen += 1
        plane_start[i + 1] = n_plane
        gen_start[i + 1] = n_gen
    return plane_start, plane[:n_plane].copy(), gen_start, gen_tri[:n_gen].copy()


@njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy", inline="always")
def wall_contacts_of(i, pos, vel_c, omega_c, radius, species, plane_start, plane,
                     wall_start, wall_tri, tri_pts, tri_nrm, tri_vert, edge_nbr_dir,
                     vert_start, vert_dir, slot_n, slot_hist, law, dt, scratch_f, scratch_i):
    """Wall force, torque and elastic energy of owned particle i (inlined into wall_pass).

    Candidates come from the particle's plane entries (a flat patch: one dot product for
    the distance, one for the clip line) and its general entries (any triangle: closest
    point and feature each step). A face contact (closest point inside a triangle)
    always counts. An edge or vertex contact counts only if its point q is the closest
    point of the surface around it and no contact already counted has the same closest
    point. An edge point is, unless the face across that edge leans toward p: with u the
    unit in-plane direction from the edge into the neighbour face, (p - q)·u must be <= 0.
    A vertex V is, unless p projects onto the inside of one of its edges: (p - V)·(W - V)
    <= 0 for every edge V-W. Without this, the edge of a face two rings away from the true
    contact would touch a large sphere too and count twice.
    Returns (fx, fy, fz, tx, ty, tz, energy). (At most 30 arguments: a call with more
    is compiled as f(*args), which numba cannot inline.)
    """
    # unsigned indices: no negative-index wrap-around code (see step)
    ns = np.uint64(law.shape[0] - 1)
    energy = 0.0
    px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
    ri = radius[i]
    s = np.uint64(species[i])
    vx, vy, vz = vel_c[i, 0], vel_c[i, 1], vel_c[i, 2]
    wx, wy, wz = omega_c[i, 0], omega_c[i, 1], omega_c[i, 2]
    # A contact is evaluated while its gap is below half a step's approach, which is
    # at most |v| Δt / 2 (the wall is at rest; see spring_dashpot): gap < rc - r. The
    # plane entries compare it squared, so that no square root precedes their test.
    v2 = vx * vx + vy * vy + vz * vz
    reach2 = 0.25 * dt * dt * v2
    rc = ri + 0.5 * dt * np.sqrt(v2) if wall_start[i + 1] > wall_start[i] else ri
    ncand = 0
    # scratch_f[c] = (n, overlap, q), scratch_i[c] = (is_face, accepted)
    # Plane entries: a flat patch whose only possible closest feature is its interior,
    # clipped by at most one concave edge line (classify_wall_entries).
    for q in range(np.uint64(plane_start[i]), np.uint64(plane_start[i + 1])):
        sd = px * plane[q, 0] + py * plane[q, 1] + pz * plane[q, 2] - plane[q, 3]
        ins = px * plane[q, 4] + py * plane[q, 5] + pz * plane[q, 6] - plane[q, 7]
        gap = sd - ri
        if (gap < 0.0 or gap * gap < reach2) and sd > -ri and ins >= 0.0:
            if ncand < scratch_f.shape[0]:
                scratch_f[ncand, 0] = plane[q, 0]
                scratch_f[ncand, 1] = plane[q, 1]
                scratch_f[ncand, 2] = plane[q, 2]
                scratch_f[ncand, 3] = ri - sd
                scratch_f[ncand, 4] = px - sd * plane[q, 0]
                scratch_f[ncand, 5] = py - sd * plane[q, 1]
                scratch_f[ncand, 6] = pz - sd * plane[q, 2]
                scratch_i[ncand, 0] = 1
                scratch_i[ncand, 1] = 0
                ncand += 1
    # General entries: any triangle, closest point and feature found each step.
    for q in range(np.uint64(wall_start[i]), np.uint64(wall_start[i + 1])):
        t = np.uint64(wall_tri[q])
        # The distance to a triangle is at least the distance to its plane: most
        # candidates are rejected here without the closest-point search.
        sd = ((px - tri_pts[t, 0, 0]) * tri_nrm[t, 0] + (py - tri_pts[t, 0, 1]) * tri_nrm[t, 1]
              + (pz - tri_pts[t, 0, 2]) * tri_nrm[t, 2])
        if sd >= rc or sd <= -ri:
            continue
        qx, qy, qz, feat = closest_point_triangle(
            px, py, pz, tri_pts[t, 0, 0], tri_pts[t, 0, 1], tri_pts[t, 0, 2],
            tri_pts[t, 1, 0], tri_pts[t, 1, 1], tri_pts[t, 1, 2],
            tri_pts[t, 2, 0], tri_pts[t, 2, 1], tri_pts[t, 2, 2])
        dx, dy, dz = px - qx, py - qy, pz - qz
        if feat == 0:
            # Face interior: signed distance along the inward normal, so a centre that has
            # crossed the face is still pushed back into the domain.
            nx, ny, nz, ov = tri_nrm[t, 0], tri_nrm[t, 1], tri_nrm[t, 2], ri - sd
        else:
            d2 = dx * dx + dy * dy + dz * dz
            if d2 >= rc * rc or d2 == 0.0:
                continue
            # Is q the closest point of the surface around it? (see the docstring;
            # written out here because a call passing arrays costs more than the test)
            tol = 1e-9 * np.sqrt(d2)
            local_min = True
            if feat <= 3:
                e = feat - 1
                local_min = (dx * edge_nbr_dir[t, e, 0] + dy * edge_nbr_dir[t, e, 1]
                             + dz * edge_nbr_dir[t, e, 2]) <= tol
            else:
                v = np.uint64(tri_vert[t, feat - 4])
                for qq in range(np.uint64(vert_start[v]), np.uint64(vert_start[v + 1])):
                    if (dx * vert_dir[qq, 0] + dy * vert_dir[qq, 1]
                            + dz * vert_dir[qq, 2]) > tol:
                        local_min = False
                        break
            if not local_min:
                continue
            d = np.sqrt(d2)
            nx, ny, nz, ov = dx / d, dy / d, dz / d, ri - d
        if ncand < scratch_f.shape[0]:
            scratch_f[ncand, 0] = nx
            scratch_f[ncand, 1] = ny
            scratch_f[ncand, 2] = nz
            scratch_f[ncand, 3] = ov
            scratch_f[ncand, 4] = qx
            scratch_f[ncand, 5] = qy
            scratch_f[ncand, 6] = qz
            scratch_i[ncand, 0] = 1 if feat == 0 else 0
            scratch_i[ncand, 1] = 0
            ncand += 1
    # Accept faces first, then the rest; a closest point already taken counts once.
    same = (1e-7 * ri) ** 2
    if ncand == 1:
        scratch_i[0, 1] = 1
    for sweep in range(2 if ncand > 1 else 0):
        for c in range(ncand):
            if scratch_i[c, 0] != 1 - sweep:
                continue
            keep = 1
            for o in range(ncand):
                if scratch_i[o, 1] == 1:
                    ddx = scratch_f[o, 4] - scratch_f[c, 4]
                    ddy = scratch_f[o, 5] - scratch_f[c, 5]
                    ddz = scratch_f[o, 6] - scratch_f[c, 6]
                    if ddx * ddx + ddy * ddy + ddz * ddz <= same:
                        keep = 0
                        break
            scratch_i[c, 1] = keep
    # Forces, with the tangential spring kept in per-particle slots matched by normal.
    fx = fy = fz = tx = ty = tz = 0.0
    used = 0
    for c in range(ncand):
        if scratch_i[c, 1] == 0:
            continue
        nx, ny, nz, ov = scratch_f[c, 0], scratch_f[c, 1], scratch_f[c, 2], scratch_f[c, 3]
        # The slot whose normal is closest (cos > SLOT_MATCH_COS); an empty slot (zero
        # normal, cos 0) never matches. None: the first empty slot, its spring zeroed.
        best = -1
        best_cos = SLOT_MATCH_COS
        for m in range(MAX_WALL_SLOTS):
            cs = slot_n[i, m, 0] * nx + slot_n[i, m, 1] * ny + slot_n[i, m, 2] * nz
            if cs > best_cos and not (used >> m) & 1:
                best_cos = cs
                best = m
        if best < 0:
            for m in range(MAX_WALL_SLOTS):
                if (not (used >> m) & 1 and slot_n[i, m, 0] == 0.0 and slot_n[i, m, 1] == 0.0
                        and slot_n[i, m, 2] == 0.0):
                    best = m
                    slot_hist[i, m, 0] = 0.0
                    slot_hist[i, m, 1] = 0.0
                    slot_hist[i, m, 2] = 0.0
                    break
        # contact-point velocity of the particle: v - r ω x n (the wall is at rest)
        vcx = vx - ri * (wy * nz - wz * ny)
        vcy = vy - ri * (wz * nx - wx * nz)
        vcz = vz - ri * (wx * ny - wy * nx)
        hx = hy = hz = 0.0     # beyond MAX_WALL_SLOTS contacts: no spring memory
        if best >= 0:
            used |= 1 << best
            slot_n[i, best, 0] = nx
            slot_n[i, best, 1] = ny
            slot_n[i, best, 2] = nz
            hx, hy, hz = slot_hist[i, best, 0], slot_hist[i, best, 1], slot_hist[i, best, 2]
        cfx, cfy, cfz, ftx, fty, ftz, hx, hy, hz, e = spring_dashpot(
            nx, ny, nz, ov, vcx, vcy, vcz, hx, hy, hz, law[s, ns, LAW_K_N], law[s, ns, LAW_K_T],
            law[s, ns, LAW_ETA_N], law[s, ns, LAW_ETA_T], law[s, ns, LAW_FRICTION], dt)
        if best >= 0:
            slot_hist[i, best, 0] = hx
            slot_hist[i, best, 1] = hy
            slot_hist[i, best, 2] = hz
        fx += cfx
        fy += cfy
        fz += cfz
        # torque (-r n) x F_t
        tx -= ri * (ny * ftz - nz * fty)
        ty -= ri * (nz * ftx - nx * ftz)
        tz -= ri * (nx * fty - ny * ftx)
        energy += e
    # Slots not touched this step: the contact has ended, forget its spring.
    for m in range(MAX_WALL_SLOTS):
        if not (used >> m) & 1:
            slot_n[i, m, 0] = 0.0
            slot_n[i, m, 1] = 0.0
            slot_n[i, m, 2] = 0.0
    return fx, fy, fz, tx, ty, tz, energy


@njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy")
def wall_pass(n_own, pos, vel_c, omega_c, radius, species, force, torque, plane_start, plane,
              wall_start, wall_tri, tri_pts, tri_nrm, tri_vert, edge_nbr_dir,
              vert_start, vert_dir, slot_n, slot_hist, law, dt, scratch_f, scratch_i):
    """Wall contact forces and torques of all owned particles, added to force/torque.

    One loop over the particles that have wall entries (the lists say which), so the step
    pays nothing for the bulk of a bed. Returns the elastic energy (J).
    """
    energy = 0.0
    for i in range(n_own):
        if (wall_start[i + 1] == wall_start[i]
                and plane_start[i + 1] == plane_start[i]):
            continue
        fx, fy, fz, tx, ty, tz, e = wall_contacts_of(
            i, pos, vel_c, omega_c, radius, species, plane_start, plane, wall_start, wall_tri,
            tri_pts, tri_nrm, tri_vert, edge_nbr_dir, vert_start, vert_dir, slot_n, slot_hist,
            law, dt, scratch_f, scratch_i)
        force[i, 0] += fx
        force[i, 1] += fy
        force[i, 2] += fz
        torque[i, 0] += tx
        torque[i, 1] += ty
        torque[i, 2] += tz
        energy += e
    return energy


# --------------------------------------------------------------------------- the step
@njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy")
def step(n_own, n_ghost, pos, vel, vel_c, omega, omega_c, force, torque, force_out, ext_force,
         ext_torque, radius, species, fixed, mass_s, inv_mass_s, inv_inertia_s, law, gravity, dt,
         nbr_start, nbr_j, nbr_hist, plane_start, plane, wall_start, wall_tri, tri_pts,
         tri_nrm, tri_vert, edge_nbr_dir, vert_start, vert_dir, slot_n, slot_hist, pos_ref,
         energy, scratch_f, scratch_i):
    """One leapfrog step of all owned particles: walls, then pairs fused with integration.

    Owned particle i is integrated as soon as its force is complete: every pair (j, i)
    with j < i was added while j was processed, and pairs (i, j) are added now, so no
    particle is read after it moved. Ghosts are never moved here. The wall contacts come
    first, from one pass over the particles that have wall entries (wall_pass): the same
    code inlined into this loop, per particle, ran 3-6% slower on the wall-heavy beds
    (docs/dem.md, "The wall pass").

    Discrete scheme (per particle):
        F_n = F_contact(x_n, v_c) + m g + F_ext
        v_{n+1/2} = v_{n-1/2} + Δt F_n / m,   x_{n+1} = x_n + Δt v_{n+1/2}
        v_c <- v_{n+1/2} + Δt/2 F_n / m       (contact velocity of the next step)
    and the same for ω with the torque and I.
    A grain with ``fixed[i]`` != 0 is summed like any other (its pairs act on its
    partners, ``force_out`` holds its force) but not integrated: it keeps its position,
    and its velocities and spins are set to zero.

    ``energy`` (4,) receives, at level n: translational and rotational kinetic energy
    (m v_{n-1/2}·v_{n+1/2} / 2), gravitational potential -m g·x, elastic energy.
    Returns the largest squared displacement since the last list build (m²).
    """
    ke_t = 0.0
    ke_r = 0.0
    pe_g = 0.0
    pe_e = wall_pass(n_own, pos, vel_c, omega_c, radius, species, force, torque, plane_start,
                     plane, wall_start, wall_tri, tri_pts, tri_nrm, tri_vert, edge_nbr_dir,
                     vert_start, vert_dir, slot_n, slot_hist, law, dt, scratch_f, scratch_i)
    disp2 = 0.0
    half_dt = 0.5 * dt
    quarter_dt2 = 0.25 * dt * dt
    # the fastest contact velocity here, owned or ghost: no pair closes faster than 2 vmax
    vmax2 = 0.0
    for r in range(n_own + n_ghost):
        vmax2 = max(vmax2, vel_c[r, 0] ** 2 + vel_c[r, 1] ** 2 + vel_c[r, 2] ** 2)
    h_any = dt * np.sqrt(vmax2)
    # Unsigned indices in the pair loop: numba adds no negative-index wrap-around for them
    # (a sign test and an add per array access: a sixth of the loop's instructions).
    n_own_u = np.uint64(n_own)
    gx, gy, gz = gravity[0], gravity[1], gravity[2]   # read once: stores could alias it
    for i in range(n_own):
        px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
        ri = radius[i]
        si = np.uint64(species[i])
        vix, viy, viz = vel_c[i, 0], vel_c[i, 1], vel_c[i, 2]
        wix, wiy, wiz = omega_c[i, 0], omega_c[i, 1], omega_c[i, 2]
        fx = fy = fz = tx = ty = tz = 0.0
        for k in range(np.uint64(nbr_start[i]), np.uint64(nbr_start[i + 1])):
            j = np.uint64(nbr_j[k])
            dx = px - pos[j, 0]
            dy = py - pos[j, 1]
            dz = pz - pos[j, 2]
            rj = radius[j]
            rsum = ri + rj
            d2 = dx * dx + dy * dy + dz * dz
            if d2 >= rsum * rsum:
                # Apart at t_n: still a contact if the gap closes within half a step
                # (spring_dashpot), i.e. d < rsum + h with h = |v_i - v_j| Δt/2 bounding
                # the normal approach. First against the bound h <= vmax Δt of any pair,
                # then for this pair, squared, without a square root.
                reach = rsum + h_any
                far = d2 >= reach * reach
                if not far:
                    gvx = vix - vel_c[j, 0]
                    gvy = viy - vel_c[j, 1]
                    gvz = viz - vel_c[j, 2]
                    h2 = quarter_dt2 * (gvx * gvx + gvy * gvy + gvz * gvz)
                    g2 = d2 - rsum * rsum - h2      # d < rsum + h  <=>  g2 < 2 rsum h
                    far = g2 >= 0.0 and g2 * g2 >= 4.0 * rsum * rsum * h2
                if far:
                    if nbr_hist[k, 0] != 0.0 or nbr_hist[k, 1] != 0.0 or nbr_hist[k, 2] != 0.0:
                        nbr_hist[k, 0] = 0.0
                        nbr_hist[k, 1] = 0.0
                        nbr_hist[k, 2] = 0.0
                    continue
            d = np.sqrt(d2)
            inv_d = 1.0 / d
            nx, ny, nz = dx * inv_d, dy * inv_d, dz * inv_d
            sj = np.uint64(species[j])
            # contact-point velocity of i relative to j: v_i - v_j - (r_i ω_i + r_j ω_j) x n
            sx = ri * wix + rj * omega_c[j, 0]
            sy = ri * wiy + rj * omega_c[j, 1]
            sz = ri * wiz + rj * omega_c[j, 2]
            vcx = vix - vel_c[j, 0] - (sy * nz - sz * ny)
            vcy = viy - vel_c[j, 1] - (sz * nx - sx * nz)
            vcz = viz - vel_c[j, 2] - (sx * ny - sy * nx)
            cfx, cfy, cfz, ftx, fty, ftz, hx, hy, hz, e = spring_dashpot(
                nx, ny, nz, rsum - d, vcx, vcy, vcz, nbr_hist[k, 0], nbr_hist[k, 1],
                nbr_hist[k, 2], law[si, sj, LAW_K_N], law[si, sj, LAW_K_T],
                law[si, sj, LAW_ETA_N], law[si, sj, LAW_ETA_T], law[si, sj, LAW_FRICTION], dt)
            nbr_hist[k, 0] = hx
            nbr_hist[k, 1] = hy
            nbr_hist[k, 2] = hz
            # torque on i: (-r_i n) x F_t; on j: (r_j n) x (-F_t) = -r_j n x F_t
            cx = ny * ftz - nz * fty
            cy = nz * ftx - nx * ftz
            cz = nx * fty - ny * ftx
            fx += cfx
            fy += cfy
            fz += cfz
            tx -= ri * cx
            ty -= ri * cy
            tz -= ri * cz
            if j < n_own_u:
                force[j, 0] -= cfx
                force[j, 1] -= cfy
                force[j, 2] -= cfz
                torque[j, 0] -= rj * cx
                torque[j, 1] -= rj * cy
                torque[j, 2] -= rj * cz
                pe_e += e
            else:
                pe_e += 0.5 * e   # the ghost's owner counts the other half
        m = mass_s[si]
        inv_m = inv_mass_s[si]
        inv_i = inv_inertia_s[si]
        fx += force[i, 0] + m * gx + ext_force[i, 0]
        fy += force[i, 1] + m * gy + ext_force[i, 1]
        fz += force[i, 2] + m * gz + ext_force[i, 2]
        tx += torque[i, 0] + ext_torque[i, 0]
        ty += torque[i, 1] + ext_torque[i, 1]
        tz += torque[i, 2] + ext_torque[i, 2]
        force[i, 0] = 0.0
        force[i, 1] = 0.0
        force[i, 2] = 0.0
        torque[i, 0] = 0.0
        torque[i, 1] = 0.0
        torque[i, 2] = 0.0
        force_out[i, 0] = fx
        force_out[i, 1] = fy
        force_out[i, 2] = fz
        ax, ay, az = fx * inv_m, fy * inv_m, fz * inv_m
        bx, by, bz = tx * inv_i, ty * inv_i, tz * inv_i
        pe_g -= m * (gx * px + gy * py + gz * pz)
        if fixed[i] != 0:
            # a fixed base grain: at rest where it is, whatever its load; zeroed here too
            # so that a grain fixed in motion does not act through its dashpots as moving
            for a in range(3):
                vel[i, a] = 0.0
                vel_c[i, a] = 0.0
                omega[i, a] = 0.0
                omega_c[i, a] = 0.0
            continue
        # Kinetic energy at level n as m v_{n-1/2}·v_{n+1/2} / 2: for linear contact forces
        # this makes the total the exactly conserved invariant of leapfrog, so the energy
        # check measures drift, not the O(Δt²) wobble of v_n within a contact.
        ux, uy, uz = vel[i, 0], vel[i, 1], vel[i, 2]
        vel[i, 0] += dt * ax
        vel[i, 1] += dt * ay
        vel[i, 2] += dt * az
        ke_t += 0.5 * m * (ux * vel[i, 0] + uy * vel[i, 1] + uz * vel[i, 2])
        ux, uy, uz = omega[i, 0], omega[i, 1], omega[i, 2]
        omega[i, 0] += dt * bx
        omega[i, 1] += dt * by
        omega[i, 2] += dt * bz
        ke_r += 0.5 * (ux * omega[i, 0] + uy * omega[i, 1] + uz * omega[i, 2]) / inv_i
        vel_c[i, 0] = vel[i, 0] + half_dt * ax
        vel_c[i, 1] = vel[i, 1] + half_dt * ay
        vel_c[i, 2] = vel[i, 2] + half_dt * az
        omega_c[i, 0] = omega[i, 0] + half_dt * bx
        omega_c[i, 1] = omega[i, 1] + half_dt * by
        omega_c[i, 2] = omega[i, 2] + half_dt * bz
        px += dt * vel[i, 0]
        py += dt * vel[i, 1]
        pz += dt * vel[i, 2]
        pos[i, 0] = px
        pos[i, 1] = py
        pos[i, 2] = pz
        ddx = px - pos_ref[i, 0]
        ddy = py - pos_ref[i, 1]
        ddz = pz - pos_ref[i, 2]
        disp2 = max(disp2, ddx * ddx + ddy * ddy + ddz * ddz)
    energy[0] = ke_t
    energy[1] = ke_r
    energy[2] = pe_g
    energy[3] = pe_e
    return disp2


# --------------------------------------------------------------------------- ghosts
@njit(cache=CACHE)
def pack_ghost_state(send_l, shift_l, send_r, shift_r, pos, vel_c, omega_c, buf_l, buf_r):
    """Rows (x + shift, y, z, v_c, ω_c) of the particles sent left and right; bufs (n, 9).

    One call for both directions: a compiled call costs about 2 µs of dispatch, a
    sizeable part of a two-rank step of the small benchmark bed.
    """
    for side in range(2):
        src = send_l if side == 0 else send_r
        shift = shift_l if side == 0 else shift_r
        buf = buf_l if side == 0 else buf_r
        for k in range(src.shape[0]):
            i = src[k]
            buf[k, 0] = pos[i, 0] + shift[k]
            buf[k, 1] = pos[i, 1]
            buf[k, 2] = pos[i, 2]
            for a in range(3):
                buf[k, 3 + a] = vel_c[i, a]
                buf[k, 6 + a] = omega_c[i, a]


@njit(cache=CACHE)
def unpack_ghost_state(n_own, recv_l, recv_r, pos, vel_c, omega_c):
    """Ghost rows [from left | from right] after the owned rows, from the received rows."""
    for side in range(2):
        buf = recv_l if side == 0 else recv_r
        first = n_own if side == 0 else n_own + recv_l.shape[0]
        for k in range(buf.shape[0]):
            g = first + k
            for a in range(3):
                pos[g, a] = buf[k, a]
                vel_c[g, a] = buf[k, 3 + a]
                omega_c[g, a] = buf[k, 6 + a]


@njit(cache=CACHE)
def copy_local_ghosts(n_own, src, shift_x, pos, vel_c, omega_c):
    """Ghosts that are periodic images of this rank's own particles (one rank on the axis)."""
    for k in range(src.shape[0]):
        i = src[k]
        g = n_own + k
        pos[g, 0] = pos[i, 0] + shift_x[k]
        pos[g, 1] = pos[i, 1]
        pos[g, 2] = pos[i, 2]
        for a in range(3):
            vel_c[g, a] = vel_c[i, a]
            omega_c[g, a] = omega_c[i, a]


# --------------------------------------------------------------------------- diagnostics
@njit(cache=CACHE)
def count_points_in_spheres(xs, ys, zs, pos, radius, cell_start, cell_items, origin, inv_h,
                            dims):
    """How many lattice points (xs x ys x zs) lie inside at least one sphere."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    inside = 0
    for x in xs:
        for y in ys:
            for z in zs:
                c = cell_index(x, y, z, origin, inv_h, dims)
                cx = c % nx
                cy = (c // nx) % ny
                cz = c // (nx * ny)
                hit = False
                for dz in range(-1, 2):
                    for dy in range(-1, 2):
                        for dx in range(-1, 2):
                            jx, jy, jz = cx + dx, cy + dy, cz + dz
                            if jx < 0 or jy < 0 or jz < 0 or jx >= nx or jy >= ny or jz >= nz:
                                continue
                            cc = jx + nx * (jy + ny * jz)
                            for q in range(cell_start[cc], cell_start[cc + 1]):
                                j = cell_items[q]
                                if ((x - pos[j, 0]) ** 2 + (y - pos[j, 1]) ** 2
                                        + (z - pos[j, 2]) ** 2) < radius[j] ** 2:
                                    hit = True
                                    break
                            if hit:
                                break
                        if hit:
                            break
                    if hit:
                        break
                if hit:
                    inside += 1
    return inside


# --------------------------------------------------------------------------- serial loop
# Not cached, alone of the kernels: numba's cached copy of a function that calls another
# compiled function (here step) can round differently from the code the compiling process
# runs (with fastmath), so a one-rank run would depend on whether its process compiled the
# kernels or loaded them (docs/dem.md, "Round-off and numba's cache"). Compiled afresh in
# every process it is always the same; it costs about half a second per process.
@njit(cache=False)
def run_serial(n_steps, half_skin2, ghost_src, ghost_shift,
               n_own, n_ghost, pos, vel, vel_c, omega, omega_c, force, torque, force_out,
               ext_force, ext_torque, radius, species, fixed, mass_s, inv_mass_s,
               inv_inertia_s, law, gravity, dt,
               nbr_start, nbr_j, nbr_hist, plane_start, plane, wall_start, wall_tri, tri_pts,
               tri_nrm, tri_vert, edge_nbr_dir, vert_start, vert_dir, slot_n, slot_hist,
               pos_ref, energy, scratch_f, scratch_i):
    """Up to n_steps steps on one rank without leaving compiled code.

    Ghosts are periodic images of own particles, refreshed in place before each step.
    Stops early, after the step that moved some particle more than half the skin, and
    returns the number of steps done (the caller then rebuilds the lists).
    """
    for s in range(n_steps):
        copy_local_ghosts(n_own, ghost_src, ghost_shift, pos, vel_c, omega_c)
        disp2 = step(n_own, n_ghost, pos, vel, vel_c, omega, omega_c, force, torque, force_out,
                     ext_force, ext_torque, radius, species, fixed, mass_s, inv_mass_s,
                     inv_inertia_s, law, gravity, dt, nbr_start, nbr_j, nbr_hist,
                     plane_start, plane, wall_start, wall_tri, tri_pts, tri_nrm, tri_vert,
                     edge_nbr_dir, vert_start, vert_dir, slot_n, slot_hist, pos_ref, energy,
                     scratch_f, scratch_i)
        if disp2 > half_skin2:
            return s + 1
    return n_steps


# --------------------------------------------------------------------------- two-rank loop
@functools.cache
def two_rank_loop(swap, clock, status_ints):
    """The step loop of two ranks with their ghost swap compiled in (not cached, as
    :func:`run_serial`; ``swap``, ``clock`` and ``status_ints`` from
    :func:`solver.parallel.compiled.ghost_swap`).

    Returns ``run(n_steps, half_skin2, disp2, t, other, send_l, shift_l, send_r, shift_r,
    send, recv, buf_l, buf_r, recv_l, recv_r, timers, *step arguments)``, which does what
    ``DemSystem.run``'s Python loop does per step — pack the ghost rows and this rank's
    largest squared displacement ``disp2`` into ``send``, swap with rank ``other``, unpack,
    then :func:`step`, then the clock ``t`` (s) on by ``dt`` — until a rebuild is due. It
    returns ``(steps, disp2, t, due)``: the steps done, the last step's displacement, the
    clock (advanced step by step as the Python loop does, so that it rounds alike: the
    coupling reads the drive's phase from it) and whether the vote (the larger of the two
    ranks' ``disp2`` above ``half_skin2``) stopped it; the ghosts are then fresh and the
    step not yet taken, as in the Python loop before its rebuild. ``timers`` (2,) gains the
    seconds spent swapping (with the wait for the other rank) and stepping.
    """

    @njit(cache=False)
    def run(n_steps, half_skin2, disp2, t, other, send_l, shift_l, send_r, shift_r, send, recv,
            buf_l, buf_r, recv_l, recv_r, timers, *step_args):
        # step's arguments as DemSystem._kernel_args orders them
        n_own, pos, vel_c, omega_c, dt = (step_args[0], step_args[2], step_args[4],
                                          step_args[6], step_args[20])
        status = np.empty(status_ints, dtype=np.int32)   # once, not per step
        for s in range(n_steps):
            t0 = clock()
            pack_ghost_state(send_l, shift_l, send_r, shift_r, pos, vel_c, omega_c, buf_l,
                             buf_r)
            send[send.shape[0] - 1] = disp2
            swap(send, recv, other, status)
            worst = max(disp2, recv[recv.shape[0] - 1])
            unpack_ghost_state(n_own, recv_l, recv_r, pos, vel_c, omega_c)
            t1 = clock()
            timers[0] += t1 - t0
            if worst > half_skin2:
                return s, disp2, t, True
            disp2 = step(*step_args)
            t += dt
            timers[1] += clock() - t1
        return n_steps, disp2, t, False

    return run
