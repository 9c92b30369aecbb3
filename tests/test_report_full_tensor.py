"""The report's figure of the full stiffness tensor along a simple shear, with the no-torque check:
on a triangular crystal's path (closed numbers: method 1's identity, its slope (z phi/pi) kt,
method 3 torque-free without friction) and on a real run folder, from its probe table and from
its stored states, which must give the same numbers."""

import math

import numpy as np
import pytest
from conftest import GENERATE, write_experiment
from test_full_tensor import FRICTIONAL, FRICTIONLESS, crystal

from granular_cli.conventions import TENSOR_COMPONENTS
from granular_cli.report import load_runs, write_report
from granular_cli.report.figures_full import fig_full_tensor, path_tensor, tensor_checks
from granular_cli.report.load import Member, RunData, Runs, SimplePath
from granular_cli.report.rules import ROUND_OFF

LAM = 0.99
SHEARS = (0.0, 0.005, 0.01, 0.02)


def crystal_runs(law) -> Runs:
    states = [(k, crystal(LAM, g)) for k, g in enumerate(SHEARS)]
    path = SimplePath(stage=1, series={}, states=states, law=law)
    member = Member("crystal", None, {})
    return Runs(None, [RunData(member, None, {}, law.kn, law.kt, simple_shears=[path])])


@pytest.fixture(scope="module")
def frictional():
    runs = crystal_runs(FRICTIONAL)
    data, source = path_tensor(runs.runs[0].simple_shears[0])
    return runs, data, source


def test_crystal_path_no_torque_check_has_its_closed_numbers(frictional):
    _, data, source = frictional
    assert "4 stored states of stage 1" in source
    np.testing.assert_allclose(data["gamma_xy"], SHEARS, atol=1e-14)
    checks = tensor_checks(data)
    assert checks["points"] == 4
    # method 1: C1211 - C2111 = (z phi_paper / pi) kt <sin 2a>, z = 6, phi_paper = pi / (2
    # sqrt(3) lam^2) at every shear (the area is kept): slope sqrt(3) kt / (sqrt(3) lam^2) * 3/2
    assert checks["identity"] <= ROUND_OFF * checks["scale"]
    slope = 3.0 * FRICTIONAL.kt / (math.sqrt(3) * LAM**2)
    assert checks["torque"]["fabric"]["slope"] == pytest.approx(slope, rel=1e-9)
    assert checks["sin2"][0] == pytest.approx(0.0, abs=1e-15) and checks["sin2"][1] > 5e-3
    # the general form is the fabric sum for Hooke
    assert checks["general_form"] <= ROUND_OFF * checks["scale"]
    # method 3 with friction: not torque-free, but exactly the moment of the tangential forces
    hessian = checks["torque"]["hessian"]
    assert not hessian["zero"] and hessian["max"] > 1e-3
    assert checks["torque_identity_hessian"] <= ROUND_OFF * checks["scale"]
    assert 0 < hessian["slope"] < checks["torque"]["fabric"]["slope"]


def test_the_figure_draws_the_path_and_its_caption_states_the_checks(frictional):
    runs, data, _ = frictional
    fig, caption = fig_full_tensor(runs)
    left, right = fig.axes[:2]
    # left: C1211, C1222, C2111 by the general form (lines) and methods 1, 3 (markers)
    xs = [line.get_xdata() for line in left.get_lines() if len(line.get_xdata()) == 4]
    assert len(xs) == 9 and all(np.allclose(x, SHEARS) for x in xs)
    ys = [np.asarray(line.get_ydata()) for line in right.get_lines()]
    assert any(np.array_equal(y, data["torque_hessian"]) for y in ys)
    assert any(np.array_equal(y, data["torque_fabric"]) for y in ys)
    checks = tensor_checks(data)
    assert "no-torque identity C1211 - C2111 = (z phi_paper/pi) kt <sin 2a> holds to round-off" \
        in caption
    assert f"slope {checks['torque']['fabric']['slope']:.3g} against <sin 2a>" in caption
    h = checks["torque"]["hessian"]
    assert (f"method 3 (sticking) has |C1211 - C2111| up to {h['max']:.3g}, slope "
            f"{h['slope']:.3g} against <sin 2a> "
            f"({h['slope'] / checks['torque']['fabric']['slope']:.3g} of method 1's)") in caption
    assert "the paper's general form equals method 1 in C1211, C1222, C2111 to round-off" \
        in caption


def test_without_friction_method_3_is_torque_free():
    runs = crystal_runs(FRICTIONLESS)
    data, _ = path_tensor(runs.runs[0].simple_shears[0])
    checks = tensor_checks(data)
    assert np.max(np.abs(data["torque_hessian"])) <= 1e-13
    assert checks["torque"]["hessian"]["zero"] and checks["torque"]["fabric"]["zero"]  # kt = 0
    _, caption = fig_full_tensor(runs)
    assert "method 3 (sticking) is torque-free, C1211 = C2111 to round-off" in caption


