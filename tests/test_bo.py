"""BayesOpt: exact resume, beats random search on a noisy peak, uses a prior, keeps failures out of the GP."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hilgait.errors import UserError
from hilgait.optimizer import BayesOpt, Prior, RandomSearch, make_optimizer, restore

CENTRE = np.array([0.3, 0.7, 0.45, 0.6, 0.25, 0.55])


def peak(x: np.ndarray) -> np.ndarray:
    """A 6-d peak of height 1: f(x) = exp(-||x - c||^2 / (2 * 0.35^2))."""
    return np.exp(-((np.atleast_2d(x) - CENTRE) ** 2).sum(axis=1) / (2 * 0.35**2))


def round_trip(opt: BayesOpt, **kw) -> BayesOpt:
    restored = restore(json.loads(json.dumps(opt.state(**kw))), **({"prior": opt.prior} if kw else {}))
    assert isinstance(restored, BayesOpt)
    return restored


def small_prior(dim: int = 6, m: int = 300, seed: int = 5) -> Prior:
    g = np.random.default_rng(seed).random((m, dim))
    return Prior(g, peak(g) - 3.0, source="test")


@pytest.mark.parametrize("with_prior", [False, True])
def test_resume_through_json_at_every_batch_is_bit_for_bit(with_prior):
    noise = np.random.default_rng(9)
    opt = BayesOpt(6, np.random.default_rng(4), pop=3, generations=6, initial=5, prior=small_prior() if with_prior else None)
    opt.inject([[0.5] * 6])
    for batch in range(5):
        restored = round_trip(opt)
        assert np.array_equal(restored.ask(), opt.ask())
        assert restored.state() == opt.state()
        x = opt.ask()
        f = peak(x) + 0.05 * noise.standard_normal(len(x))
        if batch == 2:
            f[1] = np.nan  # an infeasible genome is part of the state too
        opt.tell(x, f)
    restored = round_trip(opt)
    assert np.array_equal(restored.ask(), opt.ask()) and restored.best()[1] == opt.best()[1]
    if with_prior:  # the state may carry the prior's digest only; then the prior must be given back
        bare = round_trip(opt, prior_arrays=False)
        assert np.array_equal(bare.ask(), opt.ask())
        with pytest.raises(ValueError, match="needs its prior"):
            restore(json.loads(json.dumps(opt.state(prior_arrays=False))))
        with pytest.raises(ValueError, match="needs its prior"):
            restore(opt.state(prior_arrays=False), prior=small_prior(seed=6))


def test_ask_is_repeatable_and_genes_stay_in_the_cube():
    opt = make_optimizer("bo", 4, seed=2, pop=4, generations=4)
    for _ in range(4):
        x = opt.ask()
        assert np.array_equal(x, opt.ask()) and x.shape == (4, 4) and x.min() >= 0.0 and x.max() <= 1.0
        opt.tell(x, peak(np.hstack([x, x[:, :2]])))
    assert opt.stop()


@pytest.fixture(scope="module")
def plain_runs() -> dict[int, BayesOpt]:
    """bo without a prior on the 6-d peak (``run_peak``), seeds 0-2: ~9 s of CPU, shared by the two tests that only read them."""
    return {seed: run_peak(None, seed) for seed in range(3)}


@pytest.mark.slow  # 3 seeds x 40 evaluations, a GP fit a batch: ~10 s of CPU
def test_beats_random_search_on_a_noisy_6d_peak_in_40_evaluations(plain_runs: dict[int, BayesOpt]):
    """The true value of BO's claimed best vs random search's best observation, 3 seeds, noise sd 0.05."""
    bo_true, rs_true = [], []
    for seed in range(3):
        bo = plain_runs[seed]
        assert bo.trials == 40
        bo_true.append(peak(bo.best()[0])[0])
        noise = np.random.default_rng(100 + seed)
        noise.standard_normal(bo.trials)  # random search's noise follows bo's 40 draws, as when both ran in this loop
        rs = RandomSearch(6, np.random.default_rng(1000 + seed), pop=4, generations=10)
        seen, fit = [], []
        while not rs.stop():
            x = rs.ask()
            f = peak(x) + 0.05 * noise.standard_normal(len(x))
            rs.tell(x, f)
            seen.append(x)
            fit.append(f)
        rs_true.append(peak(np.vstack(seen)[np.argmax(np.concatenate(fit))])[0])
    assert np.mean(bo_true) > np.mean(rs_true) + 0.1, (bo_true, rs_true)
    assert min(bo_true) > 0.7


@pytest.mark.slow  # 3 seeds, with and without a 2,000-point prior: ~5 s of CPU
def test_a_prior_equal_to_the_truth_minus_a_constant_finds_the_optimum_in_12_evaluations():
    for seed in range(3):
        genomes = np.random.default_rng(50 + seed).random((2000, 6))
        prior = Prior(genomes, peak(genomes) - 3.0)
        best_candidate = peak(genomes).max()
        noise = np.random.default_rng(100 + seed)
        bo = BayesOpt(6, np.random.default_rng(seed), pop=4, budget=12, prior=prior)
        plain = BayesOpt(6, np.random.default_rng(seed), pop=4, budget=12)
        for opt in (bo, plain):
            while not opt.stop():
                x = opt.ask()
                opt.tell(x, peak(x) + 0.05 * noise.standard_normal(len(x)))
        assert bo.trials == 12 and bo.initial == 4
        assert peak(bo.best()[0])[0] >= 0.85 * best_candidate
        assert peak(bo.best()[0])[0] > peak(plain.best()[0])[0]


@pytest.mark.slow  # 2 seeds x 32 evaluations: ~6 s of CPU
def test_with_a_prior_bo_refines_past_the_best_candidate():
    """The prior's set alone would cap BO at its best candidate: local samples around the best posterior means go past it."""
    for seed in range(2):
        genomes = np.random.default_rng(60 + seed).random((300, 6))  # sparse: the peak lies between candidates
        prior = Prior(genomes, peak(genomes) - 3.0)
        noise = np.random.default_rng(200 + seed)
        bo = BayesOpt(6, np.random.default_rng(seed), pop=4, budget=32, prior=prior)
        while not bo.stop():
            x = bo.ask()
            bo.tell(x, peak(x) + 0.02 * noise.standard_normal(len(x)))
        off_set = [g for g in bo.X if not any(np.array_equal(g, c) for c in genomes)]
        assert off_set, "every ask was a candidate"
        assert peak(bo.best()[0])[0] > peak(genomes).max() + 0.02


