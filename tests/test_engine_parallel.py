"""The parallel force kernel gives bitwise the serial result (same pair order in every sum)."""

import numpy as np
import pytest

from granular_cli.engine import _config as cfg
from granular_cli.engine.forces import _bands, _rebalance
from granular_cli.simulation import PARALLEL_MIN_PARTICLES, Simulation
from granular_cli.packing import random_packing, relaxed_packing, spatial_order
from granular_cli.state import ContactLaw
from naive import engine_springs, random_springs, with_history

LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.5, gamma_n=0.1, gamma_t=0.05)


@pytest.fixture(scope="module")
def pair():
    state = random_packing(PARALLEL_MIN_PARTICLES, 0.88, seed=2)
    rng = np.random.default_rng(3)
    with_history(state, random_springs(state, LAW, rng))
    state.velocities[:] = rng.normal(0.0, 0.05, (state.n, 2))
    state.angular_velocities[:] = rng.normal(0.0, 0.05, state.n)
    serial, parallel = Simulation(state.copy(), LAW), Simulation(state.copy(), LAW, threads=2, kernels="parallel")
    assert not serial.parallel and parallel.parallel
    disp, dtheta = rng.normal(0.0, 0.01, (state.n, 2)), rng.normal(0.0, 0.01, state.n)
    for sim in (serial, parallel):
        sim.disp[:], sim.dtheta[:] = disp, dtheta
    return serial, parallel


def assert_identical(a, b):
    assert np.array_equal(a.force, b.force)
    assert np.array_equal(a.torque, b.torque)
    assert np.array_equal(a.spring, b.spring)
    assert np.array_equal(a.state.positions, b.state.positions)
    assert np.array_equal(a.state.velocities, b.state.velocities)
    assert np.array_equal(a.state.angular_velocities, b.state.angular_velocities)


def test_forces_torques_and_springs_are_bitwise_identical(pair):
    serial, parallel = pair
    for sim in pair:
        sim.compute_forces()
    assert_identical(serial, parallel)
    assert len(engine_springs(serial)) > PARALLEL_MIN_PARTICLES  # many springs, some sliding
    assert np.any(serial.contacts().sliding)


def test_md_and_fire_stay_bitwise_identical(pair):
    serial, parallel = pair
    builds = [sim.run_md(40) for sim in pair]
    assert builds[0] == builds[1] > 1  # through list rebuilds
    assert_identical(serial, parallel)
    results = [sim.relax(ftol=1e-4, max_iter=100) for sim in pair]
    assert results[0] == results[1]
    assert_identical(serial, parallel)


def test_fire_relaxation_is_bitwise_the_same_on_one_and_two_threads():
    """FIRE's sums (power, norms) are over fixed chunks in chunk order, so its trajectory does not
    depend on the thread count: the same iterations, positions and springs, bit for bit."""
    law = ContactLaw(kn=1.0, kt=0.5, mu=1.0)
    base = random_packing(2400, 0.86, seed=3)
    serial = Simulation(base.copy(), law, threads=1)
    parallel = Simulation(base.copy(), law, threads=2, kernels="parallel")
    assert not serial.parallel and parallel.parallel
    results = [sim.relax(ftol=1e-5, max_iter=3000) for sim in (serial, parallel)]
    assert results[0] == results[1]
    assert np.array_equal(serial.state.positions, parallel.state.positions)
    assert np.array_equal(serial.state.angular_velocities, parallel.state.angular_velocities)
    assert np.array_equal(serial.contacts().ft, parallel.contacts().ft)
    # and a strain step after it, as a quasi-static path takes
    for sim in (serial, parallel):
        sim.set_strain(-0.001, 0.0)
    assert serial.relax(ftol=1e-6, max_iter=3000) == parallel.relax(ftol=1e-6, max_iter=3000)
    assert np.array_equal(serial.state.positions, parallel.state.positions)


# -- MD on bands of a spatially ordered list (integrate.py): the border pairs first ---------------

def _banded_run(sim, bands, steps, dt, share=None):
    """``steps`` velocity-Verlet steps with the MD kernel itself on ``bands`` bands (0: serial),
    through the list rebuilds, the bands starting from the fractions ``share`` of the work
    (default even); returns the rebuilds."""
    rebuilds, done = 0, 0
    share = np.full(max(bands, 1), 1.0 / max(bands, 1)) if share is None else np.array(share)
    while done < steps:
        args = list(sim._kernel_args(bands > 0))
        if bands > 0:
            args[6] = bands  # the kernels' ``parallel``: this many threads, one band each
        status, k = sim._md_kernel(steps - done, dt, 0.05, *args, share)
        done += k
        if status != cfg.STATUS_DONE:
            assert status == cfg.STATUS_REBUILD
            sim._rebuild()
            rebuilds += 1
    return rebuilds


@pytest.mark.parametrize("law", [LAW, ContactLaw(kn=1.0, kt=0.5, mu=0.5),
                                 ContactLaw(kn=1.0, kt=0.5, mu=0.3, name="hertz_mindlin",
                                            gamma_n=0.1, gamma_t=0.05)],
                         ids=["damped", "undamped", "hertz"])
