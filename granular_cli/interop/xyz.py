"""Extended XYZ (ASE, OVITO): states out, one frame per state, and states in.

A frame, as written (one line of comment, then one row per disk in state order; docs/files.md
describes every field)::

    N
    Lattice="Lx 0 0 0 Ly 0 0 0 1" Properties=species:S:1:id:I:1:pos:R:3:masses:R:1:radius:R:1:
        velo:R:3:momenta:R:3:omega:R:3 pbc="T T F" box_ref="Lx_ref Ly_ref" eps_v=... gamma=...
    X id x y 0 m a vx vy 0 px py 0 0 0 w

* The 2D cell is the 3D cell ``diag(Lx, Ly, 1)``, periodic in x and y only (``pbc="T T F"``):
  a unit z extent makes the cell volume the box area, so densities per volume are per area.
  A tilted cell ``H = [[Lx, xy], [0, Ly]]`` (conventions.py) is ``Lattice="Lx 0 0 xy Ly 0 0 0
  1"``: the rows are the cell vectors ``a1 = (Lx, 0)``, ``a2 = (xy, Ly)`` (ASE's ``atoms.cell``,
  OVITO's cell vectors), with the state's own tilt (not reduced, so that the strain reads back
  continuous), and the comment line adds ``tilt_ref`` and ``gamma_xy``. Positions are wrapped
  into the cell (fractional coordinates in ``[0, 1)``), z = 0.
* The column names are the anchors' own: ``masses`` and ``momenta`` (``m v``) are ASE's (so
  ``get_masses()`` and ``get_velocities()`` work), ``velo``, ``radius`` and ``omega`` (the
  angular velocity ``(0, 0, w)``) OVITO's (Velocity, Radius, Angular Velocity); ``velo`` also
  keeps the velocities exact. ``X`` is a dummy element: the disks are not atoms.
* Floats have 17 significant digits, so every value reads back as the same double.

The reader takes any extended XYZ of a 2D disk packing, ASE's and OVITO's included: a ``radius``
or ``radii`` column is required; masses from ``masses`` or ``mass`` (``density * pi r^2`` if an
area density is given or the file has no masses), velocities from ``velo``/``vel``/
``velocities`` or ``momenta / masses`` (else zero), angular velocities from the z component of
``omega`` or ``angular_velocity`` (else zero). The cell must be upper triangular in the plane
(``a1`` along x, ``a2 = (xy, Ly)``, ``a3`` along z) and periodic in x and y, every disk at the
same z and every velocity in the plane; the reference cell is ``box_ref`` and ``tilt_ref`` of
the comment line (``tilt_ref`` 0 when only ``box_ref`` is given), else the cell itself. Bad files
raise InputError with one line naming the file, the line and the problem.
"""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..conventions import gamma_xy_of, strain_from_box
from ..files import write_text
from ..state import State
from ._common import FLOAT, TextInput, check_finite_state, rows, wrap

ELEMENT = "X"
XYZ_PROPERTIES = ("species:S:1:id:I:1:pos:R:3:masses:R:1:radius:R:1:velo:R:3:momenta:R:3:"
                  "omega:R:3")
Z_EXTENT = 1.0  # the cell's z length: volume = area


def _info_value(value) -> str:
    text = str(value)
    if not text or any(c.isspace() for c in text) or any(c in text for c in "\"'="):
        return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return text


def wrap_tilted(positions: np.ndarray, box, tilt: float) -> np.ndarray:
    """Positions wrapped into the cell ``[[Lx, xy], [0, Ly]]`` with its own tilt: fractional
    coordinates ``H^-1 x`` in ``[0, 1)`` (``_common.wrap`` for a rectangular box)."""
    if tilt == 0.0:
        return wrap(positions, np.asarray(box, dtype=float))[0]
    lx, ly = float(box[0]), float(box[1])
    x, y = positions[:, 0], positions[:, 1]
    iy = np.floor(y / ly)
    yw = y - iy * ly
    xs = x - iy * tilt  # the same disk, moved by whole cells along a2
    ix = np.floor((xs - tilt * yw / ly) / lx)
    xw = xs - ix * lx
    # rounding can leave a fractional coordinate at 1: move it into [0, 1)
    over = (xw - tilt * yw / ly) >= lx
    xw = np.where(over, xw - lx, xw)
    return np.stack([xw, np.minimum(yw, np.nextafter(ly, 0.0))], axis=1)