def test_a_prior_state_saved_before_local_samples_resumes_as_it_was_asking_from_the_set():
    """A journal written before local samples joined the prior's set asks what it asked then, so its resume stays exact."""
    genomes = np.random.default_rng(61).random((300, 6))
    bo = BayesOpt(6, np.random.default_rng(0), pop=4, budget=24, prior=Prior(genomes, peak(genomes)))
    for _ in range(2):
        x = bo.ask()
        bo.tell(x, peak(x))
    old = json.loads(json.dumps(bo.state()))
    for key in ("local_with_prior", "fresh_with_prior", "explore", "explored"):  # that state is from before fresh candidates too
        del old[key]
    asked = restore(old).ask()
    assert all(any(np.array_equal(g, c) for c in genomes) for g in asked)
    assert np.array_equal(restore(json.loads(json.dumps(bo.state()))).ask(), bo.ask())


def test_infeasible_genomes_never_reach_the_gp_and_are_not_asked_again():
    genomes = np.random.default_rng(1).random((500, 6))
    prior = Prior(genomes, peak(genomes))
    opt = BayesOpt(6, np.random.default_rng(0), pop=4, generations=6, prior=prior, infeasible_radius=0.0)
    top = genomes[np.argmax(prior.mean)]
    failed, feasible = [], []
    while not opt.stop():
        x = opt.ask()
        assert not any(np.array_equal(g, b) for g in x for b in failed)  # a failed genome is never asked again
        bad = np.array([np.array_equal(g, top) for g in x])
        bad[-1] = True  # and one more failure per batch
        failed.extend(x[bad])
        feasible.extend(x[~bad])
        opt.tell(x, np.where(bad, np.nan, peak(x)))
        assert np.array_equal(opt._model.gp.X_train_, np.array(feasible))  # the GP sees exactly the feasible trials
        assert np.isfinite(opt._model.gp.y_train_).all()
    assert any(np.array_equal(top, b) for b in failed)
    assert len(opt.X_infeasible) == len(failed) and opt.trials == len(opt.X) + len(failed)
    assert not any(np.array_equal(opt.best()[0], b) for b in failed)
    state = json.loads(json.dumps(opt.state()))
    assert len(state["X_infeasible"]) == len(failed) and all(np.isfinite(state["y"]))