@pytest.mark.parametrize("order", ["spatial", "random"])
def test_md_on_bands_is_bitwise_the_serial_run_for_any_band_count(law, order):
    """Spatially ordered disks run on bands in place; in random order nearly every pair
    crosses a border, and the kernel copies the state into cell order instead: both bitwise."""
    state = random_packing(PARALLEL_MIN_PARTICLES, 0.88, seed=5)
    if order == "spatial":
        state = spatial_order(state)
    rng = np.random.default_rng(6)
    with_history(state, random_springs(state, law, rng))
    state.velocities[:] = rng.normal(0.0, 0.05, (state.n, 2))
    state.angular_velocities[:] = rng.normal(0.0, 0.05, state.n)
    runs = {}
    # the cut between the bands changes no bit either (the kernel moves it toward equal times)
    for bands, share in ((0, None), (2, None), (3, None), (7, None), (2, (0.2, 0.8)),
                         (3, (0.5, 0.3, 0.2))):
        sim = Simulation(state.copy(), law, threads=2, kernels="parallel")
        if bands and not sim.parallel:
            pytest.skip("one core only")
        runs[bands, share] = (sim, _banded_run(sim, bands, 120, 0.02, share))
    serial, rebuilds = runs.pop((0, None))
    assert rebuilds >= 2
    for bands, (sim, r) in runs.items():
        assert r == rebuilds, bands
        assert_identical(serial, sim)
    # in spatial order the bands had pairs across their borders, evaluated apart; in random
    # order too many for bands
    nl = serial.nlist
    across = len(_bands(nl.row_start, nl.nbr, 7, np.full(7, 1 / 7))[1]) / len(nl.nbr)
    if order == "spatial":
        assert 0 < across < cfg.BAND_BORDER_MAX
    else:
        assert across > cfg.BAND_BORDER_MAX


def test_bands_list_exactly_the_entries_beyond_their_band():
    state = spatial_order(random_packing(3000, 0.88, seed=7))
    sim = Simulation(state, LAW)
    row_start, nbr = sim.nlist.row_start, sim.nlist.nbr
    bounds, band_p, band_i, q_start, in_k, in_q, u_start, cycles = _bands(row_start, nbr, 3,
                                                                          np.full(3, 1 / 3))
    assert np.array_equal(cycles, np.zeros(3))
    assert bounds[0] == 0 and bounds[-1] == state.n and np.all(np.diff(bounds) > 0)
    rows = np.repeat(np.arange(state.n), np.diff(row_start))
    band_of = np.searchsorted(bounds, np.arange(state.n), side="right") - 1
    beyond = np.flatnonzero(band_of[nbr] > band_of[rows])
    assert np.array_equal(band_p, beyond) and np.array_equal(band_i, rows[beyond])
    assert np.array_equal(q_start, np.searchsorted(beyond, row_start[bounds]))
    # by the particle they end on, then entry: each band's incoming ones in order
    assert np.array_equal(in_k, nbr[band_p[in_q]].astype(np.int64))
    assert np.all(np.diff(in_k * len(nbr) + band_p[in_q]) > 0)
    assert np.array_equal(u_start, np.searchsorted(in_k, bounds))
    # about equal work per band: its rows plus their entries
    per_band = np.diff(row_start[bounds] + bounds)
    assert per_band.max() - per_band.min() <= 2 * (np.diff(row_start).max() + 1)


def test_bands_take_their_share_of_the_work_and_move_it_toward_equal_times():
    state = spatial_order(random_packing(3000, 0.88, seed=7))
    nl = Simulation(state, LAW).nlist
    row_start, nbr = nl.row_start, nl.nbr
    work = row_start[-1] + state.n
    bounds = _bands(row_start, nbr, 2, np.array([0.3, 0.7]))[0]
    per_band = np.diff(row_start[bounds] + bounds)
    assert abs(per_band[0] - 0.3 * work) <= np.diff(row_start).max() + 1
    # band 1 took twice as long per unit of work: its share moves halfway to the split that
    # equalises the times, [2/3, 1/3] of the work
    share = np.array([0.5, 0.5])
    bounds = _bands(row_start, nbr, 2, share)[0]
    per_band = np.diff(row_start[bounds] + bounds).astype(float)
    _rebalance(bounds, row_start, per_band * np.array([1.0, 2.0]), share)
    assert share == pytest.approx([0.5 * (0.5 + 2 / 3), 0.5 * (0.5 + 1 / 3)])
    assert share.sum() == pytest.approx(1.0)
    # equal speeds: it stays; no times (no cycle counter): nothing moves; never beyond 3/2 of
    # an even split
    even = np.array([0.5, 0.5])
    _rebalance(bounds, row_start, per_band * 3.0, even)
    assert even == pytest.approx([0.5, 0.5])
    _rebalance(bounds, row_start, np.zeros(2), even)
    assert np.array_equal(even, [0.5, 0.5])
    for _ in range(20):
        _rebalance(bounds, row_start, per_band * np.array([1.0, 100.0]), even)
    assert even[0] <= 0.75 / (0.75 + 0.25) and even.sum() == pytest.approx(1.0)


def test_a_threaded_run_keeps_its_bands_share_a_split_of_the_work():
    # a relaxed packing, slow: calls long enough (BAND_REBALANCE_STEPS) between list builds
    state = spatial_order(relaxed_packing(3000, LAW, 0.86, seed=3, max_iter=300,
                                          velocity=0.01))
    sim = Simulation(state, LAW, threads=2, kernels="parallel")
    if not sim.parallel:
        pytest.skip("one core only")
    sim.run_md(200)
    assert sim.band_share.shape == (2,) and sim.band_share.sum() == pytest.approx(1.0)
    assert np.all((sim.band_share >= 0.25) & (sim.band_share <= 0.75))
    # the bands' times moved it (a split of exactly one half would mean no times were taken)
    assert not np.array_equal(sim.band_share, [0.5, 0.5])
