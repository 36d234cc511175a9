"""All optimizers: one ask/tell interface, deterministic by seed, exact resume through JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hilgait.errors import UserError
from hilgait.optimizer import CMAES, OPTIMIZERS, make_optimizer, restore

# Bayesian optimization fits a Gaussian process per generation: ~8 s of CPU for these runs, so they are `slow`;
# optuna-tpe's resume at every generation replays ~500 TPE samples (~6 s; tests/test_optuna.py resumes it fast).
KINDS = [pytest.param(k, marks=[pytest.mark.slow] if k in ("bo", "optuna-tpe") else []) for k in OPTIMIZERS]


def sphere(x: np.ndarray) -> np.ndarray:
    return -((x - 0.3) ** 2).sum(axis=1)


def run(opt, gens: int) -> list[np.ndarray]:
    asked = []
    for _ in range(gens):
        x = opt.ask()
        assert np.array_equal(x, opt.ask())  # ask() is repeatable until tell
        asked.append(x)
        opt.tell(x, sphere(x))
    return asked


@pytest.mark.parametrize("kind", KINDS)
def test_resume_from_json_at_every_generation_is_bit_for_bit(kind):
    # bo refits its GP for every pick of a batch: a smaller run (its initial design is 12 of the 24 trials: 3 batches of GP picks);
    # TPE's cost grows with its trials, replayed at every cut: 36 (its model past its 10 start-up trials from the second batch)
    pop, gens = {"bo": (4, 6), "optuna-tpe": (6, 6)}.get(kind, (12, 8))
    reference = make_optimizer(kind, 9, seed=11, pop=pop, generations=gens)
    asked = run(reference, gens)
    for cut in range(gens):
        opt = make_optimizer(kind, 9, seed=11, pop=pop, generations=gens)
        run(opt, cut)
        opt = restore(json.loads(json.dumps(opt.state())))
        rest = run(opt, gens - cut)
        assert all(np.array_equal(a, b) for a, b in zip(asked[cut:], rest))
        assert opt.state() == reference.state()
        assert opt.stop() and reference.stop()


@pytest.mark.parametrize("kind", KINDS)
def test_same_seed_same_run_and_genes_in_unit_cube(kind):
    a = run(make_optimizer(kind, 6, seed=3, pop=10, generations=5), 5)
    b = run(make_optimizer(kind, 6, seed=3, pop=10, generations=5), 5)
    c = run(make_optimizer(kind, 6, seed=4, pop=10, generations=5), 1)  # another seed: its first batch differs
    assert len(a) == len(b) == 5 and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])
    assert all(x.min() >= 0.0 and x.max() <= 1.0 for x in a)


def test_cmaes_ignores_global_numpy_random_and_improves():
    np.random.seed(0)
    a = make_optimizer("cmaes", 9, seed=5, pop=10, generations=30)
    first = sphere(a.ask()).mean()
    run(a, 30)
    np.random.seed(123)
    b = make_optimizer("cmaes", 9, seed=5, pop=10, generations=30)
    np.random.random(100)
    run(b, 30)
    assert a.state() == b.state()
    assert isinstance(a, CMAES) and sphere(a.mean[None])[0] > -1e-3 > first


def test_restore_rejects_foreign_state():
    with pytest.raises(UserError, match="unknown kind"):
        restore({"kind": "pso"})
    with pytest.raises(ValueError, match="unknown optimizer"):
        make_optimizer("pso", 9, 1, 8, 2)
