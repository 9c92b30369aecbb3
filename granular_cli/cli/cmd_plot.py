"""``granmod plot``: a stored state's force network and P(alpha), or a run folder's stress-strain
curves (granular_cli/plots.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError
from .app import app, console, handle_errors
from .cmd_io import parse_strain

FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


@app.command("plot")
@handle_errors
def plot_cmd(
    source: Annotated[Path, typer.Argument(
        help="a checkpoint (.h5): its force network; or a run folder: its stress-strain curves")],
    output: Annotated[Path, typer.Option("-o", "--output", help="figure file (.png, .pdf, .svg)",
                                         dir_okay=False)],
    snapshot: Annotated[Optional[str], typer.Option(
        help="the stored snapshot of this key (e.g. 000010 or 10; default: the end state)")] = None,
    at: Annotated[Optional[str], typer.Option(
        help="the stored state nearest these strains, 'eps_v,gamma' (e.g. --at=-0.04,0.02), or "
             "'eps_v,gamma,gamma_xy' for a simple-shear path (--at=-0.04,0,0.02)"),
    ] = None,
    dpi: Annotated[int, typer.Option(min=30, max=1200, help="resolution of a PNG")] = 150,
):
    """Draw a stored state (disks, force network, P(alpha)) or a run's stress-strain curves."""
    if output.suffix.lower() not in FIGURE_SUFFIXES:
        raise InputError(f"{output}: a figure is .png, .pdf or .svg, not {output.suffix!r}")
    if not source.exists():
        raise InputError(f"{source}: no such file or folder")
    if source.is_dir():
        if snapshot is not None or at is not None:
            raise InputError("--snapshot and --at choose a state of a checkpoint, not of a folder")
        from ..plots import stress_strain_figure

        fig, caption = stress_strain_figure(source)
        what = "stress-strain curves"
    else:
        if snapshot is not None and at is not None:
            raise InputError("choose one of --snapshot and --at")
        from ..checkpoint import load_checkpoint
        from ..interop import checkpoint_states
        from ..plots import force_network_figure

        ck = load_checkpoint(source)
        strain = parse_strain(at) if at is not None else None
        [(key, state)] = checkpoint_states(ck, snapshot=snapshot, at=strain)
        fig, caption = force_network_figure(
            state, ck.law, title=f"{source.name}, state {key} ({ck.attrs.get('stage', '?')})")
        what = f"force network of state {key}"
    from ..plotting import save_figure

    save_figure(fig, output, dpi=dpi)
    console.print(f"{source} -> {output} ({what})", markup=False, highlight=False, soft_wrap=True)
    console.print(caption, markup=False, highlight=False, soft_wrap=True)
