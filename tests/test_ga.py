"""The paper's GA (Sec. 3.5, Table 2): composition, elitism, mutation, selection, novelty."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.optimizer.ga import PaperGA, most_novel, mutate, pmx, proportionate_weights, quarter_counts, select_proportionate


def sphere(x: np.ndarray) -> np.ndarray:
    return -((x - 0.7) ** 2).sum(axis=1)


def test_first_generation_is_random_in_unit_cube():
    ga = PaperGA(9, np.random.default_rng(0), pop=256)
    x = ga.ask()
    assert x.shape == (256, 9)
    assert x.min() >= 0.0 and x.max() < 1.0
    assert ga.origins == ["random"] * 256


@pytest.mark.parametrize("pop", [256, 16, 4, 10])
def test_next_generation_composition(pop):
    ga = PaperGA(6, np.random.default_rng(1), pop=pop)
    x = ga.ask()
    ga.tell(x, sphere(x))
    counts = {k: ga.origins.count(k) for k in ("elite", "parent", "child", "random", "novelty")}
    q = pop // 4
    assert counts == {"elite": 1, "parent": pop - 3 * q - 1, "child": q, "random": q, "novelty": q}
    assert counts == quarter_counts(pop)
    assert sum(counts.values()) == len(ga.ask()) == pop
    if pop == 256:
        assert counts == {"elite": 1, "parent": 63, "child": 64, "random": 64, "novelty": 64}


def test_elite_is_never_lost():
    ga = PaperGA(9, np.random.default_rng(2), pop=32, generations=20)
    best_so_far = -np.inf
    for _ in range(20):
        x = ga.ask()
        f = sphere(x)
        assert f.max() >= best_so_far  # the previous best is in this generation
        best_so_far = f.max()
        ga.tell(x, f)
        assert np.array_equal(ga.ask()[0], x[np.argmax(f)])
        assert ga.origins[0] == "elite"
    assert ga.stop()


@settings(max_examples=30, deadline=None)
@given(p=st.sampled_from([0.3, 0.5, 0.7]), seed=st.integers(0, 2**32 - 1))
def test_mutation_deltas_within_p_squared_and_genes_clamped(p, seed):
    rng = np.random.default_rng(seed)
    x = rng.random((200, 9)) * 0.2 + 0.4  # far from the bounds: clamping can't hide deltas
    y = mutate(x, p, rng)
    d = y - x
    assert np.all(d >= -p * p) and np.all(d < p * p)
    changed = (d != 0).mean()
    assert abs(changed - p) < 0.08  # each gene mutates with probability p
    edge = mutate(np.vstack([np.zeros((50, 9)), np.ones((50, 9))]), p, rng)
    assert edge.min() >= 0.0 and edge.max() <= 1.0


def test_fitness_proportionate_selection_negative_and_equal():
    w = proportionate_weights(np.array([-10.0, -6.0, -2.0]))
    assert np.allclose(w, [0.0, 4 / 12, 8 / 12])
    assert np.allclose(proportionate_weights(np.full(5, -3.0)), 0.2)
    picks = select_proportionate(np.array([-10.0, -6.0, -2.0]), 30000, np.random.default_rng(3))
    share = np.bincount(picks, minlength=3) / len(picks)
    assert share[0] == 0 and abs(share[2] - 2 / 3) < 0.02
    equal = select_proportionate(np.full(4, 7.0), 40000, np.random.default_rng(4))
    assert np.allclose(np.bincount(equal) / len(equal), 0.25, atol=0.02)


def test_novelty_prefers_the_most_distant():
    x = np.full((6, 3), 0.5)
    x[1] = [0.5, 0.5, 0.6]
    x[4] = [1.0, 1.0, 1.0]
    x[2] = [0.0, 0.0, 0.1]
    assert list(most_novel(x, 2)) == [4, 2]


def test_pmx_on_real_genes_is_a_segment_swap():
    rng = np.random.default_rng(5)
    a, b = np.zeros(9), np.ones(9)
    for _ in range(50):
        c = pmx(a, b, rng)
        zeros = np.flatnonzero(c == 0.0)
        assert len(zeros) >= 1 and np.all(np.diff(zeros) == 1)  # one contiguous segment from parent 1
        assert set(np.unique(c)) <= {0.0, 1.0}


def peak(x: np.ndarray) -> np.ndarray:
    """A skewed landscape like gait fitness: most genomes score ~0, a few score high."""
    return 100.0 * np.exp(-4.0 * ((x - 0.7) ** 2).sum(axis=1))


def test_ga_improves_and_rejects_bad_input():
    ga = PaperGA(9, np.random.default_rng(6), pop=64, generations=15, mutation=0.3)
    first = peak(ga.ask())
    while not ga.stop():
        x = ga.ask()
        last = peak(x)
        ga.tell(x, last)
    assert last.max() > first.max() + 20 and last.mean() > 4 * first.mean()
    with pytest.raises(ValueError, match="population must be >= 4"):
        PaperGA(9, np.random.default_rng(0), pop=3)
    ga = PaperGA(9, np.random.default_rng(0), pop=8)
    with pytest.raises(ValueError, match="exactly the 8 genomes"):
        ga.tell(ga.ask()[::-1], np.zeros(8))
    with pytest.raises(ValueError, match="NaN"):
        ga.tell(ga.ask(), np.full(8, np.nan))
