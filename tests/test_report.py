"""``granmod report``: figures, report.md with the claims table and missing results, ensembles.

The runs are tiny (N = 60 frictionless-jammed bidisperse disks, a compression to eps_v = -0.02
and a shear from it, each probed), so every claim that needs -eps_v >= 0.04 is "not measured" and
the paper's branches at -0.04 and -0.09 are listed as missing: that is the partial-results case.
The claims themselves are tested on hand-made data in test_claims.py.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import GENERATE, experiment_toml

from granular_cli.config import parse_experiment
from granular_cli.pipeline import run_experiment
from granular_cli.report import FIGURES, build_report, find_members, load_runs, write_report
from granular_cli.report.measure import branch_of, collect

PROBE = {"type": "probe", "methods": ["fabric", "incremental", "hessian"]}
STAGES = [GENERATE,
          {"type": "compress", "eps_v": -0.02, "d_eps": 0.005, "snapshot_every": 2},
          PROBE,
          {"type": "shear", "source": 1, "gamma": 0.03, "d_gamma": 0.005, "snapshot_every": 2},
          PROBE]
CLAIM_ROWS = ("| 1 |", "| 2a |", "| 2b |", "| 2c |", "| 2d |", "| 3a |", "| 3b |", "| 4 |",
              "| 5a |", "| 6a |", "| 6b |", "| 6c |", "| 7 |")


def run_tiny(out, seed):
    exp = parse_experiment(experiment_toml(out, STAGES, n=60, seed=seed))
    run_experiment(exp, output=out)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A single run folder and an ensemble folder of two members with different seeds."""
    base = tmp_path_factory.mktemp("report")
    single = run_tiny(base / "single", seed=1)
    ensemble = base / "ensemble"
    run_tiny(ensemble / "seed1", seed=1)
    run_tiny(ensemble / "seed2", seed=2)
    return single, ensemble


def test_single_run_writes_figures_and_report(runs, tmp_path):
    single, _ = runs
    out = tmp_path / "rep"
    written = write_report(single, out)
    for name in FIGURES:
        if name == "fig_full_tensor":  # a simple-shear path only (test_report_full_tensor.py)
            assert not (out / f"{name}.png").exists()
            continue
        for ext in ("png", "pdf"):
            path = out / f"{name}.{ext}"
            assert path in written and path.stat().st_size > 1000
        assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"
    assert not list(out.glob(".*.tmp"))  # every file went through its atomic rename
    text = (out / "report.md").read_text()
    for row in CLAIM_ROWS:
        assert row in text, row
    # the claims needing -eps_v >= 0.04 cannot be measured on a compression to -0.02
    assert "not measured: the compression reaches -eps_v = 0.02 < 0.04" in text
    missing = text.split("## Missing results")[1].split("## Figures")[0]
    assert "the compression to eps_v = -0.04 (it reaches -eps_v = 0.02)" in missing
    assert "the shear at eps_v = -0.09: its curves in Figs. 3-5 are missing" in missing
    assert "the shear at eps_v = -0.04" in missing
    assert "## Stage wall times" in text and "| 3 | shear |" in text
    # the -0.02 shear is measured: claim 5 has numbers, not "not measured"
    row5 = next(line for line in text.splitlines() if line.startswith("| 5a |"))
    assert "initial slope" in row5 and "not measured" not in row5
    # every caption names the definitions it shows: method 1 with l and |l|, the loading test
    figures = text.split("## Figures")[1].split("## Notes on the data")[0]
    for name in ("fig2_compression_moduli", "fig4_shear_moduli", "fig5_anisotropy"):
        caption = figures.split(f"### {name}")[1].split("###")[0]
        assert "the paper's l" in caption and "|l|" in caption, name
        assert "loading test" in caption, name
    assert "A' = -dP/dgamma" in figures.split("### fig5_anisotropy")[1]
    # the claims table has a definition column, one row per definition
    assert "| definition |" in text and "| 1 | G/E close to (1 + kt/kn)/2 for -eps_v >= 0.04 " \
        "| M2 central |" in text
    assert "## The factor 7, step by step" in text


