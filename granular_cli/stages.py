"""Stages as plugins: what a stage is, and the registry of the installed ones.

Built-in stages register through the same ``granmod.stages`` entry-point group as anyone's
(see pyproject.toml). A stage is a name, a pydantic params model (with a ``type`` literal equal
to the name), and ``run(state, params, ctx) -> StageResult``.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .state import State

ENTRY_POINT_GROUP = "granmod.stages"


class StageParams(BaseModel):
    """Base of every stage's parameters: unknown keys are errors. Subclasses declare
    ``type: Literal["<name>"] = "<name>"`` so that the experiment file is a discriminated union."""

    model_config = ConfigDict(extra="forbid", frozen=True)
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


@dataclass(frozen=True)
class Stage:
    """A protocol stage. ``needs_state``: it transforms the state of the stage before it."""

    name: str
    description: str
    params: type[StageParams]
    run: Callable[..., StageResult]
    needs_state: bool = True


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
    stages = available_stages()
    if name not in stages:
        raise KeyError(f"unknown stage type {name!r}; installed: {', '.join(sorted(stages))}")
    return stages[name]
