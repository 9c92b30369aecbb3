"""``granmod bench md`` and ``bench scale`` run and report what they promise (speed is never
asserted: it is measured by the commands themselves)."""

import json

import pytest

from typer.testing import CliRunner

from granular_cli.cli.main import app

runner = CliRunner()

MD_KEYS = {"particle_steps_per_s", "ns_per_particle_step", "rebuilds", "compile_s", "threads",
           "n", "steps", "all_ns_per_particle_step", "all_seconds", "parallel"}


def test_bench_md_prints_one_json_object_with_the_keys():
    # --no-compile: the compile probe runs fresh interpreters with an empty cache (minutes)
    res = runner.invoke(app, ["bench", "md", "--n", "300", "--steps", "50", "--repeats", "2",
                              "--no-compile", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert MD_KEYS <= set(out)
    assert (out["n"], out["steps"], out["threads"], out["parallel"]) == (300, 50, 1, False)
    assert len(out["all_seconds"]) == 2 and out["ns_per_particle_step"] > 0
    assert out["compile_s"] is None
    # the same start each repeat: the same number of list builds
    assert out["all_rebuilds"][0] == out["all_rebuilds"][1] == out["rebuilds"]


def test_bench_md_table_output():
    res = runner.invoke(app, ["bench", "md", "--n", "200", "--steps", "20", "--repeats", "1",
                              "--no-compile"])
    assert res.exit_code == 0, res.output
    assert "ns/particle-step" in res.output and "rebuilds" in res.output


def test_bench_scale_reports_time_and_memory():
    res = runner.invoke(app, ["bench", "scale", "--n", "400", "--steps", "10", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["n"] == 400 and out["steps"] == 10
    assert out["peak_rss_mb"] >= out["rss_before_mb"] > 0
    assert out["ns_per_particle_step"] > 0


def test_bench_scale_alternates_pairs_and_takes_the_median_ratio():
    res = runner.invoke(app, ["bench", "scale", "--n", "400", "--steps", "10", "--reference-n",
                              "200", "--pairs", "3", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    ref = out["reference"]
    assert out["pairs"] == 3 and len(out["all_ns_per_particle_step"]) == 3
    assert len(ref["all_ns_per_particle_step"]) == 3 and ref["steps"] == 20
    ratios = [a / b for a, b in zip(out["all_ns_per_particle_step"],
                                    ref["all_ns_per_particle_step"])]
    assert out["all_ratios"] == pytest.approx(ratios)
    assert out["ratio_to_reference"] == pytest.approx(sorted(ratios)[1])
    assert out["ns_per_particle_step"] == pytest.approx(sorted(out["all_ns_per_particle_step"])[1])


def test_bench_md_rejects_bad_arguments():
    res = runner.invoke(app, ["bench", "md", "--n", "1", "--no-compile"])
    assert res.exit_code == 2


def test_the_thread_ceiling_runs_the_same_chains_on_one_and_two_threads():
    """bench/thread_ceiling.py's kernel: every thread the same multiply-add chains (checked
    against plain Python), and the speed-up is the one-thread time over the two-thread time of
    the same work per thread, times two; the thread count is restored."""
    import numba
    import numpy as np

    from granular_cli.bench.machine import _chains_kernel, thread_ceiling

    out = np.zeros(2)
    _chains_kernel(3)(2, 5, out)
    for t in range(2):
        expected = 0.0
        for k in range(3):
            a = 1.0 + t + k
            for _ in range(5):
                a = a * 0.9999999 + 1e-7
            expected += a
        assert out[t] == pytest.approx(expected, rel=1e-15)
    before = numba.get_num_threads()
    r = thread_ceiling(iters=20_000, chains=4)
    assert r["speedup"] == 2 * r["one_thread_s"] / r["two_threads_s"]
    assert r["one_thread_s"] > 0 and r["two_threads_s"] > 0
    assert numba.get_num_threads() == before


def test_the_stream_ceiling_splits_one_triad_between_the_threads():
    """machine.stream_ceiling: the triad is a = b + s c over the whole array with any number of
    slices, and the speed-up is the one-thread time over the two-thread time of that work."""
    import numba
    import numpy as np

    from granular_cli.bench.machine import _triad_kernel, stream_ceiling

    b, c = np.arange(7.0), np.arange(7.0) ** 2
    for nchunk in (1, 2, 3):
        a = np.zeros(7)
        _triad_kernel()(a, b, c, 0.5, nchunk)
        assert np.array_equal(a, b + 0.5 * c)
    before = numba.get_num_threads()
    r = stream_ceiling(megabytes=0.1, repeats=2)
    assert r["speedup"] == r["one_thread_s"] / r["two_threads_s"]
    assert r["megabytes"] == pytest.approx(0.1, rel=1e-3)
    assert numba.get_num_threads() == before