def test_figures_are_drawn_without_pyplot(runs, tmp_path):
    """Library code draws on Agg canvases: no pyplot, no backend switch."""
    single, _ = runs
    code = ("import sys, matplotlib; backend = dict.__getitem__(matplotlib.rcParams, 'backend'); "
            "from granular_cli.report import write_report; "
            f"write_report({str(single)!r}, {str(tmp_path / 'r')!r}); "
            "print('matplotlib.pyplot' in sys.modules, "
            "dict.__getitem__(matplotlib.rcParams, 'backend') == backend)")
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]  # no pyplot, backend untouched


def test_partial_run_lists_the_stages_not_run(runs, tmp_path):
    """Without the shear and its probe the report still draws Fig. 2 and says what is missing."""
    single, _ = runs
    part = tmp_path / "partial"
    part.mkdir()
    for name in ("0-generate.h5", "1-compress.h5", "2-probe.h5"):
        shutil.copy(single / name, part / name)
    written = write_report(part)
    names = {p.name for p in written}
    assert "fig2_compression_moduli.png" in names
    assert "fig3_shear_stress.png" not in names  # no shear: nothing to draw
    text = (part / "report" / "report.md").read_text()
    assert "stage 3 (shear) has not run yet (no checkpoint)" in text
    assert "stage 4 (probe) has not run yet (no checkpoint)" in text
    assert "Not drawn (no data): fig3_shear_stress" in text
    rep = build_report(part)
    assert rep.runs.shear_keys() == []
    assert {r.key: r.verdict for r in rep.claims}["tau"] == "not measured"


def test_ensemble_mean_and_sem_equal_numpys(runs, tmp_path):
    _, ensemble = runs
    members, kind = find_members(ensemble)
    assert kind == "ensemble" and [m.name for m in members] == ["seed1", "seed2"]
    loaded = load_runs(ensemble)
    got = collect(loaded, branch_of("compression"),
                  lambda b, r: {"P": b.series["P"], "z": b.series["z"]})
    for key in ("P", "z"):
        series = [r.compression.series[key] for r in loaded.runs]
        assert len(series[0]) == len(series[1])  # same protocol, same strain steps
        stack = np.stack(series)
        mean, sem = got[key]
        np.testing.assert_allclose(mean, stack.mean(axis=0), rtol=1e-12, atol=0)
        # two members: SEM = std(ddof=1)/sqrt(2), round-off only
        np.testing.assert_allclose(sem, stack.std(axis=0, ddof=1) / np.sqrt(2), rtol=1e-12,
                                   atol=1e-18)
    assert np.any(got["P"][1] > 0)  # different seeds: real error bars
    write_report(ensemble, tmp_path / "rep")
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "ensemble of 2 runs: seed1, seed2" in text
    assert "SEM over 2 members" in text


def test_cli_report_and_claims_doc(cli, runs, tmp_path):
    single, _ = runs
    out, doc = tmp_path / "out", tmp_path / "docs" / "claims.md"
    result = cli("report", single, "--out", out, "--claims-doc", doc)
    assert result.exit_code == 0, result.output
    assert f"wrote {out / 'report.md'}" in result.stdout
    assert f"wrote {doc}" in result.stdout
    text = doc.read_text()
    assert text.startswith("# The paper's claims against granmod's measurements")
    assert f"granmod report {single} --out {out} --claims-doc {doc}" in text
    for row in CLAIM_ROWS:
        assert row in text


def test_cli_report_help(cli):
    result = cli("report", "--help")
    assert result.exit_code == 0
    assert "--claims-doc" in result.stdout and "--out" in result.stdout


def a_file(folder):
    path = folder / "a.h5"
    path.write_text("not a folder")
    return path


