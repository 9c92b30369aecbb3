"""The stage loop of ``granmod run``: hash skip, resume, checkpoints.

For each stage ``k`` of the experiment, in order::

    final   = <output>/<k>-<type>.h5          partial = <output>/<k>-<type>.partial.h5
    if final exists with this stage's config hash (and not --force): skip it
    else:
        state  = the previous stage's final state (loaded only when needed)
        resume = partial, if it exists with the same hash   (crash recovery)
        result = stage.run(state, params, ctx)             (ctx saves partial every K steps / T s)
        write final atomically, then delete partial
    stop after --until

A stage's hash covers its params, [system], [contact] and the upstream hash, so changing one
stage reruns it and the ones after it, nothing before.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import __version__
from .checkpoint import (load_checkpoint, read_attrs, save_checkpoint, snapshot_from_dict,  # noqa: F401
                         with_snapshots)
from .config import Experiment
from .errors import CheckpointError, InputError, StageInterrupted, Terminated
from .files import deferred_signals, folder_lock, stale_temporaries, write_problem
from .progress import Reporter
from .stages import StageResult, get_stage
from .state import State


@dataclass
class PipelineContext:
    """The ``stages.StageContext`` of ``run_experiment``: checkpoints to the stage's partial file
    on the experiment's schedule, progress and messages to the reporter."""

    experiment: Experiment
    index: int
    config_hash: str
    partial_path: Path
    reporter: Reporter
    threads: int = 1
    resume: Any = None  # the loaded partial checkpoint (Checkpoint) when resuming
    stage_name: str = ""
    output_dir: Path = Path(".")
    previous_paths: list[Path] = field(default_factory=list)  # final checkpoints of earlier stages
    source_path: Path | None = None  # the checkpoint whose end state this stage starts from
    _last_save: float = field(default_factory=time.monotonic)
    _saved_step: int = 0
    last_step: int = 0  # the last step reported (for the message of an interrupt)

    @property
    def law(self):
        return self.experiment.model.contact.law()

    @property
    def resort(self):
        """[run] resort: whether the path stages re-sort the disks along space (relabel.py)."""
        return self.experiment.model.run.resort

    @property
    def system(self):
        return self.experiment.model.system

    @property
    def experiment_path(self) -> str:
        return str(self.experiment.path)

    def report(self, completed: int, total: int | None, **info: float):
        self.last_step = completed
        self.reporter.progress(completed, total, info)

    def message(self, text: str):
        self.reporter.message(text)

    def maybe_checkpoint(self, step: int, make_result, progress: dict):
        """Write the in-progress checkpoint every K steps or T seconds (the [run] settings)."""
        run = self.experiment.model.run
        now = time.monotonic()
        if (step - self._saved_step >= run.checkpoint_every_steps
                or now - self._last_save >= run.checkpoint_every_seconds):
            result: StageResult = make_result()
            save_checkpoint(self.partial_path, result.state, self.law, stage=self.stage_name,
                            stage_index=self.index, config_hash=self.config_hash,
                            experiment_toml=self.experiment.text, params=self._params_dict(),
                            series=result.series,
                            analysis=with_snapshots(result.analysis, result.snapshots),
                            complete=False, progress=progress)
            self._last_save, self._saved_step = now, step

    def _params_dict(self):
        return self.experiment.stages[self.index].model_dump(mode="json")


def stage_paths(output: Path, index: int, stage_type: str) -> tuple[Path, Path]:
    return output / f"{index}-{stage_type}.h5", output / f"{index}-{stage_type}.partial.h5"


def _matches(path: Path, config_hash: str, complete: bool) -> bool:
    if not path.exists():
        return False
    try:
        attrs = read_attrs(path)
    except CheckpointError:
        return False  # a stale or foreign file is rerun over (atomically), never trusted
    if not complete and attrs.get("granmod_version") != __version__:
        return False  # the loop state of an in-progress stage is this version's own
    return attrs.get("config_hash") == config_hash and bool(attrs.get("complete")) == complete


def run_experiment(exp: Experiment, reporter: Reporter | None = None, force: bool = False,
                   until: str | None = None, output: str | Path | None = None,
                   threads: int | None = None) -> list[Path]:
    """Run (or skip, or resume) every stage; returns the final checkpoint paths.

    One run per output folder at a time (``files.folder_lock``). Temporary files of dead
    writers and in-progress files of finished stages are removed; a damaged checkpoint is moved
    aside and its stage recomputed. SIGINT/SIGTERM inside a stage become ``StageInterrupted``
    (the in-progress checkpoint stays, for the rerun to resume).
    """
    reporter = reporter or Reporter()
    out_dir = output_folder(exp, output)
    _make_folder(out_dir)
    with folder_lock(out_dir, on_takeover=reporter.message):
        for tmp in stale_temporaries(out_dir):
            tmp.unlink(missing_ok=True)
        paths = _run_stages(exp, reporter, force, until, out_dir, threads)
    reporter.close()
    return paths