def test_infeasible_radius_keeps_candidates_away_and_other_optimizers_still_refuse_nan():
    opt = BayesOpt(2, np.random.default_rng(0), pop=4, generations=5, initial=4, infeasible_radius=0.2)
    x = opt.ask()
    opt.tell(x, np.array([np.nan, 0.1, 0.2, 0.3]))
    nxt = opt.ask()
    assert np.sqrt(((nxt - x[0]) ** 2).sum(axis=1)).min() > 0.2
    with pytest.raises(ValueError, match="infinite"):
        opt.tell(nxt, np.array([np.inf, 0, 0, 0]))
    ga = make_optimizer("ga", 2, seed=0, pop=4, generations=2)
    with pytest.raises(ValueError, match="NaN"):
        ga.tell(ga.ask(), np.array([np.nan, 0, 0, 0]))


def test_inject_takes_the_first_slots_of_the_next_ask():
    opt = BayesOpt(3, np.random.default_rng(0), pop=4, generations=6, initial=8)
    design = opt.design.copy()
    seeds = [[0.1, 0.2, 0.3], [0.9, 0.8, 0.7]]
    opt.inject(seeds)
    x = opt.ask()
    assert np.array_equal(x[:2], seeds) and np.array_equal(x[2:], design[2:4])  # in place of the first design points
    opt.tell(x, -((x - 0.5) ** 2).sum(axis=1))
    assert np.array_equal(opt.ask(), design[4:8])
    opt.tell(opt.ask(), -((opt.ask() - 0.5) ** 2).sum(axis=1))
    opt.inject([[0.5, 0.5, 0.5]])  # after the design: the rest of the batch is acquired around it
    restored = round_trip(opt)
    x = opt.ask()
    assert np.array_equal(x[0], [0.5, 0.5, 0.5]) and np.array_equal(restored.ask(), x)
    assert len({tuple(row) for row in x}) == 4
    with pytest.raises(ValueError, match="at most 3"):
        opt.inject([[0.5] * 3] * 4)


def test_best_is_the_posterior_mean_best_not_the_luckiest_trial():
    """A is walked 4 times (0.95 once by luck, then ~0.3); B 4 times at ~0.6. B is the best gait."""
    rng = np.random.default_rng(3)
    a, b = [0.2, 0.8], [0.7, 0.3]
    background = rng.random((24, 2))
    opt = BayesOpt(2, np.random.default_rng(0), pop=8, generations=5, initial=8)

    def truth(x):
        x = np.atleast_2d(x)
        return 0.6 * np.exp(-((x - b) ** 2).sum(axis=1) / 0.1) + 0.3 * np.exp(-((x - a) ** 2).sum(axis=1) / 0.1)

    batches = [
        (np.vstack([[a], [b], background[:6]]), None),
        (np.vstack([[a], [b], background[6:12]]), None),
        (np.vstack([[a], [b], background[12:18]]), None),
        (np.vstack([[a], [b], background[18:24]]), None),
    ]
    lucky = {0: 0.95}
    for i, (genomes, _) in enumerate(batches):
        opt.inject(genomes)
        x = opt.ask()
        f = truth(x) + 0.03 * rng.standard_normal(len(x))
        f[0] = lucky.get(i, f[0])
        opt.tell(x, f)
    assert opt.y.max() == 0.95 and np.array_equal(opt.X[np.argmax(opt.y)], a)
    genome, mean = opt.best()
    assert not np.array_equal(genome, a) and np.linalg.norm(genome - b) < 0.05  # B (or a background genome next to it)
    assert 0.5 < mean < 0.7
    assert opt.predict(np.array([a]))[0][0] < 0.5
    assert 0.01 < opt.noise_std < 0.4


