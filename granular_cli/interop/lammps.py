"""LAMMPS files: data files in and out, per-disk trajectories (``dump custom``) and contact
networks (``dump local``) out. docs/files.md describes every column.

Data files (``read_data`` / ``write_data``, ``atom_style sphere``, ``dimension 2``)::

    <title line>

    N atoms
    1 atom types

    0 Lx xlo xhi
    0 Ly ylo yhi
    -0.5 0.5 zlo zhi
    xy 0 0 xy xz yz                              (a tilted cell only)

    Atoms # sphere

    id type diameter density x y z ix iy iz      (N rows, in any order; ix iy iz optional)

    Velocities

    id vx vy vz wx wy wz                         (optional; N rows, in any order)

* Positions in the file are wrapped into the box, with image flags: the unwrapped position is
  ``x + ix Lx`` (likewise y). granmod keeps unwrapped positions, so that displacements are
  continuous; export wraps them, import unwraps them.
* A tilted cell ``[[Lx, xy], [0, Ly]]`` (conventions.py) is LAMMPS's triclinic box with the
  tilt factor ``xy`` (``xz = yz = 0``) and the unwrapped position ``(x + ix Lx + iy xy, y + iy
  Ly)``. Export writes the reduced tilt ``xy - k Lx`` with ``|xy - k Lx| <= Lx/2`` (the same
  lattice of images, the form LAMMPS keeps after a box flip) and wraps into that cell; import
  reads any tilt and takes it as the cell and the reference cell (strain zero).
* ``density`` is LAMMPS's 3D-equivalent density ``m / (4/3 pi r^3)``: a disk of area density
  ``rho`` (mass ``rho pi r^2``, granmod's ``[system] density``) has ``density = 3 rho / (4 r)``.
  LAMMPS reads it back as the mass ``rho pi r^2``, as does ``set density/disc rho``; granmod's
  import takes the masses from this column unless given an area density. The moment of inertia
  is the disk's ``m r^2 / 2`` (LAMMPS: ``fix nve/sphere disc``).
* The angular velocity of a disk is ``wz``; ``z``, ``vz``, ``wx`` and ``wy`` are 0 in 2D.
* A data file does not store the tangential contact history: LAMMPS (and granmod's import)
  start every spring at zero, so a frictional packing keeps only its normal forces
  (``lost_springs_note`` says what that does to the stress).

Dump files, one frame per state (``ITEM: TIMESTEP`` is the path step of the state)::

    ITEM: TIMESTEP, NUMBER OF ATOMS, BOX BOUNDS pp pp pp, ATOMS <DUMP_COLUMNS>     (dump custom)
    ITEM: TIMESTEP, NUMBER OF BONDS, BOX BOUNDS pp pp pp, BONDS <CONTACT_COLUMNS>  (dump local)

A tilted cell has ``ITEM: BOX BOUNDS xy xz yz pp pp pp`` with LAMMPS's bounding box
``xlo_bound xhi_bound xy`` (``min(0, xy)``, ``Lx + max(0, xy)``), ``0 Ly 0``, ``-0.5 0.5 0``, in
the reduced tilt as the data file.

The per-disk file is LAMMPS's ``dump custom`` layout (``read_dump`` reads x y z ix iy iz vx vy vz
fx fy fz from it); the contacts file is LAMMPS's ``dump local`` layout with ``dump_modify label
BONDS``, one row per touching pair, which OVITO's Load trajectory modifier reads as bonds.
Forces, torques and per-disk stresses are those of the contact springs (``network``).

Floats are written with ``%.17g``, so every value reads back as the same double (wrapping and
unwrapping positions rounds them to ~1 ulp of the box length, unless their image flag is 0).
Bad files raise InputError with one line naming the file, the line and the problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..conventions import reduced_tilt
from ..files import is_number, write_text
from ..state import ContactLaw, State
from ._common import FLOAT, TextInput, check_finite_state, rows as text_rows, wrap


def wrap_cell(state: State) -> tuple[np.ndarray, np.ndarray, float, int]:
    """``(wrapped [n, 2], image [n, 2], xy, k)``: positions wrapped into the cell with the reduced
    tilt ``xy = tilt - k Lx`` (``|xy| <= Lx/2``) and image flags with ``positions ~= wrapped + ix
    (Lx, 0) + iy (xy, Ly)``. A rectangular box is ``_common.wrap``'s (k = 0)."""
    if state.tilt == 0.0:
        wrapped, image = wrap(state.positions, state.box)
        return wrapped, image, 0.0, 0
    lx, ly = float(state.box[0]), float(state.box[1])
    xy, k = reduced_tilt(state.box, state.tilt)
    x, y = state.positions[:, 0], state.positions[:, 1]
    iy = np.floor(y / ly)
    yw = y - iy * ly
    ix = np.floor((x - iy * xy - xy * yw / ly) / lx)
    wrapped = np.stack([x - ix * lx - iy * xy, yw], axis=1)
    return wrapped, np.stack([ix, iy], axis=1).astype(np.int64), xy, k

