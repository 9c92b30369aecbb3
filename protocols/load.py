"""``load``: a packing from a file starts the protocol: a granmod checkpoint (its end state or a
stored snapshot), a LAMMPS data file (``atom_style sphere``) or an extended XYZ file (a frame).

``[system]`` then takes N and the radii from the file: its ``n`` may be left out, and a given
``n`` that disagrees with the file is an error naming both. The experiment's ``[contact]`` law
applies from here on; a granmod checkpoint's contact history (tangential springs) is kept, other
files have none (every contact starts with an unstretched spring). The strain reference is the
file's (a checkpoint's ``box_ref``; the box of the other files) unless ``reset_strain``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Literal

from pydantic import Field, PrivateAttr, ValidationInfo, computed_field, model_validator

from granular_cli.stages import Stage, StageParams, StageResult

FORMATS = ("auto", "checkpoint", "lammps-data", "xyz")
SUFFIXES = {".h5": "checkpoint", ".hdf5": "checkpoint", ".data": "lammps-data",
            ".lmp": "lammps-data", ".xyz": "xyz", ".extxyz": "xyz"}


class LoadParams(StageParams):
    type: Literal["load"] = "load"
    path: str = Field(description="the file, relative to the experiment file")
    format: Literal[FORMATS] = Field("auto", description="auto: from the suffix (.h5, .data/.lmp, "
                                     ".xyz/.extxyz)")
    snapshot: str | None = Field(None, description="checkpoint: the stored state of this key "
                                 "(e.g. 000010, or end); default the end state")
    at: list[float] = Field(default_factory=list, description="checkpoint: instead, the stored "
                            "state nearest [eps_v, gamma], or [eps_v, gamma, gamma_xy] among "
                            "the states of a simple-shear path")
    frame: int = Field(-1, description="extended XYZ: the frame (negative counts from the end)")
    density: float | None = Field(None, gt=0, description="area density for the masses (rho pi "
                                  "a^2) instead of the file's masses")
    reset_strain: bool = Field(False, description="measure strain from the loaded cell "
                               "(box_ref = box, tilt_ref = tilt)")
    _file: Path | None = PrivateAttr(None)
    _digest: str = PrivateAttr("")

    @model_validator(mode="after")
    def _file_is_readable(self, info: ValidationInfo):
        from granular_cli.files import unreadable

        if self.at and len(self.at) not in (2, 3):
            raise ValueError(f"at: give [eps_v, gamma] or [eps_v, gamma, gamma_xy], got "
                             f"{len(self.at)} numbers")
        if (self.snapshot is not None or self.at) and self.kind() != "checkpoint":
            raise ValueError("snapshot and at choose among a checkpoint's stored states")
        path = Path(self.path)
        base = (info.context or {}).get("base_dir")
        if not path.is_absolute() and base is not None:
            path = Path(base) / path
        problem = unreadable(path, "packing file")
        if problem:
            raise ValueError(f"path: {path}: {problem}")
        digest = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
        self._file, self._digest = path, digest.hexdigest()
        return self

    def kind(self) -> str:
        if self.format != "auto":
            return self.format
        kind = SUFFIXES.get(Path(self.path).suffix.lower())
        if kind is None:
            raise ValueError(f"path: cannot tell the format from the suffix of {self.path}; give "
                             f"format = one of {', '.join(FORMATS[1:])}")
        return kind

    @computed_field
    @property
    def content_sha256(self) -> str:
        """Of the file's bytes: part of the stage hash, so a changed file reruns the stages."""
        return self._digest

    @property
    def file(self) -> Path:
        return self._file


def read_packing(params: LoadParams):
    """(state, description) of the chosen packing in the file."""
    from granular_cli.checkpoint import load_checkpoint
    from granular_cli.interop import read_lammps_data, read_xyz_frame
    from granular_cli.interop.checkpoints import checkpoint_states

    kind = params.kind()
    if kind == "checkpoint":
        ck = load_checkpoint(params.file)
        ((key, state),) = checkpoint_states(ck, params.snapshot, tuple(params.at) or None)
        if params.density is not None:
            state = _with_density(state, params.density)
        return state, {"format": kind, "stored_state": key,
                       "stage": str(ck.attrs.get("stage", ""))}
    if kind == "lammps-data":
        data = read_lammps_data(params.file, density=params.density)
        return data.state, {"format": kind, "title": data.title}
    frame = read_xyz_frame(params.file, params.frame, params.density)
    return frame.state, {"format": kind, "frame": int(frame.index)}


def _with_density(state, density: float):
    from granular_cli.state import State

    out = State.from_radii(state.positions, state.radii, state.box, density=density,
                           box_ref=state.box_ref, tilt=state.tilt, tilt_ref=state.tilt_ref)
    out.ids = state.ids.copy()  # the same disks in the same slots
    return out


def run(state, params: LoadParams, ctx) -> StageResult:
    from granular_cli.errors import InputError

    state, info = read_packing(params)
    n = ctx.system.n
    if n is not None and n != state.n:
        raise InputError(f"{ctx.experiment_path}: system.n: {n}, but {params.file} holds "
                         f"{state.n} disks (leave n out to take the file's)")
    if params.reset_strain:
        state.box_ref[:] = state.box
        state.tilt_ref = state.tilt
    if not ctx.law.frictional:
        state.tangential_spring[:] = 0.0
    ctx.message(f"loaded {state.n} disks from {params.file} ({info['format']}"
                + (f", state {info['stored_state']}" if "stored_state" in info else "")
                + f"), phi = {state.packing_fraction:.5f}")
    return StageResult(state, {}, {"load": {"source": str(params.file), **info, "n": state.n}})


stage = Stage("load", "a packing from a file: a granmod checkpoint, a LAMMPS data file or an "
              "extended XYZ file", LoadParams, run, needs_state=False, reads_packing=True,
              relaxes=False)