def test_budget_initial_and_prior_are_checked():
    with pytest.raises(ValueError, match="initial design"):
        BayesOpt(9, np.random.default_rng(0), pop=4, budget=10, initial=12)
    with pytest.raises(ValueError, match="larger than the trial budget"):
        BayesOpt(9, np.random.default_rng(0), pop=8, budget=6)
    with pytest.raises(ValueError, match="genes"):
        BayesOpt(9, np.random.default_rng(0), prior=small_prior(dim=6))
    with pytest.raises(UserError, match="initial design"):  # through the settings: the user's budget
        make_optimizer("bo", 9, 0, 4, 2, initial=12)
    with pytest.raises(ValueError, match="only for the bo optimizer"):
        make_optimizer("ga", 6, 0, 8, 2, prior=small_prior())
    with pytest.raises(ValueError, match="finite"):
        Prior(np.random.default_rng(0).random((3, 2)), [0.0, np.nan, 1.0])
    # defaults: 2 dim rounded up to whole batches, at most half the budget; one batch with a prior
    assert BayesOpt(9, np.random.default_rng(0), pop=4, generations=25).initial == 20
    assert BayesOpt(9, np.random.default_rng(0), pop=4, generations=5).initial == 8
    assert BayesOpt(6, np.random.default_rng(0), pop=4, generations=5, prior=small_prior()).initial == 4
    # a budget that is not a whole number of batches: the last batch is smaller
    opt = BayesOpt(2, np.random.default_rng(0), pop=4, budget=10)
    sizes = []
    while not opt.stop():
        x = opt.ask()
        sizes.append(len(x))
        opt.tell(x, -((x - 0.5) ** 2).sum(axis=1))
    assert sizes == [4, 4, 2] and opt.trials == 10


def test_state_json_size_with_a_2000_point_prior():
    genomes = np.random.default_rng(0).random((2000, 9))
    opt = BayesOpt(9, np.random.default_rng(0), pop=4, generations=5, prior=Prior(genomes, genomes.sum(axis=1)))
    full, bare = len(json.dumps(opt.state())), len(json.dumps(opt.state(prior_arrays=False)))
    assert 300_000 < full < 600_000 and bare < 5_000


# ---------------------------------------------------------------- the prior's weight (issue 22 item 1)

BEFORE_WEIGHT = Path(__file__).parent / "data" / "bo_state_before_weight.json"
# The fixtures were made on another machine. An ask is one of bo's candidates, copied (an rng draw, or a walked genome plus a
# drawn step, clipped), so it is the same to the bit unless the GP's expected improvement (LAPACK) changes its argmax,
# which moves the ask by more than 1e-2 (what the LOO test below sees a real change do). best and the weight are GP
# posterior means and a GLS fit: they differ from the fixtures by <= 1.6e-15 here, and telling every fitness one ulp
# higher moves them by <= 1.7e-15 (measured 25 Dec on all three fixtures). 1e-9 is far above that noise and far below
# a change of behaviour.
LAPACK_TOLERANCE = 1e-9


@pytest.mark.parametrize("case", ["prior", "no_prior"])
def test_a_state_saved_before_the_weight_and_observe_resumes_as_the_old_code_asked(case):
    """The fixture: bo.py before the weight (commit 32ae2a3), 4 batches told; then two more, each next ask recorded.
    Restored by today's code it asks the same, keeps a = 1 and b = the residuals' mean, and observes nothing."""
    data = json.loads(BEFORE_WEIGHT.read_text())["cases"][case]
    state = data["state"]
    assert "learn_weight" not in state and "X_seen" not in state
    bo = restore(state)
    assert isinstance(bo, BayesOpt) and not bo.learn_weight and bo.observed is None
    with pytest.raises(ValueError, match="before observe"):
        bo.observe(bo.X[:1], bo.y[:1])
    for k, asked in enumerate(data["asks"]):
        np.testing.assert_allclose(bo.ask(), np.array(asked), rtol=0, atol=LAPACK_TOLERANCE)
        m = bo._model
        res = bo.y - (bo.prior.at(bo.X) if bo.prior is not None else 0.0)
        assert m is not None and m.weight == 1.0 and m.offset == float(res.mean())  # for the whole session
        if k < len(data["fitnesses"]):
            bo.tell(np.array(asked), np.array(data["fitnesses"][k]))
            again = json.loads(json.dumps(bo.state()))
            assert again["learn_weight"] is False and "X_seen" not in again  # saved again, still a state from before
    assert bo.best()[1] == pytest.approx(data["best"], abs=LAPACK_TOLERANCE)
    if case == "prior":
        assert bo.prior_weight == 1.0 and bo.learn_weight is False


def _replays_as_recorded(bo: BayesOpt, data: dict, flag: str) -> None:
    """A state saved before ``flag`` existed asks what it asked then (within LAPACK's tolerance), is told what it was, never
    gains the flag, and ends at the recorded best and weight."""
    for k, asked in enumerate(data["asks"]):
        np.testing.assert_allclose(bo.ask(), np.array(asked), rtol=0, atol=LAPACK_TOLERANCE)
        if k < len(data["fitnesses"]):
            bo.tell(np.array(asked), np.array(data["fitnesses"][k]))
            assert flag not in json.loads(json.dumps(bo.state()))
    assert bo.best()[1] == pytest.approx(data["best"], abs=LAPACK_TOLERANCE)
    assert bo.prior_weight == pytest.approx(data["weight"], abs=LAPACK_TOLERANCE)


