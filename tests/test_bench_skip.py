"""`granmod bench skip`: the frictionless path keeps no springs and integrates no rotations, and an
unchanged rerun runs no stage. (Only the facts are asserted, never the times.)"""

import json

from typer.testing import CliRunner

from granular_cli.cli.main import app


def test_bench_skip_reports_what_is_skipped():
    result = CliRunner().invoke(app, ["bench", "skip", "--n", "200", "--steps", "20",
                                      "--repeats", "1", "--json"])
    assert result.exit_code == 0, result.output
    r = json.loads(result.output)
    assert r["frictionless"]["tangential_springs_kept"] == 0
    assert r["frictionless"]["rotations_integrated"] is False
    assert r["frictional"]["tangential_springs_kept"] > 0
    assert r["frictional"]["rotations_integrated"] is True
    assert r["hash_skip"]["stages_run"] == 2
    assert r["hash_skip"]["rerun_stages_run"] == 0 and r["hash_skip"]["rerun_stages_skipped"] == 2
