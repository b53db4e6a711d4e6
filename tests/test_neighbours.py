"""Cell-linked list against brute force: every pair inside the support found exactly once."""
import numpy as np
import pytest

from solver.neighbours import CELLS_PER_RADIUS, Box, brute_force_neighbours, cell_order, neighbour_list


@pytest.mark.parametrize("periodic", [(False, False), (True, True), (True, False), (False, True)])
@pytest.mark.parametrize("radius", [0.07, 0.3, 0.45])
def test_matches_brute_force(periodic, radius):
    rng = np.random.default_rng(42)
    pos = rng.uniform(0, 1, (700, 2))
    box = Box((0.0, 0.0), (1.0, 1.0), periodic)
    if any(periodic) and radius >= 0.5:
        pytest.skip("minimum image needs L > 2 radius")
    nbr, count = neighbour_list(pos, radius, box)
    ref = brute_force_neighbours(pos, radius, box)
    for i in range(len(pos)):
        row = nbr[i, : count[i]]
        assert len(np.unique(row)) == len(row), "a neighbour listed twice"
        assert np.array_equal(np.sort(row), ref[i])


def test_small_periodic_grid_has_no_duplicates():
    """Two cells along a periodic axis: the wrapped -1 and +1 cells coincide and must be visited once."""
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 1, (200, 2))
    box = Box((0.0, 0.0), (1.0, 1.0), (True, True))
    nbr, count = neighbour_list(pos, 0.45, box)  # floor(1/0.45) = 2 cells per axis
    ref = brute_force_neighbours(pos, 0.45, box)
    for i in range(len(pos)):
        assert np.array_equal(np.sort(nbr[i, : count[i]]), ref[i])


def test_cell_order_sorts_particles_by_cell():
    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 1, (500, 2))
    order = cell_order(pos, 0.1, np.zeros(2), np.array([1.0, 1.0]))
    assert np.array_equal(np.sort(order), np.arange(500))
    width = 0.1 / CELLS_PER_RADIUS  # cells of half the search radius
    cell = np.floor(pos[order] / width).astype(int)
    key = cell[:, 0] * round(1 / width) + cell[:, 1]
    assert np.all(np.diff(key) >= 0)


def test_box_rejects_support_wider_than_half_the_period():
    box = Box((0.0, 0.0), (1.0, 1.0), (True, False))
    with pytest.raises(ValueError, match="half the periodic length"):
        box.check_radius(0.6)


@pytest.mark.parametrize("options", [
    {},
    # CFL 2: a particle moves up to 0.2 h per step, more than half of a 0.3 h skin, and the shift
    # moves it again; the list is rebuilt lazily mid-step (before: 2e-11 off, a stale list)
    dict(cfl=2.0, shifting="delta-plus", perturbation=0.1),
    dict(integrator="symplectic", cfl=1.0, shifting="delta-plus", perturbation=0.1),
], ids=["rk4-cfl0.5", "rk4-cfl2-shifted", "symplectic-shifted"])
def test_reused_neighbour_lists_match_rebuilding_every_rhs(options):
    """Lists built with a skin and reused across right-hand sides give the same trajectory as
    a rebuild at every right-hand side (skin 0), up to round-off: only the summation order
    differs (particles are re-sorted by cell at rebuilds). 40 steps of Taylor-Green;
    bound 1e-11 of the velocity scale (round-off ~1e-16 amplified by the flow's
    sensitivity over 40 steps, measured ~1e-13)."""
    from sphverify.cases import load_case
    from sphverify.config import RunConfig
    from sphverify.runner import build_simulation

    case = load_case("taylor-green")
    runs = {}
    for skin in (0.0, 0.3):
        sim = build_simulation(case, RunConfig.build(case, resolution=20, hdx=1.5, skin=skin, threads=1, **options))
        for _ in range(40):
            sim.step()
        f = sim.current_fields()
        runs[skin] = (f, sim.n_rebuilds)
    (a, rebuilt_every), (b, reused) = runs[0.0], runs[0.3]
    assert reused < rebuilt_every / 3  # the skin really avoids rebuilds (measured 20 vs 161 at CFL 0.5)
    assert np.max(np.abs(a["vel"] - b["vel"])) < 1e-11
    dpos = a["pos"] - b["pos"]
    dpos -= np.round(dpos)  # one run may have wrapped a particle into the unit box already
    assert np.max(np.abs(dpos)) < 1e-11


def test_a_row_that_fills_up_exactly_is_rebuilt_wider():
    # the builder writes every candidate at the next free slot (branch-free): a row with exactly
    # max_neighbours entries must count as overflow, or its last entry is overwritten
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 1, (400, 2))
    box = Box((0.0, 0.0), (1.0, 1.0), (True, True))
    ref = brute_force_neighbours(pos, 0.12, box)
    widest = max(len(r) for r in ref)
    from solver.neighbours import build_neighbour_list

    assert build_neighbour_list(pos, 0.12, np.zeros(2), box.periodic_lengths(), widest)[2] > widest
    nbr, count = neighbour_list(pos, 0.12, box, max_neighbours=widest)
    for i in range(len(pos)):
        assert np.array_equal(np.sort(nbr[i, : count[i]]), ref[i])