def run_peak(prior: Prior | None, seed: int, budget: int = 40, **kw) -> BayesOpt:
    """bo on the 6-d peak, noise sd 0.05, batches of 4."""
    noise = np.random.default_rng(100 + seed)
    bo = BayesOpt(6, np.random.default_rng(seed), pop=4, budget=budget, prior=prior, **kw)
    while not bo.stop():
        x = bo.ask()
        bo.tell(x, peak(x) + 0.05 * noise.standard_normal(len(x)))
    return bo


@pytest.mark.slow  # 3 seeds x 2 runs of 40 evaluations: ~20 s of CPU
def test_a_prior_that_is_noise_fades_to_weight_zero_and_bo_matches_no_prior(plain_runs: dict[int, BayesOpt]):
    """The prior: the peak's values shuffled over the candidates (the right range, no rank agreement; 3 seeds, 40 trials).
    Both runs get the same 12-trial initial design size (the default without a prior), so the model is what differs."""
    with_prior, without, weights = [], [], []
    for seed in range(3):
        genomes = np.random.default_rng(50 + seed).random((2000, 6))
        shuffled = Prior(genomes, peak(genomes)[np.random.default_rng(70 + seed).permutation(len(genomes))])
        bo = run_peak(shuffled, seed, initial=12)
        plain = plain_runs[seed]
        assert plain.initial == 12
        weights.append(bo.prior_weight)
        with_prior.append(peak(bo.best()[0])[0])
        without.append(peak(plain.best()[0])[0])
    assert max(weights) < 0.3 and np.mean(weights) < 0.15, weights
    assert abs(np.mean(with_prior) - np.mean(without)) < 0.1, (with_prior, without)  # the seeds' spread is ~0.05


@pytest.mark.slow  # 3 seeds x 40 evaluations: ~11 s of CPU
def test_a_perfect_prior_keeps_its_weight_and_an_old_one_keeps_a_equal_1():
    """The prior: the truth minus 3 (2,000 candidates, noise sd 0.05, 3 seeds, 40 trials): a stays near 1 on the mean.
    The weight by leave-one-out likelihood is the noisier estimate (it weighs the walked gaits' local differences, here
    mostly walk noise): 0.97 / 0.53 / 1.06 where the marginal likelihood's was 0.96-1.0; the claims are as good."""
    weights, found = [], []
    for seed in range(3):
        genomes = np.random.default_rng(50 + seed).random((2000, 6))
        bo = run_peak(Prior(genomes, peak(genomes) - 3.0), seed)
        weights.append(bo.prior_weight)
        found.append(peak(bo.best()[0])[0])
        assert bo.prior_rank_correlation() > 0.0
    assert min(weights) > 0.5 and np.mean(weights) > 0.8, weights
    assert min(found) > 0.85, found


def test_the_weight_is_the_gls_solution_clipped_at_zero():
    """prior_weight against the normal equations written out, and a prior anti-correlated with y gets a = 0."""
    from hilgait.optimizer.bo import WEIGHT_PRIOR, make_kernel, prior_weight

    rng = np.random.default_rng(0)
    X = rng.random((15, 3))
    K = make_kernel(3, [0.0, -0.5, -0.5, -0.5, np.log(0.05)])(X)
    p = rng.standard_normal(15)
    y = 0.6 * p + 2.0 + 0.1 * rng.standard_normal(15)
    a, b, s = prior_weight(K, p, y)
    H = np.column_stack([p, np.ones(15)])
    Ki = np.linalg.inv(K + 1e-10 * np.eye(15)) / s**2
    prec = np.diag([1.0 / WEIGHT_PRIOR[1] ** 2, 0.0])
    expected = np.linalg.solve(H.T @ Ki @ H + prec, H.T @ Ki @ y + prec @ [WEIGHT_PRIOR[0], 0.0])
    assert s == pytest.approx(float((y - a * p).std()), rel=1e-12)
    np.testing.assert_allclose([a, b], expected, rtol=1e-6)  # the fixed point in s is reached
    assert 0.4 < a < 0.8 and b == pytest.approx(2.0, abs=0.2)
    a, b, _ = prior_weight(K, p, -3.0 * p + 0.1 * rng.standard_normal(15))
    assert a == 0.0


