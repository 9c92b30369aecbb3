"""Experiment files: pydantic models of the TOML, and validation errors as one line per problem.

An experiment is ``[system]``, ``[contact]``, ``[run]`` and an ordered ``[[stages]]`` list whose
items are validated by the params model of the stage named by their ``type`` (a discriminated
union over the installed stages).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from functools import cache
from pathlib import Path
from typing import Annotated, Any, Union

from pydantic import (BaseModel, Field, ValidationError, create_model,
                      field_validator, model_serializer, model_validator)

from .errors import ConfigError
from .files import unreadable
from .laws import DEFAULT_LAW, HERTZ_MAX_OVERLAP, LAWS, get_law, parameter_owners
from .models import InputModel, output_folder
from .radii import RADII_TAGS, FileRadii, Radii, UniformRadii
from .relabel import RESORT_MIN_PARTICLES
from .timestep import overdamping_problem
from .stages import available_stages
from .state import ContactLaw


Strict = InputModel


# Memory a disk costs along the pipeline (state, neighbour list, work arrays and a checkpoint
# being written; measured peak 601 MB for N = 1e6 in MD, plus headroom for method 3 and copies).
BYTES_PER_DISK = 1000
MAX_DISKS = 2**32 - 2  # the neighbour list stores partners as uint32


def physical_memory() -> int:
    """Bytes of RAM of this machine (0 if unknown)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 0