ATOM_STYLE = "sphere"
ATOMS_COLUMNS = "id type diameter density x y z [ix iy iz]"
VELOCITIES_COLUMNS = "id vx vy vz wx wy wz"
# Per-type sections that carry nothing granmod uses (masses come from the density column).
IGNORED_SECTIONS = ("Masses", "Pair Coeffs", "PairIJ Coeffs")
# The other section keywords of LAMMPS data files: granmod cannot represent them.
UNSUPPORTED_SECTIONS = (
    "Ellipsoids", "Lines", "Triangles", "Bodies", "Bonds", "Angles", "Dihedrals", "Impropers",
    "Bond Coeffs", "Angle Coeffs", "Dihedral Coeffs", "Improper Coeffs", "BondBond Coeffs",
    "BondAngle Coeffs", "MiddleBondTorsion Coeffs", "EndBondTorsion Coeffs",
    "AngleTorsion Coeffs", "AngleAngleTorsion Coeffs", "BondBond13 Coeffs", "AngleAngle Coeffs",
)
SECTIONS = ("Atoms", "Velocities") + IGNORED_SECTIONS + UNSUPPORTED_SECTIONS


# -- LAMMPS data files: writing -----------------------------------------------------------------

def lammps_density(state: State) -> np.ndarray:
    """LAMMPS's density column ``m / (4/3 pi r^3)`` (``3 rho / (4 r)`` for area density rho)."""
    return state.masses / (4.0 / 3.0 * math.pi * state.radii**3)


def lammps_data_text(state: State, title: str = "") -> str:
    """The state as a LAMMPS data file (atom_style sphere, 2D), ids 1..N in state order."""
    state = state.in_user_order()  # ids are the user's, whatever the engine's slots
    check_finite_state(state)
    n = state.n
    lx, ly = (float(v) for v in state.box)
    wrapped, image, xy, _ = wrap_cell(state)
    ids = np.arange(1, n + 1)
    zero = np.zeros(n)
    title = title or f"granmod {__version__}"
    tilt = f"{FLOAT % xy} 0 0 xy xz yz\n" if state.tilt != 0.0 else ""
    head = (f"LAMMPS data file: {title} (atom_style sphere, 2D; density = m / (4/3 pi r^3))\n\n"
            f"{n} atoms\n1 atom types\n\n"
            f"0 {FLOAT % lx} xlo xhi\n0 {FLOAT % ly} ylo yhi\n-0.5 0.5 zlo zhi\n{tilt}\n"
            f"Atoms # {ATOM_STYLE}\n\n")
    atoms = text_rows([ids, np.ones(n, np.int64), 2.0 * state.radii, lammps_density(state),
                   wrapped[:, 0], wrapped[:, 1], zero, image[:, 0], image[:, 1],
                   np.zeros(n, np.int64)],
                  ["%d", "%d"] + [FLOAT] * 5 + ["%d"] * 3)
    velocities = text_rows([ids, state.velocities[:, 0], state.velocities[:, 1], zero, zero, zero,
                        state.angular_velocities], ["%d"] + [FLOAT] * 6)
    return head + atoms + "\nVelocities\n\n" + velocities


def write_lammps_data(path, state: State, title: str = "") -> Path:
    """Write the state as a LAMMPS data file (see the module docstring); returns the path."""
    return write_text(Path(path), lammps_data_text(state, title))


# -- LAMMPS data files: reading -----------------------------------------------------------------

@dataclass
class LammpsData:
    """A parsed data file: the state (in id order), the LAMMPS ids and types, the title."""

    state: State
    ids: np.ndarray
    types: np.ndarray
    title: str
    has_velocities: bool
    notes: list[str] = field(default_factory=list)