# ---------------------------------------------------------------- observe (issue 22 item 3)

def test_observed_walks_join_at_the_next_tell_outside_the_budget_and_resume_exactly():
    bo = BayesOpt(6, np.random.default_rng(2), pop=4, budget=16, initial=4)
    x = bo.ask()
    bo.tell(x, peak(x))
    asked = bo.ask()
    elite = bo.best()[0]
    _, sd_before = bo.predict(elite)
    bo.observe(np.vstack([elite, elite]), peak(np.vstack([elite, elite])))
    assert bo.observed == 2 and bo.seen_told == 0
    assert np.array_equal(bo.ask(), asked)  # the pending ask does not change (the session journaled it)
    restored = round_trip(bo)  # mid-batch: the waiting walks are in the state
    assert restored.observed == 2 and np.array_equal(restored.ask(), asked) and restored.state() == bo.state()
    for opt in (bo, restored):
        opt.tell(asked, peak(asked))
    assert bo.trials == 8 and bo.seen_told == 2 and len(bo._model.gp.X_train_) == 10  # in the model, not in the budget
    assert bo.predict(elite)[1] < sd_before
    assert np.array_equal(restored.ask(), bo.ask()) and restored.state() == round_trip(bo).state()
    with pytest.raises(ValueError, match="finite"):
        bo.observe(elite[None], np.array([np.nan]))


def test_a_drifting_reference_left_out_of_the_fit_does_not_inflate_the_noise():
    """24 trials with noise sd 0.05 plus 12 walks of one reference gait drifting 0.2 -> 0.8 (a battery going flat)."""
    rng = np.random.default_rng(4)
    X = rng.random((24, 6))
    y = peak(X) + 0.05 * rng.standard_normal(24)
    ref = np.full((12, 6), 0.5)
    drift = np.linspace(0.2, 0.8, 12)
    noise = {}
    for in_fit in (True, False):
        bo = BayesOpt(6, np.random.default_rng(0), pop=24, budget=48, initial=24)
        bo.inject(X)
        bo.observe(ref, drift, noise=in_fit)
        bo.tell(bo.ask(), y)
        noise[in_fit] = bo.noise_std
    assert noise[False] < 0.1 and noise[True] > 1.5 * noise[False], noise


# ---------------------------------------------------------------- a prior that fades gives back bo without one (issue 22)

BEFORE_FRESH = Path(__file__).parent / "data" / "bo_state_before_fresh.json"


def corner_prior(seed: int) -> Prior:
    """A useless prior: 400 candidates confined to the corner [0, 0.3]^6, the peak's values shuffled over them."""
    genomes = 0.3 * np.random.default_rng(50 + seed).random((400, 6))
    return Prior(genomes, peak(genomes)[np.random.default_rng(70 + seed).permutation(400)], source="corner")


@pytest.mark.slow  # 3 seeds x 40 evaluations (the no-prior runs shared with the tests above): ~18 s of CPU
def test_a_useless_corner_prior_fades_and_bo_explores_as_without_one(plain_runs: dict[int, BayesOpt]):
    """Criterion: the true value of the claim, mean over 3 seeds, within 0.1 of bo without a prior (the seeds' spread
    is ~0.05), and every seed above 0.4 (bo before the fix claimed 0.89, 0.09 and 0.08 here: it searched the corner; with
    the weight by marginal likelihood 0.84 / 0.81 / 0.62, by leave-one-out likelihood 0.91 / 0.98 / 0.46: seed 2's weight,
    weakly identified off the corner, stays near its hyperprior's 1, so fewer design points; 0.94 at 60 trials)."""
    with_prior, without = [], []
    for seed in range(3):
        bo = run_peak(corner_prior(seed), seed)
        assert bo.fresh_with_prior and bo.explored > 0  # the space-filling design came back as the weight fell
        assert not all((g <= 0.3).all() for g in bo.X)  # it left the corner
        with_prior.append(peak(bo.best()[0])[0])
        without.append(peak(plain_runs[seed].best()[0])[0])
    assert np.mean(with_prior) > np.mean(without) - 0.1, (with_prior, without)
    assert min(with_prior) > 0.4, with_prior


