"""``granmod export | import``: stored states to LAMMPS, ASE or OVITO files, and packings in.

The file formats are described field by field in docs/files.md (code: granular_cli/interop/).
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError
from .app import app, console, handle_errors

Format = Enum("Format", {f: f for f in ("lammps-data", "xyz", "lammps-dump", "contacts")},
              type=str)
SUFFIXES = {".data": "lammps-data", ".lmp": "lammps-data", ".xyz": "xyz", ".extxyz": "xyz",
            ".dump": "lammps-dump", ".lammpstrj": "lammps-dump"}
XYZ_SUFFIXES = (".xyz", ".extxyz")


def _say(text: str):
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def _format_of(output: Path, fmt: Optional[Format]) -> str:
    if fmt is not None:
        return fmt.value
    if output.suffix.lower() in SUFFIXES:
        return SUFFIXES[output.suffix.lower()]
    raise InputError(f"{output}: cannot tell the format from the suffix {output.suffix!r}; "
                     f"give --format lammps-data, xyz, lammps-dump or contacts")


def parse_strain(text: str, option: str = "--at") -> tuple[float, ...]:
    """``"eps_v,gamma"`` or ``"eps_v,gamma,gamma_xy"`` (a tilted cell's simple shear) as two or
    three finite numbers; InputError naming the option otherwise."""
    parts = text.replace(" ", "").split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) not in (2, 3) or not all(v == v and abs(v) != float("inf") for v in values):
        raise InputError(f"{option}: expected eps_v,gamma or eps_v,gamma,gamma_xy (two or three "
                         f"numbers, e.g. -0.04,0.02 or -0.04,0,0.02), got {text!r}")
    return values


def _states_text(info: dict) -> str:
    keys = info["states"]
    if len(keys) == 1:
        e, g = info["strains"][0]
        xy = info["gamma_xy"][0]
        return (f"state {keys[0]} (eps_v = {e:.6g}, gamma = {g:.6g}"
                + (f", gamma_xy = {xy:.6g})" if xy != 0.0 else ")"))
    shown = keys if len(keys) <= 6 else keys[:2] + ["..."] + keys[-2:]
    return f"{len(keys)} frames: {' '.join(shown)}"


@app.command("export")
@handle_errors
def export_cmd(
    checkpoint: Annotated[Path, typer.Argument(help="granmod checkpoint (.h5)", dir_okay=False)],
    output: Annotated[Path, typer.Argument(help="output file", dir_okay=False)],
    fmt: Annotated[Optional[Format], typer.Option(
        "--format", help="lammps-data (read_data, atom_style sphere), xyz (extended XYZ for ASE "
                         "and OVITO), lammps-dump (dump custom: disks, forces, stresses) or "
                         "contacts (dump local: the contact network, OVITO bonds); default from "
                         "the suffix (.data, .lmp / .xyz, .extxyz / .dump, .lammpstrj)")] = None,
    snapshot: Annotated[Optional[str], typer.Option(
        help="the stored snapshot of this key (e.g. 000010 or 10; 'end': the end state)")] = None,
    at: Annotated[Optional[str], typer.Option(
        help="the stored state nearest these strains, 'eps_v,gamma' (e.g. --at=-0.04,0.02), or "
             "'eps_v,gamma,gamma_xy' for a simple-shear path (--at=-0.04,0,0.02)"),
    ] = None,
    all_snapshots: Annotated[bool, typer.Option(
        "--all-snapshots", help="every stored state, one frame each, the end state last "
                                "(xyz, lammps-dump, contacts)")] = False,
):
    """Write stored states of a checkpoint (default: its end state) for LAMMPS, ASE or OVITO."""
    from ..interop import export_checkpoint

    if sum((snapshot is not None, at is not None, all_snapshots)) > 1:
        raise InputError("choose one of --snapshot, --at and --all-snapshots")
    fmt_name = _format_of(output, fmt)
    strain = parse_strain(at) if at is not None else None
    info = export_checkpoint(checkpoint, output, fmt_name, snapshot=snapshot, at=strain,
                             every=all_snapshots)
    _say(f"{info['checkpoint']} -> {info['output']} ({info['format']}, N = {info['N']}, "
         f"{_states_text(info)}, box {info['box'][0]:.6g} x {info['box'][1]:.6g})")
    for note in info["notes"]:
        _say(f"note: {note}")


@app.command("import")
@handle_errors
def import_cmd(
    data: Annotated[Path, typer.Argument(
        help="LAMMPS data file (Atoms # sphere), or extended XYZ (.xyz, .extxyz)", dir_okay=False)],
    output: Annotated[Path, typer.Argument(help="checkpoint to write (.h5)", dir_okay=False)],
    kn: Annotated[float, typer.Option(help="normal stiffness")] = 1.0,
    kt: Annotated[float, typer.Option(help="tangential stiffness (0: frictionless)")] = 0.5,
    mu: Annotated[float, typer.Option(help="friction coefficient (0: frictionless)")] = 1.0,
    gamma_n: Annotated[float, typer.Option(help="normal damping rate (1/time)")] = 0.0,
    gamma_t: Annotated[float, typer.Option(help="tangential damping rate (1/time)")] = 0.0,
    density: Annotated[Optional[float], typer.Option(
        help="area density rho: masses rho pi r^2 (LAMMPS set density/disc) instead of the "
             "file's density (LAMMPS) or mass (XYZ) column")] = None,
    frame: Annotated[int, typer.Option(
        help="the frame of an extended XYZ file (0-based; -1: the last)")] = -1,
    law_name: Annotated[str, typer.Option(
        "--law", metavar="hooke|hertz_mindlin",
        help="the contact law (laws.py): hooke (gran/hooke/history) or hertz_mindlin "
             "(gran/hertz/history: every force times sqrt(R_eff overlap))")] = "hooke",
    max_overlap: Annotated[Optional[float], typer.Option(
        help="hertz_mindlin only: the overlap, as a fraction of a_i + a_j, the time-step bound "
             "is designed for (default 0.05)")] = None,
):
    """Read a LAMMPS data file or an extended XYZ frame into a checkpoint (stage "import").

    The box becomes the reference box (strain zero) unless an XYZ file gives box_ref. Neither
    format has the tangential contact history: every contact starts with an unstretched spring.
    """
    from ..interop import import_lammps, import_xyz
    from ..laws import LAWS
    from ..state import ContactLaw

    if density is not None and not density > 0:
        raise InputError(f"--density must be > 0, got {density:g}")
    if law_name not in LAWS:
        raise InputError(f"--law: unknown contact law {law_name!r}; one of: {', '.join(LAWS)}")
    if max_overlap is not None and "max_overlap" not in LAWS[law_name].parameters:
        raise InputError(f"--max-overlap is a parameter of the law hertz_mindlin, not of "
                         f"{law_name}")
    try:
        law = ContactLaw(kn, kt, mu, gamma_n, gamma_t, name=law_name, max_overlap=max_overlap)
    except ValueError as exc:
        name, _, problem = str(exc).split(": ", 1)[1].partition(" ")
        raise InputError(f"--{name.replace('_', '-')} {problem}") from None
    box = "box {0:.6g} x {1:.6g}"
    if data.suffix.lower() in XYZ_SUFFIXES:
        info = import_xyz(data, output, law, frame, density)
        e, g = info["strain"]
        tilt = (f" tilt {info['tilt']:.6g}" if info["tilt"] else "")
        shear = (f", gamma_xy = {info['gamma_xy']:.6g}" if info["gamma_xy"] else "")
        _say(f"{info['data']} -> {info['output']} (stage import, frame {info['frame']} of "
             f"{info['frames']}, N = {info['N']}, {box.format(*info['box'])}{tilt}, phi = "
             f"{info['phi']:.6g}, eps_v = {e:.6g}, gamma = {g:.6g}{shear}, law {law.name}, no "
             f"tangential history)")
    else:
        if frame != -1:
            raise InputError("--frame is for extended XYZ files (.xyz, .extxyz)")
        info = import_lammps(data, output, law, density)
        _say(f"{info['data']} -> {info['output']} (stage import, N = {info['N']}, "
             f"{box.format(*info['box'])}, phi = {info['phi']:.6g}, velocities "
             f"{'read' if info['velocities'] else 'zero'}, law {law.name}, no tangential "
             f"history)")
    for note in info["notes"]:
        _say(f"note: {note}")
