"""``granmod run | validate | schema | stages | inspect``."""

from __future__ import annotations

import dataclasses
import json
import shlex
import time
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from .. import __version__
from ..errors import InputError, SimulationError, StageInterrupted
from ..progress import (RUN_LOG, LineReporter, Reporter, RunLog, StageClock, Tally, Tee, clock,
                        info_text, run_header)
from .app import app, console, err_console, handle_errors, is_tty


def _print(text: str):
    console.print(text, markup=False, highlight=False, soft_wrap=True)


class RichReporter(LineReporter):
    """A rich progress bar per stage: steps done (of the total when known), elapsed time, ETA
    when the total is known, and the stage's own numbers."""

    def __init__(self):
        super().__init__(echo=_print)
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                            TextColumn("{task.fields[steps]}"), TimeElapsedColumn(),
                            TextColumn("{task.fields[eta]}"), TextColumn("{task.fields[obs]}"),
                            console=console, transient=False)
        self.task = None
        self.completed = 0
        self.bar.start()

    def stage_start(self, index, name, total):
        self.name = f"{index}-{name}"
        self.clock = StageClock(self.now)
        self.completed = 0
        self.task = self.bar.add_task(self.name, total=total, steps="", eta="", obs="")

    def progress(self, completed, total, info):
        eta = self.clock.eta(completed, total)
        self.completed = completed
        steps = f"{completed}/{total}" if total else f"step {completed}"
        self.bar.update(self.task, completed=completed, total=total, steps=steps,
                        eta=f"ETA {clock(eta)}" if eta is not None else "", obs=info_text(info))

    def stage_done(self, index, name, path, seconds):
        if self.task is not None:
            done = max(self.completed, 1)  # a full bar, also for a stage without a total
            self.bar.update(self.task, completed=done, total=done, eta="",
                            obs=f"done in {seconds:.1f} s")
        _print(f"[{index}-{name}] -> {path}")

    def close(self):
        self.bar.stop()


class QuietReporter(Reporter):
    pass


def _command_line(experiment, force, until, output, threads, quiet) -> str:
    """The ``granmod run`` command as it would be typed (for the run log's header)."""
    args = ["granmod", "run", str(experiment)]
    args += ["--force"] * force + ["--quiet"] * quiet
    for option, value in (("--until", until), ("--output", output), ("--threads", threads)):
        if value is not None:
            args += [option, str(value)]
    return shlex.join(args)


def _failure(exc: BaseException) -> str:
    if isinstance(exc, (InputError, SimulationError, StageInterrupted)):
        return str(exc)
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    return f"{type(exc).__name__}: {exc}"


def _summary(tally: Tally, seconds: float, out_dir: Path, stopped_after: str | None) -> str:
    """The last line of a run: what it did, in how long, and where the results are."""
    wall = f"{seconds:.1f} s" if seconds < 60 else clock(seconds)
    until = f", stopped after {stopped_after} (--until)" if stopped_after else ""
    return (f"done in {wall}: {tally.text()}{until}; results in {out_dir}/ "
            f"(log: {out_dir / RUN_LOG})")


@app.command()
@handle_errors
def run(
    experiment: Annotated[Path, typer.Argument(help="experiment TOML file")],
    force: Annotated[bool, typer.Option("--force", help="rerun every stage, ignoring checkpoints")] = False,
    until: Annotated[Optional[str], typer.Option(
        "--until", metavar="<stage>", help="stop after this stage (type or index)")] = None,
    output: Annotated[Optional[str], typer.Option(
        "--output", "-o", metavar="<dir>", help="output folder instead of [run] output")] = None,
    threads: Annotated[Optional[int], typer.Option(
        "--threads", min=1, metavar="<n>", help="threads instead of [run] threads")] = None,
    quiet: Annotated[bool, typer.Option(
        "--quiet", "-q", help="no progress output (run.log is still written)")] = False,
):
    """Run an experiment: every stage in order, skipping those whose checkpoint is up to date
    and resuming interrupted ones. Progress lines also go to run.log in the output folder; the
    last line says what ran, how long it took and where the results are."""
    from ..config import load_experiment
    from ..pipeline import output_folder, run_experiment

    exp = load_experiment(experiment)
    out_dir = output_folder(exp, output)
    log = RunLog(out_dir / RUN_LOG,
                 run_header(_command_line(experiment, force, until, output, threads, quiet),
                            experiment, __version__),
                 warn=lambda text: err_console.print(text, markup=False))
    screen = QuietReporter() if quiet else (RichReporter() if is_tty() else LineReporter())
    tally = Tally()
    t0 = time.perf_counter()
    try:
        try:
            paths = run_experiment(exp, Tee(screen, log.reporter(), tally), force=force,
                                   until=until, output=output, threads=threads)
        finally:
            screen.close()
    except BaseException as exc:
        for line in _failure(exc).splitlines():
            log.write_if_open(f"error: {line}")
        log.close()
        raise
    stopped = None
    if len(paths) < len(exp.stages):
        stopped = paths[-1].stem
    summary = _summary(tally, time.perf_counter() - t0, out_dir, stopped)
    log.write(summary)
    log.close()
    if not quiet:
        _print(summary)