def _section_name(content: str) -> str | None:
    for name in SECTIONS:
        if content == name or content.startswith(name + " ") or content.startswith(name + "\t"):
            return name
    return None


def _split_sections(p: TextInput):
    """(header lines, {section: (line number of the keyword, hint, [(line number, words)])})."""
    header, sections, current = [], {}, None
    for number, raw in enumerate(p.lines[1:], start=2):  # line 1 is the title
        content, _, comment = raw.partition("#")
        content = content.strip()
        if not content:
            continue
        name = _section_name(content)
        if name is not None:
            if name in sections:
                p.fail(f"a second {name} section", number)
            sections[name] = (number, comment.strip(), [])
            current = name
        elif current is None:
            header.append((number, content.split()))
        else:
            sections[current][2].append((number, content.split()))
    return header, sections


def _header(p: TextInput, header):
    """Atom count and box ``[(lo, hi)] * 2`` from the header lines."""
    n, bounds = None, {}
    for number, words in header:
        keyword = " ".join(w for w in words if not is_number(w))
        values = [w for w in words if is_number(w)]
        if keyword == "atoms" and len(values) == 1:
            n = p.number(values[0], number, "the atom count", integer=True)
        elif keyword in ("xlo xhi", "ylo yhi", "zlo zhi") and len(values) == 2:
            lo, hi = (p.number(v, number, keyword) for v in values)
            bounds[keyword] = (lo, hi)
        elif keyword == "xy xz yz" and len(values) == 3:
            tilt = [p.number(v, number, "a tilt factor") for v in values]
            if tilt[1] != 0.0 or tilt[2] != 0.0:
                p.fail("tilt factors xz, yz must be 0 (granmod's cell is 2D: only xy)", number)
            bounds["xy"] = tilt[0]
        elif keyword in ("bonds", "angles", "dihedrals", "impropers", "ellipsoids", "lines",
                         "triangles", "bodies") and len(values) == 1:
            if p.number(values[0], number, f"the {keyword} count", integer=True) != 0:
                p.fail(f"{values[0]} {keyword}: granmod reads only atom_style sphere", number)
        elif len(values) >= 1 and keyword:
            continue  # other counts (atom types, bond types, extra ...): nothing granmod uses
        else:
            text = " ".join(words)
            text = text if len(text) <= 60 else text[:57] + "..."
            p.fail(f"unrecognised header line {text!r} (expected e.g. 'N atoms' or "
                   f"'lo hi xlo xhi'; is a section keyword misspelt?)", number)
    if n is None:
        p.fail("no 'N atoms' line in the header")
    for keyword in ("xlo xhi", "ylo yhi"):
        if keyword not in bounds:
            p.fail(f"no '{keyword}' line in the header")
        lo, hi = bounds[keyword]
        if not hi > lo:
            p.fail(f"{keyword} = {lo:g} {hi:g}: the box must have hi > lo")
    return n, bounds


def _table(p: TextInput, rows, columns: tuple[int, ...], name: str, layout: str, n: int):
    if len(rows) != n:
        p.fail(f"the {name} section has {len(rows)} rows, the header says {n} atoms")
    width = len(rows[0][1]) if rows else columns[0]
    for number, words in rows:
        if len(words) not in columns or len(words) != width:
            expected = " or ".join(str(c) for c in columns)
            p.fail(f"{name} row has {len(words)} columns, expected {expected} ({layout})", number)
    return width


def _column(p: TextInput, rows, col: int, what: str, integer: bool = False) -> np.ndarray:
    """Column ``col`` of the rows as an array; the first bad value fails with its line."""
    words = [w[col] for _, w in rows]
    try:
        out = np.array(words, dtype=np.int64 if integer else float)
        if integer or np.all(np.isfinite(out)):
            return out
    except (ValueError, OverflowError):
        pass
    for number, w in rows:  # slow path: find the culprit
        p.number(w[col], number, what, integer)
    return out  # not reached: the loop fails first


def _ids(p: TextInput, rows, name: str) -> np.ndarray:
    ids = _column(p, rows, 0, f"{name} atom id", integer=True)
    if len(ids) and ids.min() < 1:
        k = rows[int(np.argmin(ids))][0]
        p.fail(f"{name} atom id {ids.min()} is not positive", k)
    uniq, counts = np.unique(ids, return_counts=True)
    if np.any(counts > 1):
        dup = int(uniq[np.argmax(counts > 1)])
        k = [num for (num, _), i in zip(rows, ids) if i == dup][1]
        p.fail(f"{name} atom id {dup} appears more than once", k)
    return ids


