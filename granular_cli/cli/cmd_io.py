"""``granmod export | import``: a checkpoint's state to LAMMPS or OVITO, a LAMMPS data file in.

The file formats and their conventions are described in granular_cli/interop.py.
"""

from __future__ import annotations

import hashlib
import json
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError
from .app import app, console, handle_errors

Format = Enum("Format", {"lammps-data": "lammps-data", "xyz": "xyz"}, type=str)
SUFFIXES = {".data": "lammps-data", ".lmp": "lammps-data", ".xyz": "xyz", ".extxyz": "xyz"}


def _say(text: str):
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def export_checkpoint(checkpoint: Path, output: Path, fmt: str) -> dict:
    """Write the checkpoint's state to ``output`` as ``fmt``; returns what was written."""
    from ..checkpoint import load_checkpoint
    from ..interop import write_lammps_data, write_xyz

    ck = load_checkpoint(checkpoint)
    stage = ck.attrs.get("stage", "?")
    if fmt == "lammps-data":
        write_lammps_data(output, ck.state, title=f"granmod export of {checkpoint} (stage {stage})")
    else:
        write_xyz(output, ck.state, {"source": str(checkpoint), "stage": str(stage)})
    return {"checkpoint": str(checkpoint), "output": str(output), "format": fmt, "N": ck.state.n,
            "box": [float(v) for v in ck.state.box]}


def _format_of(output: Path, fmt: Optional[Format]) -> str:
    if fmt is not None:
        return fmt.value
    if output.suffix.lower() in SUFFIXES:
        return SUFFIXES[output.suffix.lower()]
    raise InputError(f"{output}: cannot tell the format from the suffix {output.suffix!r}; "
                     f"give --format lammps-data or --format xyz")


@app.command("export")
@handle_errors
def export_cmd(
    checkpoint: Annotated[Path, typer.Argument(help="granmod checkpoint (.h5)", dir_okay=False)],
    output: Annotated[Path, typer.Argument(help="output file", dir_okay=False)],
    fmt: Annotated[Optional[Format], typer.Option(
        "--format", help="lammps-data (read_data, atom_style sphere) or xyz (extended XYZ for "
                         "OVITO); default from the suffix (.data, .lmp / .xyz, .extxyz)")] = None,
):
    """Write a checkpoint's state as a LAMMPS data file or an extended XYZ frame."""
    info = export_checkpoint(checkpoint, output, _format_of(output, fmt))
    _say(f"{info['checkpoint']} -> {info['output']} ({info['format']}, N = {info['N']}, "
         f"box {info['box'][0]:.6g} x {info['box'][1]:.6g})")


def import_lammps(data: Path, output: Path, law, density: Optional[float] = None) -> dict:
    """Read a LAMMPS data file and save it as a checkpoint of stage ``import``."""
    from ..checkpoint import save_checkpoint
    from ..interop import read_lammps_data

    parsed = read_lammps_data(data, density=density)
    law_dict = {name: getattr(law, name) for name in ("kn", "kt", "mu", "gamma_n", "gamma_t")}
    params = {"type": "import", "source": str(data), "density": density, **law_dict}
    digest = hashlib.sha256(Path(data).read_bytes())
    digest.update(json.dumps(params, sort_keys=True).encode())
    s = parsed.state
    try:
        save_checkpoint(output, s, law, stage="import", stage_index=0,
                        config_hash=digest.hexdigest(), params=params,
                        analysis={"import": {"source": str(data), "title": parsed.title,
                                             "lammps_ids": parsed.ids, "lammps_types": parsed.types,
                                             "velocities": int(parsed.has_velocities)}})
    except FileNotFoundError as exc:
        raise InputError(str(exc)) from None
    except PermissionError:
        raise InputError(f"cannot write checkpoint {output}: permission denied") from None
    return {"data": str(data), "output": str(output), "N": s.n, "phi": s.packing_fraction,
            "box": [float(v) for v in s.box], "velocities": parsed.has_velocities,
            "notes": parsed.notes}


@app.command("import")
@handle_errors
def import_cmd(
    data: Annotated[Path, typer.Argument(help="LAMMPS data file (Atoms # sphere)", dir_okay=False)],
    output: Annotated[Path, typer.Argument(help="checkpoint to write (.h5)", dir_okay=False)],
    kn: Annotated[float, typer.Option(help="normal stiffness")] = 1.0,
    kt: Annotated[float, typer.Option(help="tangential stiffness (0: frictionless)")] = 0.5,
    mu: Annotated[float, typer.Option(help="friction coefficient (0: frictionless)")] = 1.0,
    gamma_n: Annotated[float, typer.Option(help="normal damping rate (1/time)")] = 0.0,
    gamma_t: Annotated[float, typer.Option(help="tangential damping rate (1/time)")] = 0.0,
    density: Annotated[Optional[float], typer.Option(
        help="area density rho: masses rho pi r^2 (LAMMPS set density/disc) instead of the "
             "file's density column")] = None,
):
    """Read a LAMMPS data file into a checkpoint (stage "import") that can be probed.

    The box becomes the reference box (strain zero). A data file has no tangential contact
    history: every contact starts with an unstretched spring.
    """
    from ..state import ContactLaw

    if density is not None and not density > 0:
        raise InputError(f"--density must be > 0, got {density:g}")
    try:
        law = ContactLaw(kn, kt, mu, gamma_n, gamma_t)
    except ValueError as exc:
        raise InputError(f"--{str(exc).split(': ', 1)[1].replace('_', '-')}") from None
    info = import_lammps(data, output, law, density)
    _say(f"{info['data']} -> {info['output']} (stage import, N = {info['N']}, box "
         f"{info['box'][0]:.6g} x {info['box'][1]:.6g}, phi = {info['phi']:.6g}, velocities "
         f"{'read' if info['velocities'] else 'zero'}, no tangential history)")
    for note in info["notes"]:
        _say(f"note: {note}")
