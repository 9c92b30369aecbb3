"""The README's TOML works as written: the experiment example validates, and each stage snippet
of "Beyond the paper" validates after a generate and a compress stage and runs on a tiny packing
doing what its comment says (simple shear at constant volume, constant pressure, a held lateral
stress). examples/simple_shear.toml validates too."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import BIDISPERSE, GENERATE, toml_value

from granular_cli.config import load_experiment, parse_experiment

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"


def toml_blocks(section: str | None = None) -> list[str]:
    text = README.read_text()
    if section is not None:
        text = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^```toml\n(.*?)^```", text, re.S | re.M)


STAGES = toml_blocks("Beyond the paper")


def test_the_readme_shows_the_three_new_paths():
    kinds = [tomllib.loads(b)["stages"][0] for b in STAGES]
    assert [(s["mode"], "pressure" in s, "stress" in s) for s in kinds] == [
        ("simple", False, False), ("simple", True, False), ("affine", False, True)]


def test_the_readme_experiment_example_validates():
    [example] = [b for b in toml_blocks() if "[system]" in b]
    assert re.search(r'^law = "hooke"\s+# or "hertz_mindlin"', example, re.M)
    parse_experiment(example, "README.md")
    hertz = parse_experiment(example.replace('law = "hooke"', 'law = "hertz_mindlin"'),
                             "README.md")
    assert hertz.model.contact.law().name == "hertz_mindlin"


def test_the_simple_shear_example_validates():
    exp = load_experiment(REPO / "examples" / "simple_shear.toml")
    types = [(s.type, getattr(s, "mode", None)) for s in exp.stages]
    assert types == [("generate", None), ("compress", None), ("shear", "simple"),
                     ("probe", "full"), ("shear", "simple"), ("analyze", None)]
    assert exp.stages[4].pressure is not None and exp.stages[4].source == 1
    assert exp.model.system.n <= 600


def _experiment(output: Path, snippet: str) -> str:
    head = {"system": {"n": 40, "seed": 2, "radii": BIDISPERSE},
            "contact": {"kn": 1.0, "kt": 0.5, "mu": 0.5}, "run": {"output": str(output)}}
    lines = []
    for name, table in head.items():
        lines += [f"[{name}]"] + [f"{k} = {toml_value(v)}" for k, v in table.items()] + [""]
    for stage in (GENERATE, {"type": "compress", "eps_v": -0.04, "d_eps": 0.01}):
        lines += ["[[stages]]"] + [f"{k} = {toml_value(v)}" for k, v in stage.items()] + [""]
    return "\n".join(lines) + snippet


@pytest.mark.parametrize("index", range(3), ids=["simple", "pressure", "biaxial test"])
def test_each_readme_stage_snippet_runs_as_written(index, tmp_path):
    from typer.testing import CliRunner

    from granular_cli.checkpoint import load_checkpoint
    from granular_cli.cli.main import app

    snippet = STAGES[index]
    path = tmp_path / "exp.toml"
    path.write_text(_experiment(tmp_path / "out", snippet))
    parse_experiment(path.read_text(), str(path))
    result = CliRunner().invoke(app, ["run", str(path), "--quiet"])
    assert result.exit_code == 0, result.output
    stage = tomllib.loads(snippet)["stages"][0]
    ck = load_checkpoint(tmp_path / "out" / "2-shear.h5")
    s = ck.series
    steps = round(stage["gamma"] / stage["d_gamma"])
    assert len(s["eps_v"]) == steps + 1
    if stage["mode"] == "simple":
        assert s["gamma_xy"][-1] == pytest.approx(stage["gamma"], abs=1e-12)
        assert ck.state.tilt > 0 and np.all(np.abs(s["gamma"]) < 1e-12)
        if "pressure" in stage:
            np.testing.assert_allclose(s["P"][1:], stage["pressure"], rtol=2e-6)
        else:
            assert np.all(s["eps_v"] == s["eps_v"][0])  # constant volume
            assert len(ck.analysis["snapshots"]) == steps // stage["snapshot_every"]
    else:  # y compressed in strain steps, s11 held
        held = stage["stress"]["xx"]
        sigma_xx = -(s["P"] + s["tau"])  # s11 = -P - tau
        np.testing.assert_allclose(sigma_xx[1:], held, rtol=2e-6)
        eps_yy = np.log(ck.state.box[1] / load_checkpoint(
            tmp_path / "out" / "1-compress.h5").state.box[1])
        assert eps_yy == pytest.approx(-stage["gamma"], rel=2e-3)  # steps of I + G: ln(1 - dg) each