def _floats(p: TextInput, rows, cols: range, labels: list[str], name: str) -> np.ndarray:
    return np.stack([_column(p, rows, col, f"{name} {label}") for col, label in zip(cols, labels)],
                    axis=1)


def read_lammps_data(path, density: float | None = None) -> LammpsData:
    """Read a LAMMPS data file (``Atoms # sphere``, 2D) into a State in id order.

    Masses are the density column's ``density * 4/3 pi r^3``, or ``density * pi r^2`` if an area
    ``density`` is given (LAMMPS's ``set density/disc``). The reference cell is the cell (strain
    zero; a ``xy xz yz`` line gives the tilt ``xy``), velocities come from the Velocities section
    (zero without one), and there is no tangential history. Raises InputError naming the file,
    line and problem.
    """
    p = TextInput(path, "a LAMMPS data file")
    if not p.lines:
        p.fail("empty file")
    header, sections = _split_sections(p)
    n, bounds = _header(p, header)
    for name in sections:
        if name in UNSUPPORTED_SECTIONS:
            p.fail(f"section {name} is not supported: granmod reads atom_style sphere "
                   f"(Atoms, Velocities)", sections[name][0])
    if "Atoms" not in sections:
        p.fail("no Atoms section")
    line, hint, rows = sections["Atoms"]
    if hint and hint.split()[0] != ATOM_STYLE:
        p.fail(f"the Atoms section is '# {hint}', granmod reads atom_style {ATOM_STYLE} "
               f"({ATOMS_COLUMNS})", line)
    if n < 2:
        p.fail(f"{n} atoms: granmod needs at least 2")
    width = _table(p, rows, (7, 10), "Atoms", ATOMS_COLUMNS, n)
    ids = _ids(p, rows, "Atoms")
    types = _column(p, rows, 1, "atom type", integer=True)
    values = _floats(p, rows, range(2, 7), ["diameter", "density", "x", "y", "z"], "Atoms")
    images = np.zeros((n, 2), np.int64)
    if width == 10:
        images = np.stack([_column(p, rows, c, "image flag", integer=True) for c in (7, 8)],
                          axis=1)
        iz = _column(p, rows, 9, "image flag", integer=True)
        if np.any(iz != 0):
            r = int(np.argmax(iz != 0))
            p.fail(f"atom {ids[r]} has image flag iz = {iz[r]}, expected 0 in 2D", rows[r][0])
    for c, label in ((0, "diameter"), (1, "density")):
        bad = np.nonzero(~(values[:, c] > 0))[0]
        if len(bad):
            r = int(bad[0])
            p.fail(f"atom {ids[r]} has {label} {values[r, c]:g}, expected > 0", rows[r][0])
    bad = np.nonzero(values[:, 4] != 0.0)[0]
    if len(bad):
        r = int(bad[0])
        p.fail(f"atom {ids[r]} has z = {values[r, 4]:g}, expected 0 (granmod is 2D)", rows[r][0])

    velocities = np.zeros((n, 2))
    omega = np.zeros(n)
    if "Velocities" in sections:
        _, _, vrows = sections["Velocities"]
        _table(p, vrows, (7,), "Velocities", VELOCITIES_COLUMNS, n)
        vids = _ids(p, vrows, "Velocities")
        missing = np.setdiff1d(ids, vids)
        if len(missing):
            p.fail(f"the Velocities section has no row for atom {missing[0]}")
        vel = _floats(p, vrows, range(1, 7), ["vx", "vy", "vz", "wx", "wy", "wz"], "Velocities")
        for c, label in ((2, "vz"), (3, "wx"), (4, "wy")):
            bad = np.nonzero(vel[:, c] != 0.0)[0]
            if len(bad):
                r = int(bad[0])
                p.fail(f"atom {vids[r]} has {label} = {vel[r, c]:g}, expected 0 in 2D",
                       vrows[r][0])
        order = np.argsort(vids)
        by_id = vel[order]
        velocities, omega = by_id[:, 0:2].copy(), by_id[:, 5].copy()

    order = np.argsort(ids)
    (xlo, xhi), (ylo, yhi) = bounds["xlo xhi"], bounds["ylo yhi"]
    box = np.array([xhi - xlo, yhi - ylo])
    xy = float(bounds.get("xy", 0.0))
    radii = 0.5 * values[order, 0]
    wrapped = values[order, 2:4] - np.array([xlo, ylo])  # exact when lo = 0
    positions = wrapped + images[order] * box
    if xy != 0.0:
        positions[:, 0] += images[order, 1] * xy
    if density is None:
        masses = values[order, 1] * (4.0 / 3.0 * math.pi) * radii**3
    else:
        masses = density * math.pi * radii**2
    state = State(positions=positions, velocities=velocities, angular_velocities=omega,
                  radii=radii, masses=masses, inertia=0.5 * masses * radii**2, box=box,
                  box_ref=box.copy(), tilt=xy, tilt_ref=xy)
    notes = []
    frac_y = wrapped[:, 1] / box[1]
    outside = (wrapped - np.stack([xy * frac_y, 0.0 * frac_y], axis=1) < 0.0) | (
        wrapped - np.stack([xy * frac_y, 0.0 * frac_y], axis=1) > box)
    if np.any(outside):
        notes.append(f"{int(np.sum(np.any(outside, axis=1)))} atoms lie outside the box; "
                     f"kept where they are (periodic images are equivalent)")
    return LammpsData(state, ids[order], types[order], p.lines[0].strip(),
                      "Velocities" in sections, notes)




