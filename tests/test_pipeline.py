"""The stage loop: hash skip, rerun from the changed stage on, --force, and kill-and-resume.

The resume test kills a real ``granmod run`` process with SIGKILL as soon as its in-progress
checkpoint ``<k>-<type>.partial.h5`` appears, runs the same command again, and compares the
result bit for bit with an uninterrupted run: every dataset of /state, /contacts and /series.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import GENERATE, assert_same_datasets, write_experiment

from granular_cli.checkpoint import load_checkpoint, read_attrs
from granular_cli.config import load_experiment
from granular_cli.pipeline import run_experiment

FILES = ("0-generate.h5", "1-compress.h5", "2-shear.h5")


def stages(eps_v=-0.004, gamma=0.004):
    return [GENERATE,
            {"type": "compress", "eps_v": eps_v, "d_eps": 0.002},
            {"type": "shear", "gamma": gamma, "d_gamma": 0.002}]


def fingerprint(out: Path) -> dict:
    """Per checkpoint: inode and mtime (a rewrite renames a new file over it), created, hash."""
    fp = {}
    for name in FILES:
        st = (out / name).stat()
        attrs = read_attrs(out / name)
        fp[name] = (st.st_ino, st.st_mtime_ns, attrs["created"], attrs["config_hash"])
    return fp


def rewritten(before: dict, after: dict) -> list[str]:
    return [name for name in FILES if before[name][:2] != after[name][:2]]


def test_rerun_skips_every_stage_and_touches_nothing(cli, tmp_path):
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, stages())
    assert cli("run", exp, "-q").exit_code == 0
    before = fingerprint(out)
    bytes_before = {name: (out / name).read_bytes() for name in FILES}
    result = cli("run", exp)
    assert result.exit_code == 0, result.output
    for k, name in enumerate(FILES):
        assert f"[{k}-{name[2:-3]}] skipped: {out / name} is up to date" in result.stdout
    assert "running" not in result.stdout
    assert fingerprint(out) == before
    assert {name: (out / name).read_bytes() for name in FILES} == bytes_before


def test_run_settings_do_not_rerun(cli, tmp_path):
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, stages())
    assert cli("run", exp, "-q").exit_code == 0
    before = fingerprint(out)
    write_experiment(exp, out, stages(), run={"checkpoint_every_steps": 1, "threads": 2})
    result = cli("run", exp, "--threads", "1")
    assert result.exit_code == 0, result.output
    assert result.stdout.count("skipped") == 3
    assert fingerprint(out) == before


@pytest.mark.parametrize("changed, kw, first_rerun", [
    ("compress", {"eps_v": -0.006}, 1),
    ("shear", {"gamma": 0.006}, 2),
])
def test_changing_stage_k_reruns_k_and_after_nothing_before(cli, tmp_path, changed, kw, first_rerun):
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, stages())
    assert cli("run", exp, "-q").exit_code == 0
    before = fingerprint(out)
    write_experiment(exp, out, stages(**kw))
    result = cli("run", exp)
    assert result.exit_code == 0, result.output
    after = fingerprint(out)
    assert rewritten(before, after) == list(FILES[first_rerun:])
    for k, name in enumerate(FILES):
        stage = name[2:-3]
        if k < first_rerun:
            assert f"[{k}-{stage}] skipped" in result.stdout
            assert after[name] == before[name]  # same file, same created, same hash
        else:
            assert f"[{k}-{stage}] running" in result.stdout
            assert after[name][3] != before[name][3]  # a new config hash
    # the rerun stage really used the new parameters
    ck = load_checkpoint(out / FILES[first_rerun])
    key = "eps_v" if changed == "compress" else "gamma"
    assert ck.series[key][-1] == pytest.approx(list(kw.values())[0], abs=1e-12)
    # and the shear stage started from the new compress state
    if changed == "compress":
        shear = load_checkpoint(out / "2-shear.h5")
        assert shear.series["eps_v"][0] == pytest.approx(-0.006, abs=1e-12)


def test_changing_the_contact_law_reruns_everything(cli, tmp_path):
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, stages())
    assert cli("run", exp, "-q").exit_code == 0
    before = fingerprint(out)
    write_experiment(exp, out, stages(), mu=0.5)
    assert cli("run", exp, "-q").exit_code == 0
    assert rewritten(before, fingerprint(out)) == list(FILES)


def test_force_reruns_all_and_reproduces_the_same_state(cli, tmp_path):
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, stages())
    assert cli("run", exp, "-q").exit_code == 0
    before = fingerprint(out)
    saved = tmp_path / "saved"
    shutil.copytree(out, saved)
    result = cli("run", exp, "--force")
    assert result.exit_code == 0, result.output
    assert "skipped" not in result.stdout
    assert rewritten(before, fingerprint(out)) == list(FILES)
    for name in FILES:  # deterministic: the rerun gives the same bits
        assert_same_datasets(saved / name, out / name)
        assert read_attrs(out / name)["config_hash"] == before[name][3]


def test_damaged_final_checkpoint_is_rerun_not_trusted(cli, tmp_path):
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, stages())
    assert cli("run", exp, "-q").exit_code == 0
    saved = tmp_path / "saved"
    shutil.copytree(out, saved)
    data = (out / "1-compress.h5").read_bytes()
    (out / "1-compress.h5").write_bytes(data[: len(data) // 3])
    result = cli("run", exp)
    assert result.exit_code == 0, result.output
    assert "[0-generate] skipped" in result.stdout and "[1-compress] running" in result.stdout
    assert_same_datasets(saved / "1-compress.h5", out / "1-compress.h5")


def test_stale_partial_of_another_config_is_ignored_and_removed(cli, tmp_path):
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, stages())
    assert cli("run", exp, "-q", "--until", "generate").exit_code == 0
    # an in-progress checkpoint under the compress name, but with another stage's hash
    shutil.copy(out / "0-generate.h5", out / "1-compress.partial.h5")
    result = cli("run", exp)
    assert result.exit_code == 0, result.output
    assert "resuming" not in result.stdout
    assert not (out / "1-compress.partial.h5").exists()
    reference = tmp_path / "reference"
    assert cli("run", exp, "-q", "-o", reference).exit_code == 0
    for name in FILES:
        assert_same_datasets(reference / name, out / name)


def test_run_experiment_returns_the_final_paths(tmp_path):
    out = tmp_path / "out"
    exp = load_experiment(write_experiment(tmp_path / "exp.toml", out, stages()))
    paths = run_experiment(exp)
    assert paths == [out / name for name in FILES]
    assert run_experiment(exp, until="compress") == [out / name for name in FILES[:2]]


# -- kill and resume ------------------------------------------------------------------------------

def _command(exp: Path, *extra) -> list[str]:
    return [sys.executable, "-m", "granular_cli.cli.main", "run", str(exp), *extra]


def _env():
    return {**os.environ, "COLUMNS": "200", "PYTHONUNBUFFERED": "1"}


def _kill_when_partial_appears(exp: Path, partial: Path, final: Path, timeout: float = 300.0) -> str:
    """Start ``granmod run``, SIGKILL it the moment ``partial`` exists; returns its output."""
    proc = subprocess.Popen(_command(exp), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env=_env())
    try:
        deadline = time.monotonic() + timeout
        while not partial.exists():
            if proc.poll() is not None:
                pytest.fail(f"granmod run ended (code {proc.returncode}) before {partial.name} "
                            f"appeared:\n{proc.stdout.read().decode()}")
            if time.monotonic() > deadline:
                pytest.fail(f"{partial.name} did not appear within {timeout} s")
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
        output = proc.communicate(timeout=60)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert partial.exists()
    assert not final.exists(), "the stage finished before the kill: make it longer"
    return output


# Frictional (mu = 1) quasi-static stages long enough to be caught mid-way, with an in-progress
# checkpoint after every step.
KILL_CASES = {
    "compress": [GENERATE,
                 {"type": "compress", "eps_v": -0.04, "d_eps": 0.0005},
                 {"type": "shear", "gamma": 0.004, "d_gamma": 0.002}],
    "shear": [GENERATE,
              {"type": "compress", "eps_v": -0.004, "d_eps": 0.002},
              {"type": "shear", "gamma": 0.04, "d_gamma": 0.0005, "snapshot_every": 10}],
}


@pytest.mark.parametrize("killed", ["compress", "shear"])
def test_kill_and_resume_is_bitwise_identical(tmp_path, killed):
    out, reference = tmp_path / "out", tmp_path / "reference"
    exp = write_experiment(tmp_path / "exp.toml", out, KILL_CASES[killed], n=60, seed=4, mu=1.0,
                           run={"checkpoint_every_steps": 1})
    k = 1 if killed == "compress" else 2
    partial, final = out / f"{k}-{killed}.partial.h5", out / f"{k}-{killed}.h5"

    _kill_when_partial_appears(exp, partial, final)
    step_at_kill = int(load_checkpoint(partial).progress["step"])
    assert step_at_kill >= 1
    assert not read_attrs(partial)["complete"]

    resumed = subprocess.run(_command(exp), capture_output=True, text=True, timeout=600, env=_env())
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "Traceback" not in resumed.stderr
    for j in range(k):
        assert f"[{j}-{FILES[j][2:-3]}] skipped" in resumed.stdout
    assert f"[{k}-{killed}] resuming from the in-progress checkpoint at step" in resumed.stdout
    assert not partial.exists() and final.exists()

    uninterrupted = subprocess.run(_command(exp, "--output", str(reference)), capture_output=True,
                                   text=True, timeout=600, env=_env())
    assert uninterrupted.returncode == 0, uninterrupted.stdout + uninterrupted.stderr
    assert "resuming" not in uninterrupted.stdout

    for name in FILES:
        assert_same_datasets(reference / name, out / name)
    # the series really cover the whole path, and the analysis (snapshots) agrees too
    ck = load_checkpoint(final)
    steps = 80  # 0.04 / 0.0005
    assert len(ck.series["eps_v"]) == steps + 1
    assert ck.law.mu == 1.0
    if killed == "shear":
        assert_same_datasets(reference / final.name, final, groups=("analysis",))
        assert len(ck.analysis["snapshots"]) == steps // 10
