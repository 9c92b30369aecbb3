"""The affine maps of the cell a ``Simulation`` can make: strains, gradients, the springs' slip."""

from __future__ import annotations

import math

import numpy as np

from .conventions import box_from_strain, cell_from_strain, gamma_xy_of, strain_from_box
from .engine import _config as cfg
from .engine.forces import _affine_slip


class CellMaps:
    """Deformation of a ``Simulation``'s cell and positions (a mixin: it uses the state, the
    list and the springs of the simulation)."""

    @property
    def strain(self) -> tuple[float, float]:
        """(eps_v, gamma) of the cell relative to the reference cell (conventions.py)."""
        return strain_from_box(self.state.box, self.state.box_ref)

    @property
    def gamma_xy(self) -> float:
        """The engineering shear strain of the cell (conventions.py)."""
        s = self.state
        return gamma_xy_of(s.box, s.tilt, s.box_ref, s.tilt_ref)

    def set_strain(self, eps_v: float, gamma: float, gamma_xy: float | None = None):
        """Affine map of the cell and positions to the strain (eps_v, gamma, gamma_xy)
        (conventions.py; ``gamma_xy`` None keeps the cell's); springs take the affine slip."""
        s = self.state
        if s.tilted or gamma_xy:
            box, tilt = cell_from_strain(s.box_ref, s.tilt_ref, eps_v, gamma,
                                         self.gamma_xy if gamma_xy is None else gamma_xy)
            self.set_cell(box, tilt)
            return
        new_box = box_from_strain(s.box_ref, eps_v, gamma)
        lam = new_box / s.box
        self._ensure_list()
        if self.law.frictional:
            _affine_slip(s.positions, s.radii, self._cell_array(), self.nlist.row_start,
                         self.nlist.nbr, self.nlist.shift, self.spring, lam[0] - 1.0,
                         lam[1] - 1.0, 0.0, 0.0)
        s.positions *= lam
        s.box[:] = new_box
        self.flags[cfg.FLAG_FORCES_CURRENT] = 0
        self._ensure_list()

    def set_cell(self, box, tilt: float):
        """Affine map of the positions to the cell ``(box, tilt)`` (by ``M = H_new H^-1``);
        springs take the affine slip; the cell is set to exactly the numbers given."""
        s = self.state
        lx, ly, xy = float(s.box[0]), float(s.box[1]), float(s.tilt)
        mxx, myy = float(box[0]) / lx, float(box[1]) / ly
        mxy = (float(tilt) - mxx * xy) / ly
        self._map(mxx - 1.0, myy - 1.0, mxy)
        s.box[0], s.box[1], s.tilt = float(box[0]), float(box[1]), float(tilt)
        self._ensure_list()

    def apply_gradient(self, G):
        """Affine map ``I + G`` of the cell and positions for a displacement gradient ``G``
        (``[[gxx, gxy], [gyx, gyy]]``, ``gyx = 0``: conventions.py); springs take the slip."""
        G = np.asarray(G, dtype=float)
        if G.shape != (2, 2) or G[1, 0] != 0.0:
            raise ValueError(f"apply_gradient: G must be [[gxx, gxy], [0, gyy]], got {G.tolist()}")
        s = self.state
        lx, ly, xy = float(s.box[0]), float(s.box[1]), float(s.tilt)
        self._map(G[0, 0], G[1, 1], G[0, 1])
        s.box[0], s.box[1] = lx + G[0, 0] * lx, ly + G[1, 1] * ly
        s.tilt = xy + (G[0, 0] * xy + G[0, 1] * ly)
        self._ensure_list()

    def slip(self, G):
        """The springs of the touching pairs take the tangential slip ``t . (G l)`` of a
        displacement gradient ``G`` (any 2x2), with the positions and the cell left as they
        are: e.g. of a rigid rotation, which the disks do not follow in an affine map."""
        G = np.asarray(G, dtype=float)
        self._ensure_list()
        if self.law.frictional:
            s = self.state
            _affine_slip(s.positions, s.radii, self._cell_array(), self.nlist.row_start,
                         self.nlist.nbr, self.nlist.shift, self.spring, G[0, 0], G[1, 1],
                         G[0, 1], G[1, 0])
            self.flags[cfg.FLAG_FORCES_CURRENT] = 0

    def _map(self, gxx: float, gyy: float, gxy: float):
        """Positions by ``I + G`` and the springs' affine slip (the cell is the caller's)."""
        s = self.state
        self._ensure_list()
        if self.law.frictional:
            _affine_slip(s.positions, s.radii, self._cell_array(), self.nlist.row_start,
                         self.nlist.nbr, self.nlist.shift, self.spring, gxx, gyy, gxy, 0.0)
        x, y = s.positions[:, 0].copy(), s.positions[:, 1].copy()
        s.positions[:, 0] = x + (gxx * x + gxy * y)
        s.positions[:, 1] = y + gyy * y
        self.flags[cfg.FLAG_FORCES_CURRENT] = 0

    def deform(self, d_eps_v: float, d_gamma: float):
        """A biaxial step ``(d eps_v, d gamma)`` along the lab axes x, y: the map
        ``diag(exp((d eps_v + d gamma)/2), exp((d eps_v - d gamma)/2))`` of the current cell
        (for a rectangular one, ``set_strain`` to the strain plus the step)."""
        eps_v, gamma = self.strain
        if not self.state.tilted:
            self.set_strain(eps_v + d_eps_v, gamma + d_gamma)
            return
        self.apply_gradient([[math.exp(0.5 * (d_eps_v + d_gamma)) - 1.0, 0.0],
                             [0.0, math.exp(0.5 * (d_eps_v - d_gamma)) - 1.0]])
