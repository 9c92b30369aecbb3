"""granmod checkpoints to and from other programs' files: which stored states, and the export and
import functions behind ``granmod export | import``.

A checkpoint stores its end state (``/state``) and, for the path stages, snapshots of states
along the path (``/analysis/snapshots/<key>``, key = the path step, six digits). The stored
states of a checkpoint, in order, are its snapshots by key and then the end state, key
``"end"``; a last snapshot that is the same state as the end state (the path stages store the
final step too) is not repeated. ``checkpoint_states`` picks from them:

* nothing chosen: the end state;
* ``snapshot=K``: the snapshot of key K (``"000010"``, or the number ``"10"``), or ``"end"``;
* ``at=(eps_v, gamma)`` or ``at=(eps_v, gamma, gamma_xy)``: the stored state nearest these
  strains (Euclidean distance in (eps_v, gamma), or in (eps_v, gamma, gamma_xy) with the shear
  strain of the tilted cell, ``conventions.gamma_xy_of``; the first of equally near ones). When
  the stored states differ in gamma_xy (a simple-shear path) two numbers cannot choose between
  them, and they are refused;
* ``every=True``: all stored states (a trajectory of the path, the end state last).

The states come in the user's order (``State.in_user_order``), whatever the engine's slots were.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from ..conventions import gamma_xy_of, strain_from_box
from ..errors import InputError
from ..files import refuse_overwriting_input
from ..state import State

END = "end"
FORMATS = ("lammps-data", "xyz", "lammps-dump", "contacts")
MULTI_FRAME = ("xyz", "lammps-dump", "contacts")


def _same_state(a: State, b: State) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in a.__dict__)


def stored_states(ck) -> list[tuple[str, State]]:
    """Every stored state of a loaded checkpoint: snapshots by key, then the end state."""
    from ..checkpoint import snapshot_from_dict

    snaps = ck.analysis.get("snapshots") or {}
    out = []
    for key in sorted(snaps):
        try:
            out.append((key, snapshot_from_dict(snaps[key]).in_user_order()))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{ck.path}: snapshot {key} is not a stored state ({exc})") from None
    end = ck.state.in_user_order()
    if out and _same_state(out[-1][1], end):
        out.pop()
    out.append((END, end))
    return out


def frame_step(ck, key: str) -> int:
    """The path step of a stored state: its key for a snapshot, the number of recorded steps
    for the end state (the series hold the start and one row per step), else 0."""
    if key != END:
        return int(key)
    lengths = [len(v) for v in ck.series.values() if np.ndim(v) >= 1]
    return max(lengths) - 1 if lengths else 0


def _keys_text(states) -> str:
    keys = [k for k, _ in states]
    return ", ".join(keys) if len(keys) <= 8 else ", ".join(keys[:3] + ["..."] + keys[-3:])


def checkpoint_states(ck, snapshot: str | None = None, at: tuple[float, ...] | None = None,
                      every: bool = False) -> list[tuple[str, State]]:
    """The chosen stored states ``[(key, State)]`` of a checkpoint (a ``Checkpoint`` or a path),
    by the rules of the module docstring. InputError on an unknown key or more than one choice.
    """
    if not hasattr(ck, "state"):
        from ..checkpoint import load_checkpoint

        ck = load_checkpoint(ck)
    if sum(x is not None and x is not False for x in (snapshot, at, every)) > 1:
        raise InputError("choose at most one of a snapshot, a strain (at) and every state")
    if snapshot is None and at is None and not every:
        return [(END, ck.state.in_user_order())]
    states = stored_states(ck)
    if every:
        return states
    if snapshot is not None:
        key = str(snapshot).strip()
        for k, s in states:
            if k == key or (key.isdigit() and k.isdigit() and int(k) == int(key)):
                return [(k, s)]
        raise InputError(f"{ck.path}: no snapshot {key!r}; the stored states are "
                         f"{_keys_text(states)}")
    target = [float(v) for v in at]
    names = ("eps_v", "gamma", "gamma_xy")[:len(target)]
    if len(target) not in (2, 3):
        raise InputError(f"the strain is eps_v,gamma or eps_v,gamma,gamma_xy, got "
                         f"{len(target)} numbers")
    if not all(math.isfinite(v) for v in target):
        raise InputError("the strain must be finite, got " + ", ".join(
            f"{n} = {v}" for n, v in zip(names, target)))
    strains = np.array([state_strain(s) for _, s in states])
    if len(target) == 2 and np.ptp(strains[:, 2]) > 0:
        raise InputError(f"{ck.path}: the stored states differ in gamma_xy (from "
                         f"{strains[:, 2].min():.6g} to {strains[:, 2].max():.6g}): give the "
                         f"strain as eps_v,gamma,gamma_xy")
    distance = np.sqrt(np.sum((strains[:, :len(target)] - np.array(target)) ** 2, axis=1))
    return [states[int(np.argmin(distance))]]


def state_strain(state: State) -> tuple[float, float, float]:
    """(eps_v, gamma, gamma_xy) of a state (conventions.py)."""
    eps_v, gamma = strain_from_box(state.box, state.box_ref)
    return eps_v, gamma, gamma_xy_of(state.box, state.tilt, state.box_ref, state.tilt_ref)


# -- export ---------------------------------------------------------------------------------------

def export_checkpoint(checkpoint, output, fmt: str, snapshot: str | None = None,
                      at: tuple[float, ...] | None = None, every: bool = False) -> dict:
    """Write the chosen states of a checkpoint (``checkpoint_states``) to ``output`` as ``fmt``:
    ``lammps-data`` (one state), ``xyz``, ``lammps-dump`` (dump custom) or ``contacts`` (dump
    local), one frame per state. Returns what was written, with ``notes`` for the user (what a
    LAMMPS data file loses)."""
    from ..checkpoint import load_checkpoint
    from .lammps import lost_springs_note, write_contacts_dump, write_lammps_data, write_lammps_dump
    from .xyz import write_xyz

    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r}; the formats are {', '.join(FORMATS)}")
    refuse_overwriting_input(checkpoint, output, "checkpoint being exported")
    ck = load_checkpoint(checkpoint)
    states = checkpoint_states(ck, snapshot, at, every)
    stage = ck.attrs.get("stage", "?")
    notes = []
    if fmt == "lammps-data":
        if len(states) > 1:
            raise InputError(f"{output}: a LAMMPS data file holds one state, not "
                             f"{len(states)}: choose one with --snapshot or --at, or write a "
                             f"trajectory format (xyz, lammps-dump, contacts)")
        key, state = states[0]
        write_lammps_data(output, state, title=f"granmod export of {checkpoint} (stage {stage}, "
                                               f"state {key})")
        note = lost_springs_note(state, ck.law)
        if note:
            notes.append(note)
    elif fmt == "xyz":
        comments = [{"source": str(checkpoint), "stage": stage, "state": key,
                     "step": frame_step(ck, key)} for key, _ in states]
        write_xyz(output, [s for _, s in states], comments)
    else:
        frames = [(frame_step(ck, key), s) for key, s in states]
        writer = write_lammps_dump if fmt == "lammps-dump" else write_contacts_dump
        writer(output, frames, ck.law)
    strains = [state_strain(s) for _, s in states]
    return {"checkpoint": str(checkpoint), "output": str(output), "format": fmt,
            "N": states[0][1].n, "states": [k for k, _ in states],
            "steps": [frame_step(ck, k) for k, _ in states],
            "strains": [[float(e), float(g)] for e, g, _ in strains],
            "gamma_xy": [float(x) for _, _, x in strains],
            "box": [float(v) for v in states[-1][1].box], "notes": notes}


# -- import ---------------------------------------------------------------------------------------

def _save_import(source, output, state: State, law, params: dict, analysis: dict):
    from ..checkpoint import LAW_ATTRS, save_checkpoint

    params = {"type": "import", "source": str(source), **params,
              **{name: getattr(law, name) for name in LAW_ATTRS}}
    if law.name != "hooke":  # a Hookean import's params (and hash) as before laws had names
        params["law"] = law.name
        if law.max_overlap is not None:
            params["max_overlap"] = law.max_overlap
    digest = hashlib.sha256(Path(source).read_bytes())
    digest.update(json.dumps(params, sort_keys=True).encode())
    save_checkpoint(output, state, law, stage="import", stage_index=0,
                    config_hash=digest.hexdigest(), params=params,
                    analysis={"import": {"source": str(source), **analysis}})


def import_lammps(data, output, law, density: float | None = None) -> dict:
    """Read a LAMMPS data file and save it as a checkpoint of stage ``import``."""
    from .lammps import read_lammps_data

    refuse_overwriting_input(data, output, "data file being imported")
    parsed = read_lammps_data(data, density=density)
    s = parsed.state
    _save_import(data, output, s, law, {"density": density},
                 {"title": parsed.title, "lammps_ids": parsed.ids, "lammps_types": parsed.types,
                  "velocities": int(parsed.has_velocities)})
    return {"data": str(data), "output": str(output), "N": s.n, "phi": s.packing_fraction,
            "box": [float(v) for v in s.box], "velocities": parsed.has_velocities,
            "notes": parsed.notes}


def import_xyz(path, output, law, frame: int = -1, density: float | None = None) -> dict:
    """Read one frame of an extended XYZ file and save it as a checkpoint of stage ``import``."""
    from .xyz import read_xyz_frame

    refuse_overwriting_input(path, output, "file being imported")
    parsed = read_xyz_frame(path, frame, density)
    s = parsed.state
    index, frames = parsed.index, parsed.frames
    analysis = {"frame": index}
    if parsed.ids is not None:
        analysis["ids"] = parsed.ids
    _save_import(path, output, s, law, {"density": density, "frame": index}, analysis)
    eps_v, gamma, gamma_xy = state_strain(s)
    return {"data": str(path), "output": str(output), "N": s.n, "phi": s.packing_fraction,
            "box": [float(v) for v in s.box], "tilt": float(s.tilt), "frame": index,
            "frames": frames, "strain": [eps_v, gamma], "gamma_xy": gamma_xy,
            "notes": parsed.notes}