def lattice_text(state: State) -> str:
    """The ``Lattice`` value of the state's cell: ``"Lx 0 0 xy Ly 0 0 0 1"``."""
    lx, ly = (FLOAT % float(v) for v in state.box)
    xy = FLOAT % float(state.tilt) if state.tilt != 0.0 else "0"
    return f"{lx} 0 0 {xy} {ly} 0 0 0 {FLOAT % Z_EXTENT}"


def xyz_text(state: State, comment: dict | None = None) -> str:
    """One extended-XYZ frame of the state (see the module docstring); ``comment`` adds
    ``key=value`` pairs to the comment line."""
    check_finite_state(state)
    n = state.n
    wrapped = wrap_tilted(state.positions, state.box, state.tilt)
    eps_v, gamma = strain_from_box(state.box, state.box_ref)
    info = {"box_ref": " ".join(FLOAT % float(v) for v in state.box_ref),
            "eps_v": FLOAT % eps_v, "gamma": FLOAT % gamma}
    if state.tilted:
        info["tilt_ref"] = FLOAT % float(state.tilt_ref)
        info["gamma_xy"] = FLOAT % gamma_xy_of(state.box, state.tilt, state.box_ref,
                                              state.tilt_ref)
    info.update({str(k): v for k, v in (comment or {}).items()})
    extra = " ".join(f"{k}={_info_value(v)}" for k, v in info.items())
    line = (f'Lattice="{lattice_text(state)}" Properties={XYZ_PROPERTIES} '
            f'pbc="T T F" {extra}')
    zero = np.zeros(n)
    v, m = state.velocities, state.masses
    table = rows([np.full(n, ELEMENT, dtype=object), np.arange(1, n + 1), wrapped[:, 0],
                  wrapped[:, 1], zero, m, state.radii, v[:, 0], v[:, 1], zero, m * v[:, 0],
                  m * v[:, 1], zero, zero, zero, state.angular_velocities],
                 ["%s", "%d"] + [FLOAT] * 14)
    return f"{n}\n{line}\n{table}"


def write_xyz(path, states, comments: list[dict] | dict | None = None) -> Path:
    """Write one state, or a list of states as one frame each, as extended XYZ; ``comments``
    (one dict per frame, or one for a single state) add ``key=value`` pairs. Returns the path."""
    if isinstance(states, State):
        states = [states]
        comments = [comments or {}]
    comments = comments or [{}] * len(states)
    return write_text(Path(path), "".join(xyz_text(s, c) for s, c in zip(states, comments)))


# -- reading ------------------------------------------------------------------------------------

@dataclass
class XyzFrame:
    """A frame read back: the state, the comment line's other pairs, the ids column (or None),
    notes on what was assumed, and which frame of how many it was (0-based)."""

    state: State
    info: dict
    ids: np.ndarray | None
    notes: list[str] = field(default_factory=list)
    index: int = 0
    frames: int = 1


# column names the reader understands, by the State field they give
RADIUS_NAMES = ("radius", "radii")
MASS_NAMES = ("masses", "mass")
VELOCITY_NAMES = ("velo", "vel", "velocities", "velocity")
OMEGA_NAMES = ("omega", "angular_velocity", "angular_velocities", "omegas")
KINDS = {"S": str, "I": int, "R": float, "L": str}


def _comment(p: TextInput, line: int) -> dict:
    try:
        words = shlex.split(p.lines[line - 1])
    except ValueError as exc:
        p.fail(f"comment line cannot be parsed ({exc})", line)
    info = {}
    for word in words:
        key, eq, value = word.partition("=")
        info[key] = value if eq else "T"
    return info


def _floats(p: TextInput, text: str, count: int, what: str, line: int) -> np.ndarray:
    words = text.replace(",", " ").split()
    if len(words) != count:
        p.fail(f"{what} has {len(words)} numbers, expected {count}", line)
    return np.array([p.number(w, line, what) for w in words])


def _properties(p: TextInput, text: str, line: int) -> list[tuple[str, str, int]]:
    parts = text.split(":")
    if len(parts) % 3:
        p.fail(f"Properties {text!r} is not name:kind:count triplets", line)
    out = []
    for name, kind, count in zip(parts[::3], parts[1::3], parts[2::3]):
        if kind not in KINDS or not count.isdigit() or int(count) < 1:
            p.fail(f"Properties entry {name}:{kind}:{count} is not name:S|I|R|L:count", line)
        out.append((name, kind, int(count)))
    return out