def lost_springs_note(state: State, law: ContactLaw) -> str | None:
    """One line on what a data file of ``state`` loses: its tangential springs (None if it has
    none). LAMMPS starts every spring at zero, so its ``run 0`` stress is the normal-force
    stress until the springs rebuild; both are quoted in LAMMPS's signs (positive in
    compression, ``p_ab = (1/A) sum d_a f_b``, i.e. ``-sigma^T``)."""
    if not law.frictional or not np.any(state.tangential_spring != 0.0):
        return None
    from .network import contact_network

    net = contact_network(state, law)
    stored = -net.sigma.T
    normal = -net.normal_only_sigma(state.volume).T
    springs = int(np.count_nonzero(state.tangential_spring))

    def parts(s):
        return f"pxx = {s[0, 0]:.6g}, pyy = {s[1, 1]:.6g}, pxy = {s[0, 1]:.6g}"

    # tangential forces are perpendicular to the branch vectors: the trace, P, does not change
    p_stored, p_normal = 0.5 * np.trace(stored), 0.5 * np.trace(normal)
    same_p = abs(p_stored - p_normal) <= 1e-12 * max(abs(p_stored), 1e-300)
    p_text = (f"P = {p_stored:.6g} either way" if same_p
              else f"P = {p_normal:.6g} against {p_stored:.6g}")
    return (f"a LAMMPS data file cannot carry tangential springs ({springs} of "
            f"{len(state.tangential_spring)} contacts have one): LAMMPS starts them at zero, so "
            f"until they rebuild its run 0 gives the normal-force stress {parts(normal)}, not "
            f"the stored {parts(stored)} ({p_text}; LAMMPS signs), and the packing is out of "
            f"force balance")


# -- LAMMPS dump files: per-disk (dump custom) and per-contact (dump local) ------------------------

# ``dump custom`` columns; c_stress[1..4] are xx, yy, zz, xy of ``compute stress/atom NULL virial``
# (stress x area, compression negative); ``element`` is X, as in the XYZ files.
DUMP_COLUMNS = ("id", "type", "element", "mass", "radius", "x", "y", "z", "ix", "iy", "iz",
                "vx", "vy", "vz", "omegaz", "fx", "fy", "fz", "tqz",
                "c_stress[1]", "c_stress[2]", "c_stress[3]", "c_stress[4]")
# ``dump local`` columns, named as OVITO's bond properties so that it maps them itself.
CONTACT_COLUMNS = ("ParticleIdentifiers.1", "ParticleIdentifiers.2", "PeriodicImage.X",
                   "PeriodicImage.Y", "PeriodicImage.Z", "lx", "ly", "fn", "ft", "sliding",
                   "overlap")
ELEMENT = "X"  # a dummy element: ASE and OVITO read it, and no one takes a disk for an atom


