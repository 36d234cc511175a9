"""Backends: serial, a local process pool and a local 2-CPU Ray cluster give identical sessions."""

from __future__ import annotations

import numpy as np
import pytest

from hilgait.errors import UserError
from hilgait.trials.evaluation.twin import PoolEvaluator, RayEvaluator, SerialEvaluator, make_evaluator
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import run_session
from hilgait.trials.session.settings import SessionSettings

SETTINGS = SessionSettings(morphology="active", optimizer="ga", pop=8, gens=2, seed=5, periods=2, warmup_periods=1)


def session(tmp_path, name, evaluator):
    with Journal.create(tmp_path / name, SETTINGS) as journal:
        try:
            state = run_session(journal, evaluator).state()
        finally:
            evaluator.close()
        trials = sorted(journal.trial_results())
    return state, trials


@pytest.mark.realtime  # starts a local Ray: ~20 s
def test_serial_pool_and_ray_give_identical_results(tmp_path):
    config = SETTINGS.trial_config()
    serial = session(tmp_path, "serial", SerialEvaluator("active", config))
    pool = session(tmp_path, "pool", PoolEvaluator("active", config, workers=2))
    ray = session(tmp_path, "ray", RayEvaluator("active", config, workers=2))
    assert serial == pool == ray
    assert len(serial[1]) == 16 and len({t[3].fitness for t in serial[1]}) > 4  # real, varied trials


def test_pool_yields_in_index_order_with_more_workers_than_work():
    g = np.random.default_rng(1).random((3, 6))
    config = SETTINGS.trial_config()
    pool, serial = PoolEvaluator("nofoot", config, workers=3), SerialEvaluator("nofoot", config)
    try:
        assert [o.result for o in pool.evaluate(g)] == [o.result for o in serial.evaluate(g)]
    finally:
        pool.close()
        serial.close()


def test_make_evaluator_choices_and_bad_workers():
    config = SETTINGS.trial_config()
    e = make_evaluator("nofoot", config, workers=1)
    assert isinstance(e, SerialEvaluator)
    e.close()
    with pytest.raises(UserError, match="--workers must be >= 1"):
        make_evaluator("nofoot", config, workers=0)