def non_checkpoints(folder):
    """A folder whose files are named like checkpoints but are not HDF5."""
    target = folder / "junk"
    target.mkdir()
    (target / "0-generate.h5").write_text("not HDF5")
    (target / "1-compress.h5").write_bytes(b"\x00" * 64)
    return target


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "nowhere", "no such folder"),
    (lambda p: p, "no checkpoints (<k>-<type>.h5) in it or in its subfolders"),
    (a_file, "not a folder"),
    (non_checkpoints, "0-generate.h5"),
])
def test_bad_input_is_one_line_exit_2(cli, tmp_path, make, message):
    (tmp_path / "empty_sub").mkdir()  # a subfolder without checkpoints is no ensemble member
    target = make(tmp_path)
    result = cli("report", target)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]
    assert "Traceback" not in result.output


def test_report_help_loads_no_heavy_module():
    """`granmod report --help` stays light: checkpoints and figures load only when it runs."""
    code = ("import sys\nfrom granular_cli.cli.main import app\ntry:\n"
            "    app(['report', '--help'], standalone_mode=False)\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numba', 'scipy', 'h5py', 'matplotlib') if m in sys.modules),"
            " file=sys.stderr)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stderr.strip().splitlines()[-1] == "[]", proc.stderr


@pytest.fixture(scope="module")
def study(runs, tmp_path_factory):
    """A sweep's output folder: two points (copies of the two tiny runs), two seeds each."""
    _, ensemble = runs
    folder = tmp_path_factory.mktemp("study") / "sweep"
    for point in ("generate.mu=0.3", "generate.mu=1.0"):
        for seed, src in ((1, "seed1"), (2, "seed2")):
            shutil.copytree(ensemble / src, folder / f"{point}__seed={seed}")
    return folder


def test_study_is_recognised_and_summarised(study):
    from granular_cli.report import folder_kind
    from granular_cli.report.study_report import build_study_report

    assert folder_kind(study) == "study"
    rep = build_study_report(study)
    assert [p.name for p in rep.study.points] == ["generate.mu=0.3", "generate.mu=1.0"]
    assert rep.study.points[0].parameters == {"generate.mu": 0.3}  # from the folder names
    assert [r.seed for r in rep.study.points[0].runs.runs] == [1, 2]
    assert any("no collected.h5" in n for n in rep.notes)
    # every claim row of every point is in the summary, once per definition
    keys = {r.key for p in rep.points.values() for r in p.claims}
    assert len(rep.summary) == len(keys)
    ge = next(r for r in rep.summary if r.number == "1" and r.definition == "M2 loading (paper)")
    assert set(ge.cells) == {"generate.mu=0.3", "generate.mu=1.0"}
    # the same data at both points: the same verdicts
    assert ge.cells["generate.mu=0.3"].verdict == ge.cells["generate.mu=1.0"].verdict


def test_cli_report_of_a_study_writes_every_point(cli, study, tmp_path):
    out, doc = tmp_path / "out", tmp_path / "claims.md"
    result = cli("report", study, "--out", out, "--claims-doc", doc)
    assert result.exit_code == 0, result.output
    text = (out / "report.md").read_text()
    assert text.startswith(f"# granmod study report: {study}")
    assert "## Which reference and which definition reproduce each claim" in text
    assert "| # | claim | definition | generate.mu=0.3 | generate.mu=1.0 | reproduced by |" \
        in text
    assert "## The reference packings" in text and "## The factor 7, step by step" in text
    for point in ("generate.mu=0.3", "generate.mu=1.0"):
        assert f"- [`{point}`]({point}/report.md)" in text
        sub = (out / point / "report.md").read_text()
        assert "ensemble of 2 runs" in sub and "| definition |" in sub
        assert (out / point / "fig5_anisotropy.png").stat().st_size > 1000
    assert doc.read_text().startswith("# The paper's claims against granmod's measurements")
    assert f"granmod report {study} --out {out} --claims-doc {doc}" in doc.read_text()