@pytest.mark.slow  # 3 seeds x 2 runs of 10 evaluations, a 2,000-point prior: ~5 s of CPU
def test_a_perfect_prior_is_still_ahead_of_no_prior_at_10_trials():
    """The prior: the true peak at 2,000 uniform candidates (a ~ 1: no exploration replaces its picks)."""
    for seed in range(3):
        genomes = np.random.default_rng(50 + seed).random((2000, 6))
        bo = run_peak(Prior(genomes, peak(genomes)), seed, budget=10)
        plain = run_peak(None, seed, budget=10)
        assert bo.explored == 0, bo.prior_weight
        assert peak(bo.best()[0])[0] > peak(plain.best()[0])[0] + 0.1, (peak(bo.best()[0]), peak(plain.best()[0]))


def test_a_state_saved_before_fresh_candidates_resumes_as_the_old_code_asked():
    """The fixture: bo.py of fa3228d (the learned weight, before fresh candidates), 3 batches told, then each next ask.
    Restored by today's code it asks the same (the prior's set and local samples only, no exploration), and saved
    again it is still a state from before."""
    data = json.loads(BEFORE_FRESH.read_text())
    assert "fresh_with_prior" not in data["state"] and data["state"]["learn_weight"] is True
    bo = restore(data["state"])
    assert isinstance(bo, BayesOpt) and not bo.fresh_with_prior and len(bo.explore) == 0
    _replays_as_recorded(bo, data, "fresh_with_prior")


def test_exploration_grows_as_the_weight_falls_and_the_prior_off_its_set_reverts_to_its_mean():
    from hilgait.optimizer.bo import explore_count
    from hilgait.optimizer.gp import kriged_prior, matern52, prior_field

    assert [explore_count(4, a) for a in (1.3, 1.0, 0.8, 0.75, 0.5, 0.25, 0.1, 0.0, -0.2)] == [0, 0, 0, 1, 2, 3, 3, 4, 4]
    rng = np.random.default_rng(0)
    genomes = rng.random((300, 3))
    smooth = np.exp(-((genomes - 0.5) ** 2).sum(axis=1) / 0.2)
    mu, var, length = prior_field(genomes, smooth)
    assert mu == pytest.approx(smooth.mean()) and var == pytest.approx(smooth.var()) and length > 0.2
    _, _, short = prior_field(genomes, rng.permutation(smooth))  # neighbours that disagree: no correlation length
    assert short < 0.05
    m, v = kriged_prior(genomes, smooth, (mu, var, length), genomes[:5])
    assert np.array_equal(m, smooth[:5]) and np.array_equal(v, np.zeros(5))  # exact on the set
    far = np.array([[0.5, 0.5, 0.5 + d] for d in (0.0, 0.02, 0.2)]) + 10.0  # far off the set: the field's mean, all its variance
    m, v = kriged_prior(genomes, smooth, (mu, var, length), far)
    np.testing.assert_allclose(m, mu, atol=1e-12)
    np.testing.assert_allclose(v, var, rtol=1e-12)
    x = genomes[:1] + 0.05  # near the set: simple kriging on the 8 nearest candidates, written out
    near = np.argsort(((genomes - x) ** 2).sum(axis=1))[:8]
    dist = np.linalg.norm(genomes[near][:, None] - genomes[near][None], axis=-1)
    r = matern52(np.linalg.norm(genomes[near] - x, axis=1), length)
    w = np.linalg.solve(matern52(dist, length) + 1e-6 * np.eye(8), r)
    m, v = kriged_prior(genomes, smooth, (mu, var, length), x)
    assert m[0] == pytest.approx(mu + w @ (smooth[near] - mu), rel=1e-9) and v[0] == pytest.approx(var * (1 - w @ r), rel=1e-9)
    assert abs(m[0] - float(np.exp(-((x - 0.5) ** 2).sum() / 0.2))) < 0.05  # and it interpolates the smooth field


# ---------------------------------------------------------------- a prior right far away and wrong near its top (issue 22)

BEFORE_LOO = Path(__file__).parent / "data" / "bo_state_before_loo.json"


def shuffled_top_prior(seed: int) -> Prior:
    """Right far from the peak, wrong near it: the truth at 2,000 candidates, its values above 0.5 shuffled among those
    (~2.5 % of the set: the prior separates the peak from the plain but ranks the gaits near the top at random)."""
    genomes = np.random.default_rng(50 + seed).random((2000, 6))
    f = peak(genomes)
    top = np.flatnonzero(f > 0.5)
    f[top] = f[top][np.random.default_rng(70 + seed).permutation(len(top))]
    return Prior(genomes, f, source="shuffled-top")