def _frame_starts(p: TextInput) -> list[int]:
    """0-based index of each frame's count line."""
    starts, k = [], 0
    while k < len(p.lines):
        if not p.lines[k].strip():
            if all(not rest.strip() for rest in p.lines[k:]):
                break  # trailing blank lines
            p.fail("blank line where a frame's particle count was expected", k + 1)
        n = p.number(p.lines[k].strip(), k + 1, "the particle count", integer=True)
        if n < 0:
            p.fail(f"negative particle count {n}", k + 1)
        if k + 2 + n > len(p.lines):
            p.fail(f"the frame at line {k + 1} has {max(len(p.lines) - k - 2, 0)} rows, its "
                   f"count says {n} (truncated file?)")
        starts.append(k)
        k += 2 + n
    if not starts:
        p.fail("empty file")
    return starts


def read_xyz_frames(path, density: float | None = None) -> list[XyzFrame]:
    """Every frame of an extended XYZ file (see the module docstring)."""
    p = TextInput(path, "an extended XYZ file")
    starts = _frame_starts(p)
    return [_frame(p, k, density, i, len(starts)) for i, k in enumerate(starts)]


def read_xyz(path, frame: int = -1, density: float | None = None) -> State:
    """The state of one frame (default the last, as ``ase.io.read``; negative counts from the
    end) of an extended XYZ file. Positions are as in the file (wrapped, for granmod's own),
    the reference box is ``box_ref`` of the comment line if there is one, else the box;
    masses are ``density * pi r^2`` if an area ``density`` is given, else the file's, else
    ``pi r^2``; there is no contact history. InputError on a bad file or frame."""
    return read_xyz_frame(path, frame, density).state


def read_xyz_frame(path, frame: int = -1, density: float | None = None) -> XyzFrame:
    """``read_xyz`` with the frame's comment pairs, ids and notes."""
    p = TextInput(path, "an extended XYZ file")
    starts = _frame_starts(p)
    if not -len(starts) <= frame < len(starts):
        p.fail(f"no frame {frame}: the file has {len(starts)} frame"
               f"{'s' if len(starts) != 1 else ''} (0 to {len(starts) - 1}, or -1 for the last)")
    index = frame % len(starts)
    return _frame(p, starts[index], density, index, len(starts))


