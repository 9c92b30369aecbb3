"""Stages as plugins: what a stage is, what it may use while it runs, and the registry.

Built-in stages register through the same ``granmod.stages`` entry-point group as anyone's
(see pyproject.toml). A stage is a name, a pydantic params model (with a ``type`` literal equal
to the name), and ``run(state, params, ctx) -> StageResult``, where ``ctx`` is a
``StageContext``: the pipeline's (``pipeline.PipelineContext``) or, for code that runs a path
without a pipeline (benchmarks, studies, tests), a ``NullContext``.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np
from pydantic import Field

from .errors import InputError
from .models import InputModel
from .state import ContactLaw, State

ENTRY_POINT_GROUP = "granmod.stages"


class StageParams(InputModel):
    """Base of every stage's parameters: strict, finite, no unknown keys (models.InputModel).
    Subclasses declare ``type: Literal["<name>"] = "<name>"`` so that the experiment file is a
    discriminated union."""

    type: str
    source: int | None = Field(None, ge=0, description="index of the stage whose end state this "
                               "stage starts from (default: the stage before it)")


@dataclass
class StageResult:
    """What a stage hands on: the new state, per-step series, analysis results, snapshots."""

    state: State
    series: dict[str, np.ndarray] = field(default_factory=dict)
    analysis: dict[str, Any] = field(default_factory=dict)
    snapshots: dict[str, State] = field(default_factory=dict)


class StageContext(Protocol):
    """What a running stage may use besides its state and params.

    ``resume`` is the loaded in-progress checkpoint (a ``checkpoint.Checkpoint``) when the stage
    resumes after an interruption, else None. ``system`` is the experiment's ``[system]`` model.
    ``source_path`` is the checkpoint whose end state the stage starts from, ``previous_paths``
    the final checkpoints of every earlier stage, ``output_dir`` the run folder. ``resort``
    ([run] resort: True, False or "auto") says whether a stage's simulation may re-sort its
    disks along space (``Simulation(resort=...)``, relabel.py).
    """

    index: int
    stage_name: str
    experiment_path: str
    threads: int
    resume: Any
    resort: Any
    output_dir: Path
    previous_paths: list[Path]
    source_path: Path | None

    @property
    def law(self) -> ContactLaw: ...

    @property
    def system(self) -> Any: ...

    def report(self, completed: int, total: int | None, **info: float) -> None:
        """Progress: ``completed`` of ``total`` steps (None: unknown), with named numbers."""

    def message(self, text: str) -> None:
        """A line for the user (a warning, a notable event)."""

    def maybe_checkpoint(self, step: int, make_result: Callable[[], "StageResult"],
                         progress: dict) -> None:
        """Save the in-progress state when the checkpoint interval says so; ``make_result`` is
        called only then, ``progress`` holds the loop state needed to resume exactly."""


@dataclass
class NullContext:
    """A StageContext outside a pipeline: no resume, no checkpoints; messages are kept in
    ``messages`` (and passed to ``on_message`` if given), progress goes nowhere."""

    law: ContactLaw | None = None
    system: Any = None
    threads: int = 1
    index: int = 0
    stage_name: str = ""
    experiment_path: str = "<no experiment>"
    output_dir: Path = Path(".")
    previous_paths: list[Path] = field(default_factory=list)
    source_path: Path | None = None
    resume: Any = None
    resort: Any = False
    on_message: Callable[[str], None] | None = None
    messages: list[str] = field(default_factory=list)

    def report(self, completed: int, total: int | None, **info: float) -> None:
        pass

    def message(self, text: str) -> None:
        self.messages.append(text)
        if self.on_message is not None:
            self.on_message(text)

    def maybe_checkpoint(self, step: int, make_result, progress: dict) -> None:
        pass


@dataclass(frozen=True)
class Stage:
    """A protocol stage. ``needs_state``: it transforms the state of the stage before it."""

    name: str
    description: str
    params: type[StageParams]
    run: Callable[..., StageResult]
    needs_state: bool = True
    # problems of a stage's params that need the whole experiment model (e.g. its contact law):
    # ``check(params, experiment_model) -> ["key: problem", ...]``
    check: Callable[..., list[str]] | None = None
    # the stage reads its packing (N, radii) from a file: [system] n may then be left out
    reads_packing: bool = False
    # the stage relaxes packings with FIRE: on an empty kernel cache a run compiles FIRE's kernel
    # in a second process from the start of its first such stage (precompile.py)
    relaxes: bool = True
    # modules the stage imports when it runs (slow ones): a run that waits for that second
    # process imports them meanwhile
    imports: tuple[str, ...] = ()


@functools.cache
def available_stages() -> dict[str, Stage]:
    """Installed stages by name. A plugin that fails to load is a warning, not a crash."""
    stages: dict[str, Stage] = {}
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            stage = ep.load()
        except Exception as exc:  # a broken plugin must not break the tool
            warnings.warn(f"granmod: stage plugin {ep.name!r} ({ep.value}) failed to load: {exc}")
            continue
        if not isinstance(stage, Stage) or stage.name != ep.name:
            warnings.warn(f"granmod: entry point {ep.name!r} ({ep.value}) is not a Stage named {ep.name!r}")
            continue
        stages.setdefault(stage.name, stage)
    return stages


def get_stage(name: str) -> Stage:
    """The installed stage ``name``; InputError (listing the installed ones) if there is none."""
    stages = available_stages()
    if name not in stages:
        raise InputError(f"unknown stage type {name!r}; installed: {', '.join(sorted(stages))}")
    return stages[name]