@pytest.mark.slow  # 3 seeds x 2 runs of 60 evaluations: ~10 s of CPU with one BLAS thread (make test's; ~60 s with two)
def test_a_prior_that_misranks_its_top_ends_within_noise_of_no_prior():
    """Criterion: the claim's true value at 60 trials, mean over 3 seeds, within 0.1 of bo without a prior (the seeds'
    spread is ~0.05-0.1). With the weight by marginal likelihood (before ``loo_weight``) it was 0.65 / 0.82 / 0.81 against
    0.96 / 0.94 / 0.94 (0.19 below): a stayed 0.55-0.85 and bo never walked a gait above 0.83."""
    with_prior, without = [], []
    for seed in range(3):
        bo = run_peak(shuffled_top_prior(seed), seed, budget=60)
        assert bo.loo_weight
        with_prior.append(peak(bo.best()[0])[0])
        without.append(peak(run_peak(None, seed, budget=60).best()[0])[0])
    assert np.mean(with_prior) > np.mean(without) - 0.1, (with_prior, without)


def test_the_loo_weight_solves_the_leave_one_out_likelihood_written_out():
    """At prior_weights(loo=True)'s (a, b, s), the gradient of sum_i (y_i - mu_-i)^2 / (2 s^2 v_-i) + (a - 1)^2 / 2 in (a, b)
    is 0, with mu_-i, v_-i each point's GP prediction from the others (the mean a p + b, n separate solves); and a
    prior that ranks nearby points wrongly gets less weight by LOO than by the marginal likelihood."""
    from hilgait.optimizer.gp import WEIGHT_PRIOR, make_kernel, prior_weights

    rng = np.random.default_rng(1)
    X = rng.random((15, 3))
    K = make_kernel(3, [0.0, -0.7, -0.7, -0.7, np.log(0.05)])(X) + 1e-10 * np.eye(15)
    smooth = np.exp(-((X - 0.5) ** 2).sum(axis=1) / 0.3)
    p = smooth + 0.3 * rng.standard_normal(15)  # the large scale right, each point's detail wrong
    y = smooth + 0.05 * rng.standard_normal(15)
    a, beta, s = prior_weights(K, p, y, loo=True)
    b = float(beta[0])

    def gradient(a: float, b: float) -> np.ndarray:
        g = np.array([(a - WEIGHT_PRIOR[0]) / WEIGHT_PRIOR[1] ** 2, 0.0])
        for i in range(15):
            o = np.arange(15) != i
            k = np.linalg.solve(K[np.ix_(o, o)], K[o, i])
            e = y[i] - a * p[i] - b - k @ (y[o] - a * p[o] - b)  # the LOO residual
            v = K[i, i] - K[o, i] @ k
            de = np.array([-(p[i] - k @ p[o]), -(1.0 - k.sum())])
            g += e * de / (s**2 * v)
        return g

    assert 0.0 < a < 1.0 and s == pytest.approx(float((y - a * p).std()), rel=1e-12)
    scale = np.abs(gradient(a + 0.01, b + 0.01)).max()  # the gradient 0.01 away: the size a missed optimum would show
    assert np.abs(gradient(a, b)).max() < 1e-3 * scale, (gradient(a, b), scale)  # 0 up to the fixed point in s
    assert a < prior_weights(K, p, y)[0]  # the marginal likelihood trusts the wrong detail more


def test_a_state_saved_before_the_loo_weight_resumes_as_the_old_code_asked():
    """The fixture: bo.py of eb37f18 (fresh candidates, the weight by marginal likelihood), a displaced prior, 4 batches
    told (one NaN), then each next ask. Restored by today's code it asks the same and keeps the old weight; saved again it
    is still a state from before; with the LOO weight the same state would ask otherwise."""
    data = json.loads(BEFORE_LOO.read_text())
    assert "loo_weight" not in data["state"] and data["state"]["fresh_with_prior"] is True
    bo = restore(data["state"])
    assert isinstance(bo, BayesOpt) and not bo.loo_weight
    _replays_as_recorded(bo, data, "loo_weight")
    loo = restore(data["state"])
    loo.loo_weight = True
    loo._refresh()
    assert np.abs(loo.ask() - np.array(data["asks"][0])).max() > 0.01
    fresh = BayesOpt(4, np.random.default_rng(0), pop=3, budget=12, prior=bo.prior)
    assert fresh.loo_weight and json.loads(json.dumps(fresh.state()))["loo_weight"] is True
    assert restore(json.loads(json.dumps(fresh.state()))).loo_weight