def _frame(p: TextInput, start: int, density: float | None, index: int,
           frames: int) -> XyzFrame:
    n = int(p.lines[start].strip())
    head = start + 2  # 1-based number of the comment line
    info = _comment(p, head)
    notes = []
    if n < 2:
        p.fail(f"{n} particles: granmod needs at least 2", start + 1)
    if "Lattice" not in info:
        p.fail("no Lattice in the comment line: granmod needs the periodic box", head)
    lattice = _floats(p, info.pop("Lattice"), 9, "Lattice", head).reshape(3, 3)
    a, b, c = lattice
    if a[1] != 0 or a[2] != 0 or b[2] != 0 or c[0] != 0 or c[1] != 0:
        p.fail("the Lattice is not a cell in the x-y plane with its first vector along x "
               "(granmod's cell is [[Lx, xy], [0, Ly]]: Lattice=\"Lx 0 0 xy Ly 0 0 0 Lz\")",
               head)
    box = np.array([a[0], b[1]])
    tilt = float(b[0])
    if not np.all(box > 0):
        p.fail(f"the Lattice's x and y lengths are {box[0]:g} and {box[1]:g}, expected > 0", head)
    pbc = info.pop("pbc", "T T T")
    flags = [w.upper() in ("T", "TRUE", "1") for w in pbc.replace(",", " ").split()]
    if len(flags) != 3 or not (flags[0] and flags[1]):
        p.fail(f'pbc="{pbc}": granmod\'s box is periodic in x and y', head)
    origin = np.zeros(3)
    if "Origin" in info:
        origin = _floats(p, info.pop("Origin"), 3, "Origin", head)
    box_ref, tilt_ref = box.copy(), tilt
    if "box_ref" in info:
        box_ref = _floats(p, info.pop("box_ref"), 2, "box_ref", head)
        if not np.all(box_ref > 0):
            p.fail("box_ref must be > 0", head)
        tilt_ref = 0.0  # granmod's files before the tilted cell had a rectangular reference
    if "tilt_ref" in info:
        tilt_ref = float(_floats(p, info.pop("tilt_ref"), 1, "tilt_ref", head)[0])
    if "Properties" not in info:
        p.fail("no Properties in the comment line: granmod needs a radius column", head)
    props = _properties(p, info.pop("Properties"), head)
    width = sum(count for _, _, count in props)

    table = []
    for k in range(n):
        words = p.lines[head + k].split()
        if len(words) != width:
            p.fail(f"row has {len(words)} columns, the Properties give {width}", head + k + 1)
        table.append(words)
    grid = np.array(table, dtype=str).reshape(n, width)
    columns, col = {}, 0
    for name, kind, count in props:
        columns[name.lower()] = (name, kind, col, count)
        col += count

    def values(name, what_count=None) -> np.ndarray:
        prop, kind, first, count = columns[name]
        if what_count is not None and count not in what_count:
            p.fail(f"the {prop} property has {count} columns, expected "
                   f"{' or '.join(map(str, what_count))}", head)
        if kind in ("S", "L"):
            p.fail(f"the {prop} property is {'text' if kind == 'S' else 'logical'}, expected "
                   f"numbers", head)
        cells = grid[:, first:first + count]
        try:
            out = cells.astype(np.int64 if kind == "I" else float).astype(float)
            if np.all(np.isfinite(out)):
                return out
        except (ValueError, OverflowError):
            pass
        for r, words in enumerate(cells):  # slow path: find the culprit
            for word in words:
                p.number(str(word), head + r + 1, prop, integer=(kind == "I"))
        return out  # not reached: the loop fails first

    def first(names):
        return next((nm for nm in names if nm in columns), None)

    if "pos" not in columns:
        p.fail("no pos property: granmod needs the positions", head)
    pos = values("pos", (2, 3))
    if pos.shape[1] == 3:
        if np.any(pos[:, 2] != pos[0, 2]):
            r = int(np.argmax(pos[:, 2] != pos[0, 2]))
            p.fail(f"z = {pos[r, 2]:g} differs from the first disk's {pos[0, 2]:g}: not a 2D "
                   f"packing", head + r + 1)
    positions = pos[:, :2] - origin[:2]

    name = first(RADIUS_NAMES)
    if name is None:
        p.fail("no radius (or radii) property: granmod needs the disk radii", head)
    radii = values(name, (1,))[:, 0]
    bad = np.nonzero(~(radii > 0))[0]
    if len(bad):
        p.fail(f"radius {radii[bad[0]]:g}, expected > 0", head + int(bad[0]) + 1)

    name = first(MASS_NAMES)
    file_masses = None
    if name is not None:
        file_masses = values(name, (1,))[:, 0]
        bad = np.nonzero(~(file_masses > 0))[0]
        if len(bad):
            p.fail(f"mass {file_masses[bad[0]]:g}, expected > 0", head + int(bad[0]) + 1)
    if density is not None:
        masses = density * math.pi * radii**2
    elif file_masses is not None:
        masses = file_masses
    else:
        masses = math.pi * radii**2
        notes.append("no mass column: masses pi r^2 (area density 1)")

    velocities = np.zeros((n, 2))
    name = first(VELOCITY_NAMES)
    if name is not None:
        v = values(name, (2, 3))
    elif "momenta" in columns:  # the momenta of the file's own masses
        v = values("momenta", (2, 3)) / (masses if file_masses is None else file_masses)[:, None]
    else:
        v = None
    if v is not None:
        if v.shape[1] == 3 and np.any(v[:, 2] != 0):
            r = int(np.argmax(v[:, 2] != 0))
            p.fail(f"velocity z = {v[r, 2]:g}, expected 0 in 2D", head + r + 1)
        velocities = v[:, :2].copy()

    omega = np.zeros(n)
    name = first(OMEGA_NAMES)
    if name is not None:
        w = values(name, (1, 3))
        if w.shape[1] == 3 and np.any(w[:, :2] != 0):
            r = int(np.argmax(np.any(w[:, :2] != 0, axis=1)))
            p.fail("angular velocity with x or y components: a disk in the plane turns about z",
                   head + r + 1)
        omega = w[:, -1].copy()

    ids = values("id", (1,))[:, 0].astype(np.int64) if "id" in columns else None
    try:
        state = State(positions=positions, velocities=velocities, angular_velocities=omega,
                      radii=radii, masses=masses, inertia=0.5 * masses * radii**2, box=box,
                      box_ref=box_ref, tilt=tilt, tilt_ref=tilt_ref)
    except ValueError as exc:
        p.fail(str(exc), head)
    return XyzFrame(state, info, ids, notes, index, frames)