def test_no_simple_shear_path_no_figure():
    member = Member("plain", None, {})
    assert fig_full_tensor(Runs(None, [RunData(member, None, {}, 1.0, 0.5)])) is None


# -- a run folder -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    from typer.testing import CliRunner

    from granular_cli.cli.main import app

    root = tmp_path_factory.mktemp("full")
    stages = [GENERATE,
              {"type": "shear", "mode": "simple", "gamma": 0.02, "d_gamma": 0.005,
               "snapshot_every": 2},
              {"type": "probe", "mode": "full", "methods": ["fabric", "hessian"]}]
    exp = write_experiment(root / "exp.toml", root / "out", stages, n=40, seed=3, mu=0.5)
    result = CliRunner().invoke(app, ["run", str(exp), "--quiet"])
    assert result.exit_code == 0, result.output
    return root / "out"


def test_report_of_a_simple_shear_run_draws_the_full_tensor(run_folder, tmp_path):
    out = tmp_path / "rep"
    written = write_report(run_folder, out)
    assert out / "fig_full_tensor.png" in written and out / "fig_full_tensor.pdf" in written
    assert (out / "fig_full_tensor.png").stat().st_size > 10_000
    text = (out / "report.md").read_text()
    caption = text.split("### fig_full_tensor")[1].split("###")[0].split("## Notes")[0]
    assert "the probe stage of stage 1 (mode full)" in caption
    assert "no-torque identity" in caption and "holds to round-off" in caption
    assert "neither an isotropic compression" not in text  # the simple shear is used
    assert "fig_full_tensor" not in text.split("Not drawn (no data):")[-1].split("\n")[0]


def test_the_probe_table_and_the_stored_states_give_the_same_tensor(run_folder):
    runs = load_runs(run_folder)
    [path] = runs.runs[0].simple_shears
    from_probe, source = path_tensor(path)
    assert "probe stage" in source and "incremental_C1211" not in from_probe
    assert [k for k, _ in path.states] == [0, 2, 4]  # start, snapshot 2, snapshot 4 (the end)
    path.probe = None
    computed, source = path_tensor(path)
    assert "3 stored states of stage 1" in source
    # the probe probed the snapshots (and no start): compare those points
    np.testing.assert_allclose(computed["gamma_xy"], [0.0, 0.01, 0.02], atol=1e-14)
    at = [int(np.argmin(np.abs(computed["gamma_xy"] - g))) for g in from_probe["gamma_xy"]]
    assert at == [1, 2]
    for key in ("fabric_C1211", "hessian_C1211", "hessian_C2111", "theory_C1222", "sin2",
                "torque_fabric", "torque_predicted", "torque_hessian"):
        np.testing.assert_allclose(computed[key][at], from_probe[key], rtol=1e-12, atol=1e-15)


def test_a_method_2_value_far_off_the_axes_is_drawn_at_the_edge_and_named(frictional):
    """A probe table of mode full (here the crystal's numbers, method 2 a copy of method 3 with
    one value far off): the axes keep the scale of methods 1 and 3, the caption names it."""
    _, data, _ = frictional
    table = {"gamma_xy": data["gamma_xy"], "full_fabric_no_torque_sin2": data["sin2"],
             "full_fabric_no_torque_C1211_minus_C2111": data["torque_fabric"],
             "full_fabric_no_torque_predicted": data["torque_predicted"]}
    for method in ("fabric", "theory", "hessian"):
        for name in TENSOR_COMPONENTS:
            table[f"full_{method}_{name}"] = data[f"{method}_{name}"]
    for name in TENSOR_COMPONENTS:
        table[f"full_incremental_{name}"] = data[f"hessian_{name}"].copy()
    table["full_incremental_C2111"][2] = -25.0
    path = SimplePath(stage=2, series={}, states=[], law=FRICTIONAL, probe=table)
    runs = Runs(None, [RunData(Member("p", None, {}), None, {}, 1.0, 0.5, simple_shears=[path])])
    fig, caption = fig_full_tensor(runs)
    left = fig.axes[0]
    lo, hi = left.get_ylim()
    assert -0.1 < lo < 0 < hi < 0.1  # the scale of methods 1 and 3, not of the outlier
    assert ("2 value(s) of method 2 lie beyond them, drawn as triangles at the edge: C2111 = -25 "
            "at gamma_xy = 0.01; C1211 - C2111 = 25 at <sin 2a> = 0.005.") in caption
    assert "the probe stage of stage 2 (mode full)" in caption
    edge = [line for line in left.get_lines() if line.get_marker() == "v"]
    assert len(edge) == 1 and edge[0].get_ydata()[0] == lo
    edge = [line for line in fig.axes[1].get_lines() if line.get_marker() == "^"]
    assert len(edge) == 1 and edge[0].get_ydata()[0] == fig.axes[1].get_ylim()[1]
    # method 2's torque here is method 3's: the same numbers in the caption
    checks = tensor_checks(path_tensor(path)[0])
    assert checks["torque"]["incremental"]["max"] > 20  # C1211 - C2111 of the off value
