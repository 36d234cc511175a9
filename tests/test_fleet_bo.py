"""bo with the rig as a factor (issue 23 item 4): a per-rig offset learned beside the GP, states that resume exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hilgait.optimizer.bo import BayesOpt

pytestmark = pytest.mark.slow  # bo sessions of 24-32 tells: ~10 s of CPU


def walk(x: np.ndarray, rig: str, rng: np.random.Generator) -> float:
    """A smooth fitness, rig B walking every gait 10 lower, with a little trial noise."""
    return float(60.0 - 100.0 * np.sum((x - 0.4) ** 2) - (10.0 if rig == "B" else 0.0) + rng.normal(0.0, 0.5))


def session(bo: BayesOpt, gens: int, seed: int = 0) -> BayesOpt:
    rng = np.random.default_rng(seed)
    for g in range(gens):
        batch = bo.ask()
        rigs = ["A" if (g + k) % 2 == 0 else "B" for k in range(len(batch))]
        bo.label(rigs)
        bo.tell(batch, np.array([walk(x, r, rng) for x, r in zip(batch, rigs)]))
    return bo


def test_bo_learns_each_rigs_offset_and_predicts_at_the_rigs_mean() -> None:
    bo = session(BayesOpt(2, np.random.default_rng(1), pop=4, generations=8, candidates=300, local=100), 8)
    offsets = bo.rig_offsets()
    assert set(offsets) == {"A", "B"}
    assert abs((offsets["A"] - offsets["B"]) - 10.0) < 1.5, offsets  # the truth: 10 (noise 0.5 over 32 walks)
    assert abs(offsets["A"] + offsets["B"]) < 1e-9  # offsets from the rigs' mean
    mean, _ = bo.predict(np.array([[0.4, 0.4]]))
    assert abs(mean[0] - 55.0) < 3.0, mean  # the fleet's average at the optimum: 60 on A, 50 on B


def test_a_state_with_rigs_resumes_to_the_same_ask_and_an_unlabelled_one_has_no_offset() -> None:
    bo = session(BayesOpt(2, np.random.default_rng(2), pop=4, generations=6, candidates=200, local=50), 3)
    state = json.loads(json.dumps(bo.state()))
    again = BayesOpt.from_state(state)
    assert again.state() == state and np.array_equal(again.ask(), bo.ask())
    assert again.rig_offsets() == bo.rig_offsets()
    plain = BayesOpt(2, np.random.default_rng(2), pop=4, generations=6, candidates=200, local=50)
    rng = np.random.default_rng(0)
    for _ in range(3):
        batch = plain.ask()
        plain.tell(batch, np.array([walk(x, "A", rng) for x in batch]))
    assert plain.rig_offsets() == {} and "rigs" not in plain.state()  # one rig: the state as before