def _dump_head(step: int, count_item: str, count: int, box: np.ndarray, xy: float = 0.0,
               tilted: bool = False) -> str:
    head = f"ITEM: TIMESTEP\n{int(step)}\nITEM: NUMBER OF {count_item}\n{count}\n"
    if not tilted:
        return head + (f"ITEM: BOX BOUNDS pp pp pp\n0 {FLOAT % box[0]}\n0 {FLOAT % box[1]}\n"
                       f"-0.5 0.5\n")
    lo, hi = min(0.0, xy), float(box[0]) + max(0.0, xy)
    return head + (f"ITEM: BOX BOUNDS xy xz yz pp pp pp\n{FLOAT % lo} {FLOAT % hi} {FLOAT % xy}\n"
                   f"0 {FLOAT % box[1]} 0\n-0.5 0.5 0\n")


def dump_frame_text(step: int, state: State, law: ContactLaw, network=None) -> str:
    """One ``dump custom`` frame of ``state`` (rows in id order, ids 1..N in state order)."""
    from .network import contact_network

    state = state.in_user_order()  # ids are the user's, whatever the engine's slots
    check_finite_state(state)
    net = network if network is not None else contact_network(state, law)
    n = state.n
    wrapped, image, xy, _ = wrap_cell(state)
    zero = np.zeros(n)
    s = net.stress
    # LAMMPS's xy is (1/2) sum d_x f_y with d = x_i - x_j: granmod's s_yx (f_y l_x)
    columns = [np.arange(1, n + 1), np.ones(n, np.int64), np.full(n, ELEMENT, dtype=object),
               state.masses, state.radii, wrapped[:, 0], wrapped[:, 1], zero, image[:, 0],
               image[:, 1], np.zeros(n, np.int64), state.velocities[:, 0], state.velocities[:, 1],
               zero, state.angular_velocities, net.force[:, 0], net.force[:, 1], zero, net.torque,
               s[:, 0, 0], s[:, 1, 1], zero, s[:, 1, 0]]
    formats = ["%d", "%d", "%s"] + [FLOAT] * 5 + ["%d"] * 3 + [FLOAT] * 12
    return (_dump_head(step, "ATOMS", n, state.box, xy, state.tilt != 0.0) + "ITEM: ATOMS "
            + " ".join(DUMP_COLUMNS)
            + "\n" + text_rows(columns, formats))


def contacts_frame_text(step: int, state: State, law: ContactLaw, network=None) -> str:
    """One ``dump local`` frame of the contacts of ``state`` (see ``CONTACT_COLUMNS``)."""
    from .network import contact_network

    state = state.in_user_order()  # ids are the user's, whatever the engine's slots
    check_finite_state(state)
    net = network if network is not None else contact_network(state, law)
    _, image, xy, k = wrap_cell(state)
    # the image of j seen from i in wrapped positions: x_j^w + (image_j - image_i + shift) L,
    # the shift in the reduced cell's basis: (sx + k sy, sy)
    shift = net.shift.copy()
    shift[:, 0] += k * shift[:, 1]
    pbc = shift + image[net.j] - image[net.i]
    c = net.count
    columns = [net.i + 1, net.j + 1, pbc[:, 0], pbc[:, 1], np.zeros(c, np.int64),
               net.branch[:, 0], net.branch[:, 1], net.fn, net.ft, net.sliding.astype(np.int64),
               net.overlap]
    formats = ["%d"] * 5 + [FLOAT] * 4 + ["%d", FLOAT]
    return (_dump_head(step, "BONDS", c, state.box, xy, state.tilt != 0.0) + "ITEM: BONDS "
            + " ".join(CONTACT_COLUMNS)
            + "\n" + text_rows(columns, formats))


def write_lammps_dump(path, frames, law: ContactLaw) -> Path:
    """Write ``frames`` (``[(timestep, State)]``) as one multi-frame ``dump custom`` file."""
    return write_text(Path(path), "".join(dump_frame_text(k, s, law) for k, s in frames))


def write_contacts_dump(path, frames, law: ContactLaw) -> Path:
    """Write the contacts of ``frames`` (``[(timestep, State)]``) as a multi-frame ``dump
    local`` file (``dump_modify label BONDS``), which OVITO loads as bonds."""
    return write_text(Path(path), "".join(contacts_frame_text(k, s, law) for k, s in frames))