def _bytes(count: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if count >= size:
            return f"{count / size:.3g} {unit}"
    return f"{count:.0f} bytes"


class SystemConfig(Strict):
    n: int | None = Field(None, ge=2, le=MAX_DISKS, description="number of disks (required "
                          "unless the radii come from a file or the first stage loads a packing)")
    radii: Radii = UniformRadii()
    density: float = Field(1.0, gt=0, description="area density: disk mass rho pi a^2")
    seed: int = Field(0, ge=0)
    aspect: float = Field(1.0, gt=0, description="box aspect ratio Lx / Ly")

    @model_validator(mode="after")
    def _n_of_the_file(self):
        if isinstance(self.radii, FileRadii):
            if self.n is None:
                object.__setattr__(self, "n", self.radii.count)
            elif self.n != self.radii.count:
                raise ValueError(f"n = {self.n} but the radii file {self.radii.path} has "
                                 f"{self.radii.count} radii (leave n out to take the file's)")
        return self

    @field_validator("n")
    @classmethod
    def _fits_in_memory(cls, n):
        if n is None:
            return n
        need, have = n * BYTES_PER_DISK, physical_memory()
        if have and need > have:
            raise ValueError(f"{n} disks need about {_bytes(need)} of memory "
                             f"({BYTES_PER_DISK} bytes per disk); this machine has {_bytes(have)}")
        return n


class ContactConfig(Strict):
    """The contact law: ``law`` names it (laws.py), the other keys are its parameters; a key of
    another law is refused by name. kn, kt, gamma_n, gamma_t are LAMMPS's gran/*/history
    coefficients: for hertz_mindlin every force is multiplied by ``sqrt(R_eff d)``."""

    law_name: str = Field(DEFAULT_LAW, alias="law", description="the contact law: "
                          + ", ".join(f"{name} ({law.summary})" for name, law in LAWS.items()))
    kn: float = Field(1.0, gt=0, description="normal stiffness: f_n = kn d (hooke, force/length) "
                      "or kn sqrt(R_eff) d^(3/2) (hertz_mindlin, force/length^2)")
    kt: float = Field(0.5, ge=0, description="tangential stiffness: f_t = kt s (hooke) or "
                      "kt sqrt(R_eff d) s (hertz_mindlin), s the tangential spring")
    mu: float = Field(1.0, ge=0, description="Coulomb friction: |f_t| <= mu |f_n|")
    gamma_n: float = Field(0.0, ge=0, description="normal viscous damping rate (1/time; "
                           "hertz_mindlin: times sqrt(R_eff d), 1/(time length))")
    gamma_t: float = Field(0.0, ge=0, description="tangential viscous damping rate (1/time; "
                           "hertz_mindlin: times sqrt(R_eff d), 1/(time length))")
    max_overlap: float | None = Field(
        None, gt=0, lt=1, description="hertz_mindlin only: the overlap, as a fraction of the "
        f"touching distance a_i + a_j, that the time-step bound is designed for (default "
        f"{HERTZ_MAX_OVERLAP:g}; a larger overlap in the packing lowers the bound further)")

    @field_validator("law_name")
    @classmethod
    def _known_law(cls, name):
        get_law(name)  # ValueError: "unknown law 'x'; one of: ..."
        return name

    @field_validator(*parameter_owners())
    @classmethod
    def _parameter_of_the_law(cls, value, info):
        name = info.data.get("law_name")
        owners = parameter_owners()[info.field_name]
        if value is not None and name is not None and name not in owners:
            raise ValueError(f"a parameter of law {' or '.join(map(repr, owners))}, not of "
                             f"law {name!r}")
        return value

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # the default law and unset law parameters are left out, so that a Hookean [contact]
        # table dumps (and hashes: Experiment.stage_hashes) as it did before laws had names
        data = handler(self)
        name = data.pop("law_name", data.pop("law", DEFAULT_LAW))
        if name != DEFAULT_LAW:
            data["law"] = name
        for key in parameter_owners():
            if data.get(key) is None:
                data.pop(key, None)
        return data

    def law(self) -> ContactLaw:
        return ContactLaw(self.kn, self.kt, self.mu, self.gamma_n, self.gamma_t,
                          name=self.law_name, max_overlap=self.max_overlap)


class RunConfig(Strict):
    output: str = Field("runs/experiment", description="output directory (relative to the working directory)")
    checkpoint_every_steps: int = Field(20, ge=1, description="in-progress checkpoint every K steps")
    checkpoint_every_seconds: float = Field(60.0, gt=0, description="... or every T seconds")
    threads: int = Field(1, ge=1, description="numba threads (at most the cores this process may "
                         "run on); from 2000 disks on, each run times its first steps on the "
                         "serial and the parallel kernels and keeps the faster")
    resort: bool | str = Field(
        "auto", description="re-sort the disks along space during the path stages (compress, "
        "shear) when they have moved far from the order they were sorted in, for the cache at "
        f"large N: true, false, or auto (from {RESORT_MIN_PARTICLES} disks on). It changes "
        "results only in the order of floating-point sums; files keep the user's order")

    _output = field_validator("output")(output_folder)

    @field_validator("resort", mode="before")
    @classmethod
    def _resort_choice(cls, value):
        if value is not True and value is not False and value != "auto":
            raise ValueError(f"expected true, false or \"auto\", got {_given(value)}")
        return value


class ExperimentBase(Strict):
    system: SystemConfig
    contact: ContactConfig = ContactConfig()
    run: RunConfig = RunConfig()


@cache
def experiment_model() -> type[BaseModel]:
    """The full experiment model over the installed stages (a discriminated union)."""
    params = tuple(stage.params for stage in available_stages().values())
    stage_union = Annotated[Union[params], Field(discriminator="type")] if len(params) > 1 else params[0]
    return create_model("Experiment", __base__=ExperimentBase,
                        stages=(list[stage_union], Field(min_length=1)))


def json_schema() -> dict:
    return experiment_model().model_json_schema()


def _loc(loc: tuple, stage_types: list[str]) -> str:
    """TOML key path of an error location, without pydantic's union tags."""
    out: list[str] = []
    parts = list(loc)
    k = 0
    while k < len(parts):
        part = parts[k]
        if isinstance(part, int):
            out[-1] = f"{out[-1]}[{part}]" if out else f"[{part}]"
            # in a stage list, pydantic inserts the discriminator value next
            if k + 1 < len(parts) and parts[k + 1] in stage_types:
                k += 1
        elif part in RADII_TAGS and out and out[-1] == "radii":
            pass
        else:
            out.append(str(part))
        k += 1
    return ".".join(out) or "(top level)"


_EXPECTED = {"int_type": "an integer", "float_type": "a number", "bool_type": "true or false",
             "string_type": "a string", "list_type": "a list", "dict_type": "a table",
             "model_type": "a table"}


def _given(value) -> str:
    """How a TOML value reads in a message: its type and the value itself."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, float):
        return f"the number {value:g}"
    if isinstance(value, int):
        return f"the integer {value}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def error_message(err: dict, unknown_key: str = "unknown key") -> str:
    """One error as a short sentence: strict-type and non-finite errors say what was given."""
    kind = err["type"]
    if kind == "extra_forbidden":
        return unknown_key
    if kind == "finite_number":
        return f"must be a finite number, got {err.get('input')}"
    if kind in _EXPECTED and "input" in err:
        return f"expected {_EXPECTED[kind]}, got {_given(err['input'])}"
    return err["msg"].removeprefix("Value error, ")


def _format_errors(path: str, exc: ValidationError) -> list[str]:
    types = list(available_stages())
    lines = []
    for err in exc.errors():
        msg = error_message(err)
        radii = bool(err["loc"]) and err["loc"][-1] == "radii"
        if err["type"] == "union_tag_invalid":
            tag = err.get("ctx", {}).get("tag")
            msg = (f"unknown distribution {tag!r}; one of: {', '.join(RADII_TAGS)}" if radii else
                   f"unknown stage type {tag!r}; installed: {', '.join(sorted(types))}")
        if err["type"] == "union_tag_not_found":
            msg = (f"expected a table with key 'distribution' (one of: {', '.join(RADII_TAGS)})"
                   if radii else "missing key 'type' (one of: " + ", ".join(sorted(types)) + ")")
        lines.append(f"{path}: {_loc(err['loc'], types)}: {msg}")
    return lines


# Raised when what a stage records changes for the same parameters (new or redefined series),
# so that checkpoints made before are recomputed instead of skipped as up to date.
RESULTS_VERSION = 2


def least_mass(system) -> float:
    """The mass of the smallest disk the ``[system]`` table can make."""
    return system.density * math.pi * system.radii.least() ** 2


class Experiment:
    """A validated experiment file: ``model`` (pydantic), ``text`` (the TOML), ``path``."""

    def __init__(self, model, text: str, path: str):
        self.model, self.text, self.path = model, text, path

    @property
    def stages(self):
        return self.model.stages

    def stage_hashes(self) -> list[str]:
        """Config hash of each stage: its params, the system and contact law, and the upstream
        hash, and ``RESULTS_VERSION``. Run settings (output, threads, checkpoint intervals) do
        not change results; resort changes only the order of floating-point sums."""
        common = json.dumps({"results_version": RESULTS_VERSION,
                             "system": self.model.system.model_dump(),
                             "contact": self.model.contact.model_dump()}, sort_keys=True)
        hashes: list[str] = []
        for k, stage in enumerate(self.model.stages):
            src = self.source_index(k)
            upstream = hashes[src] if src is not None else ""
            blob = upstream + common + json.dumps(stage.model_dump(), sort_keys=True)
            hashes.append(hashlib.sha256(blob.encode()).hexdigest())
        return hashes

    def source_index(self, k: int) -> int | None:
        """The stage whose end state stage k starts from (None for the first stage)."""
        src = self.model.stages[k].source
        return src if src is not None else (k - 1 if k > 0 else None)


def parse_experiment(text: str, path: str = "<string>") -> Experiment:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{path}: invalid TOML: {exc}"]) from None
    return validate_experiment(data, text, path)


def validate_experiment(data: dict[str, Any], text: str, path: str) -> Experiment:
    base_dir = Path(path).parent if not str(path).startswith("<") else Path.cwd()
    try:
        model = experiment_model().model_validate(data, context={"base_dir": base_dir})
    except ValidationError as exc:
        raise ConfigError(_format_errors(path, exc)) from None
    problems = []
    stages = available_stages()
    first = stages[model.stages[0].type]
    if model.system.n is None and not first.reads_packing:
        raise ConfigError([f"{path}: system.n: required (unless the radii come from a file or "
                           f"the first stage loads a packing)"])
    if model.system.n is not None:
        law = model.contact.law()
        # the stiffest contact of a Hertz-Mindlin law: two of the least disks at max_overlap
        factor = law.model.design_factor(law, [model.system.radii.least()])
        over = overdamping_problem(least_mass(model.system), law, factor)
        if over:
            problems.append(f"{path}: contact.{over[0]}: {over[1]}")
    for k, params in enumerate(model.stages):
        stage = stages[params.type]
        if params.source is not None and params.source >= k:
            problems.append(f"{path}: stages[{k}].source: {params.source} is not an earlier stage "
                            f"(it must be less than {k})")
        elif stage.needs_state and k == 0:
            problems.append(f"{path}: stages[{k}]: stage '{params.type}' needs a state first "
                            f"(put a 'generate' stage before it)")
        if stage.check is not None:
            problems += [f"{path}: stages[{k}].{line}" for line in stage.check(params, model)]
    if problems:
        raise ConfigError(problems)
    return Experiment(model, text, path)


def read_input_file(path: str | Path) -> str:
    """The text of a TOML input file, or a one-line ConfigError naming it."""
    problem = unreadable(path, "TOML file")
    if problem:
        raise ConfigError([f"{path}: {problem}"])
    try:
        return Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError([f"{path}: cannot read: {exc.__class__.__name__}"]) from None


def load_experiment(path: str | Path) -> Experiment:
    return parse_experiment(read_input_file(path), str(path))
