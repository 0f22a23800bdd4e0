"""Ghosts and migration of the slab decomposition along x (a mixin of DemSystem).

At a rebuild, particles wrap across the periodic seam and move to the slab that owns them
(with every field, springs included); the particles within the contact range of a slab
face are sent to the neighbour as ghosts (shifted by ±L across the seam). Between rebuilds
only the ghosts' position and contact-point velocities travel, one message per step.
"""

from __future__ import annotations

import numpy as np

from solver.dem import kernels as K
from solver.dem.particles import (
    FIELDS,
    FLOAT_FIELDS,
    GHOST_FLOAT,
    GHOST_INT,
    INT_FIELDS,
    pack_rows,
    unpack_rows,
)


class GhostsAndMigration:
    """The decomposition side of :class:`~solver.dem.system.DemSystem`.

    Uses the system's ``p`` (ParticleStore), ``topo`` (SlabTopology), ``box``,
    ``ghost_cut``, ``skin`` and ``crossings``; keeps the ghost send lists and buffers.
    """

    def _wrap_and_migrate(self) -> None:
        p, topo = self.p, self.topo
        n = p.n_own
        wrapped = np.zeros(n, dtype=bool)
        if self.box.periodic:
            x = p.pos[:n, 0]
            inside = self.box.x0 + np.mod(x - self.box.x0, self.box.length)
            wrapped = np.abs(inside - x) > 0.5 * self.box.length
            x[:] = inside
            self.crossings["seam"] += int(np.count_nonzero(wrapped))
        if not topo.parallel:
            return
        dest = topo.slab_of(p.pos[:n, 0])
        stay = dest == topo.rank
        self.crossings["slab_face"] += int(np.count_nonzero(~stay & ~wrapped))
        if np.all(stay):
            out_l = out_r = np.zeros(0, dtype=np.int64)
        else:
            go_left = (~stay) & (dest == (topo.left if topo.left is not None else -1))
            go_right = (~stay) & ~go_left
            out_l, out_r = np.nonzero(go_left)[0], np.nonzero(go_right)[0]
        rows = {tag: pack_rows(p.take_owned(idx), FLOAT_FIELDS, INT_FIELDS)
                for tag, idx in (("l", out_l), ("r", out_r))}
        fl, fr = topo.exchange(rows["l"], rows["r"])
        if len(out_l) + len(out_r) + len(fl) + len(fr) == 0:
            return   # nobody left or came: the rows stay as they are
        parts = [p.take_owned(np.nonzero(stay)[0])]
        for frows in (fl, fr):
            d: dict[str, np.ndarray] = {}
            unpack_rows(frows, FLOAT_FIELDS, INT_FIELDS, d)
            parts.append(d)
        p.set_owned({k: np.concatenate([d[k] for d in parts]) for k in FIELDS})

    def _select_ghosts(self) -> None:
        p, topo = self.p, self.topo
        n = p.n_own
        x = p.pos[:n, 0]
        if topo.left is not None:
            send_l = np.nonzero(x < topo.xlo + self.ghost_cut)[0]
        else:
            send_l = np.zeros(0, dtype=np.int64)
        if topo.right is not None:
            send_r = np.nonzero(x >= topo.xhi - self.ghost_cut)[0]
        else:
            send_r = np.zeros(0, dtype=np.int64)
        self.send_l, self.send_r = send_l, send_r
        self.shift_l = np.full(len(send_l), topo.shift_left)
        self.shift_r = np.full(len(send_r), topo.shift_right)
        rows = {}
        for tag, idx, shift in (("l", send_l, topo.shift_left), ("r", send_r, topo.shift_right)):
            d = {k: p.arrays[k][idx] for k in GHOST_FLOAT + GHOST_INT}
            d["pos"] = d["pos"].copy()
            d["pos"][:, 0] += shift
            rows[tag] = pack_rows(d, GHOST_FLOAT, GHOST_INT)
        fl, fr = topo.exchange(rows["l"], rows["r"])
        self.n_from_left, self.n_from_right = len(fl), len(fr)
        ng = len(fl) + len(fr)
        p.reserve(n + ng)
        d: dict[str, np.ndarray] = {}
        unpack_rows(np.concatenate([fl, fr]), GHOST_FLOAT, GHOST_INT, d)
        for k in GHOST_FLOAT + GHOST_INT:
            p.arrays[k][n:n + ng] = d[k]
        p.n_ghost = ng
        # Ghost rows [from left | from right]; on one rank these are images of own rows.
        self.local_src = np.concatenate([send_r, send_l]).astype(np.int64)
        self.local_shift = np.concatenate([self.shift_r, self.shift_l])
        # One send buffer [to left | to right | vote] and one receive buffer
        # [from right | from left | vote]: with two ranks they travel as one message.
        nl, nr, fl_n, fr_n = len(send_l), len(send_r), self.n_from_left, self.n_from_right
        self._send = np.zeros(9 * (nl + nr) + 1)
        self._recv = np.zeros(9 * (fr_n + fl_n) + 1)
        self._buf_l = self._send[: 9 * nl].reshape(nl, 9)
        self._buf_r = self._send[9 * nl: 9 * (nl + nr)].reshape(nr, 9)
        self._recv_r = self._recv[: 9 * fr_n].reshape(fr_n, 9)
        self._recv_l = self._recv[9 * fr_n: 9 * (fr_n + fl_n)].reshape(fl_n, 9)

    def _update_ghosts(self, disp2: float) -> bool:
        """Refresh the ghosts and vote on a rebuild; True if some rank needs one.

        ``disp2`` is this rank's largest squared displacement since the last list build.
        With two ranks the vote rides in the ghost message (each rank then knows both
        values); with more, it is a reduction.
        """
        p, topo = self.p, self.topo
        K.pack_ghost_state(self.send_l, self.shift_l, self.send_r, self.shift_r, p.pos,
                           p.vel_c, p.omega_c, self._buf_l, self._buf_r)
        if topo.size == 2:
            self._send[-1] = disp2
            topo.sendrecv_whole(self._send, self._recv)
            worst = max(disp2, self._recv[-1])
        else:
            topo.sendrecv_fixed(self._buf_l, self._buf_r, self._recv_l, self._recv_r)
            worst = topo.max(disp2)
        K.unpack_ghost_state(p.n_own, self._recv_l, self._recv_r, p.pos, p.vel_c, p.omega_c)
        return worst > (0.5 * self.skin) ** 2