@app.command()
@handle_errors
def validate(experiment: Annotated[Path, typer.Argument(help="experiment or sweep TOML file")]):
    """Validate an experiment file, or a sweep file and every member it makes, without running
    anything. An invalid member is one line naming it and its problems; exit code 2."""
    from ..config import load_experiment, read_input_file

    try:
        data = tomllib.loads(read_input_file(experiment))
    except tomllib.TOMLDecodeError:
        data = {}  # load_experiment says where the TOML is broken
    if "base" in data:  # only a sweep file names a base: an experiment needs no sweep code
        from ..sweep.model import is_sweep_text

        if is_sweep_text(data):
            _validate_sweep(experiment)
            return
    exp = load_experiment(experiment)
    _print(f"{experiment}: valid ({_count(len(exp.stages), 'stage')}: "
           f"{', '.join(s.type for s in exp.stages)})")


def _validate_sweep(path: Path):
    from ..sweep import load_sweep

    sw = load_sweep(path)  # problems of the sweep file itself: ConfigError, one line each
    for member in sw.invalid:
        prefix = f"{path} member {member.name}: "
        problems = "; ".join(line.removeprefix(prefix) for line in member.errors)
        err_console.print(f"error: {prefix}{problems}", markup=False, soft_wrap=True)
    n, ok = len(sw.members), len(sw.valid)
    points, seeds = len(sw.points), len({m.seed for m in sw.members})
    valid = f"{ok} of {n} members valid" if sw.invalid else f"{n} members valid"
    _print(f"{path}: sweep of {sw.base_path}: {_count(points, 'parameter point')} x "
           f"{_count(seeds, 'seed')}; {valid}")
    if sw.invalid:
        raise typer.Exit(2)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


@app.command()
def schema():
    """Print the JSON Schema of experiment files (for editor completion)."""
    from ..config import json_schema

    typer.echo(json.dumps(json_schema(), indent=2))


def _type_name(annotation) -> str:
    """A parameter's type as written in Python: float, int | None, list[str]."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Literal:
        return " | ".join(sorted({type(a).__name__ for a in args}))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in args)
    if origin is not None:
        name = getattr(origin, "__name__", str(origin))
        return f"{name}[{', '.join(_type_name(a) for a in args)}]"
    if annotation is type(None):
        return "None"
    return getattr(annotation, "__name__", str(annotation))


def _choices(annotation) -> list | None:
    """The allowed values of a Literal (or of a list of Literals), else None."""
    if typing.get_origin(annotation) is typing.Literal:
        return list(typing.get_args(annotation))
    for arg in typing.get_args(annotation):
        found = _choices(arg)
        if found is not None:
            return found
    return None


def _constraints(field) -> dict:
    out = {}
    for item in field.metadata:
        if dataclasses.is_dataclass(item):
            out.update({f.name: getattr(item, f.name) for f in dataclasses.fields(item)})
    return out


def stage_parameters(stage) -> dict:
    """A stage's parameters (without the discriminator ``type``): type, default, description,
    and, where the model has them, the allowed values and bounds."""
    params = {}
    for key, field in stage.params.model_fields.items():
        if key == "type":
            continue
        required = field.is_required()
        default = None if required else field.get_default(call_default_factory=True)
        if hasattr(default, "model_dump"):  # a table of settings: its own defaults
            default = default.model_dump(mode="json")
        entry = {"type": _type_name(field.annotation), "required": required,
                 "default": default, "description": field.description}
        choices = _choices(field.annotation)
        if choices is not None:
            entry["choices"] = choices
        constraints = _constraints(field)
        if constraints:
            entry["constraints"] = constraints
        params[key] = entry
    return params


@app.command()
def stages(as_json: Annotated[bool, typer.Option(
        "--json", help="one JSON object: every stage's parameters with type, default and "
                       "description")] = False):
    """List the installed stages with their parameters."""
    from ..stages import available_stages

    if as_json:
        typer.echo(json.dumps({name: {"description": stage.description,
                                      "parameters": stage_parameters(stage)}
                               for name, stage in available_stages().items()}, indent=2))
        return
    table = Table(title="granmod stages")
    table.add_column("type")
    table.add_column("description")
    table.add_column("parameters (default)")
    for name, stage in available_stages().items():
        fields = [f"{k}={v.get_default(call_default_factory=True)!r}" if not v.is_required()
                  else f"{k} (required)"
                  for k, v in stage.params.model_fields.items() if k != "type"]
        table.add_row(name, stage.description, ", ".join(fields))
    console.print(table)


@app.command()
@handle_errors
def inspect(
    checkpoint: Annotated[Path, typer.Argument(help="granmod checkpoint (.h5)")],
    as_json: Annotated[bool, typer.Option("--json", help="print JSON for scripts")] = False,
):
    """Show the state and provenance of a checkpoint."""
    from ..checkpoint import checkpoint_summary

    info = checkpoint_summary(checkpoint)
    if as_json:
        typer.echo(json.dumps(info, default=str))
        return
    table = Table(title=str(checkpoint))
    table.add_column("quantity")
    table.add_column("value")
    for key, value in info.items():
        text = f"{value:.6g}" if isinstance(value, float) else (", ".join(value) if isinstance(value, list) else str(value))
        table.add_row(key, text)
    console.print(table)