def output_folder(exp: Experiment, output: str | Path | None = None) -> Path:
    """The folder ``run_experiment`` writes to: ``output`` (the --output option) if given, else
    the experiment's [run] output. The CLI keeps its run log there."""
    if output is not None and not str(output).strip():
        raise InputError("--output: must name a folder (an empty output would write into the "
                         "working directory)")
    return Path(output if output is not None else exp.model.run.output)


def _make_folder(out_dir: Path):
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"output {out_dir}: is a file, not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"output {out_dir}: cannot make the folder: {write_problem(exc)}") from None


def _set_aside(path: Path, reason: str, reporter: Reporter) -> None:
    """Move a damaged or unreadable file out of the way (never delete it) and say so."""
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
    target = path.with_name(f"{path.stem}.damaged-{stamp}{path.suffix}")
    os.replace(path, target)
    reporter.message(f"moved {path} aside to {target.name} ({reason}); recomputing its stage")


def _verified_final(final: Path, config_hash: str, reporter: Reporter):
    """The final checkpoint, loaded and verified, if it is up to date; None (having moved a
    damaged file aside) otherwise."""
    if not _matches(final, config_hash, complete=True):
        if final.exists() and not _is_checkpoint(final):
            _set_aside(final, "not a readable granmod checkpoint", reporter)
        return None
    try:
        return load_checkpoint(final)
    except CheckpointError as exc:
        _set_aside(final, str(exc).removeprefix(f"{final}: "), reporter)
        return None


def _is_checkpoint(path: Path) -> bool:
    try:
        read_attrs(path)
        return True
    except CheckpointError:
        return False


def _run_stages(exp, reporter, force, until, out_dir, threads) -> list[Path]:
    hashes = exp.stage_hashes()
    n_threads = threads or exp.model.run.threads
    paths: list[Path] = []
    loaded: dict[int, object] = {}  # verified final checkpoints of this run, by stage
    state: State | None = None
    stop_index = _until_index(exp, until)
    helper_checked = False
    for k, params in enumerate(exp.stages):
        stage = get_stage(params.type)
        final, partial = stage_paths(out_dir, k, params.type)
        paths.append(final)
        ck = None if force else _verified_final(final, hashes[k], reporter)
        if ck is not None:
            loaded[k] = ck
            partial.unlink(missing_ok=True)  # left by an interrupt after the final was written
            reporter.stage_skip(k, params.type, final)
            state = None
        else:
            src = exp.source_index(k)
            if stage.needs_state and (state is None or src != k - 1):
                source = loaded.get(src) or load_checkpoint(paths[src])
                state = source.state
            resume = None
            if not force and _matches(partial, hashes[k], complete=False):
                try:
                    resume = load_checkpoint(partial)
                except CheckpointError as exc:
                    _set_aside(partial, str(exc).removeprefix(f"{partial}: "), reporter)
            if resume is not None:
                reporter.stage_resume(k, params.type, int(resume.progress.get("step", 0)))
            ctx = PipelineContext(exp, k, hashes[k], partial, reporter, n_threads, resume,
                                  params.type, out_dir, paths[:k],
                                  paths[src] if src is not None else None)
            if not helper_checked:  # the first stage to run: FIRE's kernel may compile ahead
                helper_checked = True
                if any(get_stage(p.type).relaxes for p in exp.stages[k:]):
                    from . import precompile
                    from .simulation import PARALLEL_MIN_PARTICLES

                    n = exp.model.system.n
                    precompile.start(ctx.law, parallel=n_threads > 1 and (
                        n is None or n >= PARALLEL_MIN_PARTICLES),
                        imports=[m for p in exp.stages[k:] for m in get_stage(p.type).imports])
            reporter.stage_start(k, params.type, None)
            t0 = time.perf_counter()
            try:
                result = stage.run(state.copy() if state is not None else None, params, ctx)
            except KeyboardInterrupt as exc:
                raise StageInterrupted(k, params.type, ctx.last_step,
                                       isinstance(exc, Terminated)) from None
            seconds = time.perf_counter() - t0
            with deferred_signals():  # the final file and the partial's removal are one step
                save_checkpoint(final, result.state, ctx.law, stage=params.type, stage_index=k,
                                config_hash=hashes[k], experiment_toml=exp.text,
                                params=params.model_dump(mode="json"), series=result.series,
                                analysis=with_snapshots(result.analysis, result.snapshots),
                                complete=True, progress={"wall_seconds": seconds})
                partial.unlink(missing_ok=True)
            reporter.stage_done(k, params.type, final, seconds)
            state = result.state
        if stop_index is not None and k >= stop_index:
            break
    return paths


def _until_index(exp: Experiment, until: str | None) -> int | None:
    if until is None:
        return None
    types = [s.type for s in exp.stages]
    if until.isdigit() and int(until) < len(types):
        return int(until)
    if until in types:
        return types.index(until)
    raise InputError(f"--until {until}: no such stage in {exp.path} "
                     f"(stages: {', '.join(f'{k}:{t}' for k, t in enumerate(types))})")
