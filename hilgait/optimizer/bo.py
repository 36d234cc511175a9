"""Bayesian optimization for small, noisy trial budgets (batch ask/tell, exact JSON resume).

A rig trial costs ~17.5 s and the same gait walks differently each time, so
the optimizer must learn from every trial and must not believe the luckiest
one. The model is a Gaussian process (scikit-learn's
``GaussianProcessRegressor``, no hand-written GP algebra):

    k(x, x') = c * Matern_5/2(x, x'; l_1..l_n) + s^2 * [x = x']      (ARD, learned noise s^2)

on standardized targets (what ``normalize_y`` does, done here so the noise
level is known in fitness units), with the amplitude, the n length scales (in
units of the genome cube's side) and the noise bounded (``AMPLITUDE_BOUNDS``,
``LENGTH_BOUNDS``, ``NOISE_BOUNDS``). Matern 5/2 rather than the RBF: gait
fitness is continuous but not infinitely smooth (a foot that starts to scuff).
The hyperparameters are MAP estimates: scikit-learn's marginal likelihood
through its ``optimizer`` hook plus log-normal hyperpriors (``LENGTH_PRIOR``,
``NOISE_PRIOR``). Maximum likelihood on tens of noisy trials flips between
interpolating the noise (s^2 -> 0, short length scales) and the smooth
explanation, and then BO did worse than random search on a noisy 6-d peak
(docs/optimizer.md has the numbers). Each fit starts from the previous
hyperparameters plus ``restarts`` random starts and uses the last ``FIT_MAX``
feasible trials (the posterior uses all); there is no fit while the next batch
is all initial design.

**Several rigs (the rig as a factor).** Told which rig walked each trial and
check (``label`` before a ``tell``, ``observe(..., rigs=)``), with walks of two
or more rigs the offset is per rig: ``y = a prior(x) + b + c_rig + GP``, ``c``
of the first rig by name 0, the others columns of ``H`` with a flat prior, the
same GLS (without a prior: ``a = 1``, the same GLS on ``y``); a new genome is
predicted at the rigs' mean offset, so the model looks for the gait that
walks best on the fleet, and ``rig_offsets`` says how far each rig is from
it. States without rig labels (one rig, or saved before) resume exactly.

**Prior (Intelligent Trial and Error, Cully et al. 2015).** With a ``Prior``
(m genomes and the twin's predicted fitness of each), the model is
``y(x) = a prior(x) + b + GP residual`` and the posterior mean is
``a prior(x) + b + mu_r(x)``: far from any trial the twin's ranking decides,
near trials the robot's. The prior's **weight** ``a >= 0`` and the offset
``b`` are learned (R&W sec. 2.7, explicit basis functions): given the kernel,
their MAP under a hyperprior ``a ~ N(1, 1)`` (``WEIGHT_PRIOR``; ``b``
flat) is the generalized least squares solution
``[a b] = (H^T K^-1 H + B^-1)^-1 (H^T K^-1 y + B^-1 [1 0])``, ``H = [prior(X) 1]``,
``K`` the GP's covariance (kernel plus noise, in fitness units), clipped at
``a = 0`` (then ``b`` is the GLS mean). ``prior_weight`` solves it, a pure
function of (X, y, theta), so resume stays exact; each fit takes the
residual of the weight at the previous hyperparameters, and the posterior the
weight at the new ones (one coordinate-ascent sweep per tell). A prior that
ranks gaits like the robot keeps ``a`` near 1; one that ranks them no better
than chance fades to ``a -> 0`` and bo behaves as without it (next paragraph
but one: the candidates and the design come back too). A state saved before the weight (no ``learn_weight`` key) keeps
``a = 1`` and ``b`` the residuals' mean for the whole session, the model it was saved with.

**The weight by leave-one-out likelihood** (``loo_weight``). The marginal
likelihood kept ``a ~ 1`` for a prior right on the large scale (it tells
walking from falling gaits) and wrong near its top, where the gaits bo walks
differ by less than the twin's error (the outside rig's fitted twin: ``a`` 0.95-1.02
while its Spearman rho over the walked gaits was 0.14 / 0.17 / -0.36): bo
trusted its ranking there and got no exploration. So ``a`` and ``b`` maximize
instead the walked points' leave-one-out predictive likelihood plus the same
hyperprior (R&W sec. 5.4.2; closed form, ``gp.prior_weights(loo=True)``): the
same GLS with ``K^-1`` replaced by ``K^-1 Q K^-1``, ``Q = diag(1 / [K^-1]_ii)``,
which weighs what each walked gait's neighbours cannot predict, so a prior that
misranks nearby walked gaits loses weight. It is the noisier estimate for a
good prior (on a noisy peak one seed's ``a`` was 0.53 where the marginal
likelihood's was ~1; the claims were as good). States saved before (no
``loo_weight`` key) keep the marginal likelihood's weight.
The session never waits on the twin, so off the set the
prior is its nearest candidate's value (piecewise constant: near a walked
genome the GP's residual, learned from the robot, decides). The candidates
of each ask are the prior's set (without a prior: ``candidates`` uniform
samples of the cube) plus ``local`` Gaussian perturbations (sigma 0.01, 0.03,
0.1 per gene) of the three observed genomes with the best posterior mean:
2,000 points leave the incumbent's neighbourhood empty in 9-d (the nearest is
~0.4 away), and once the model is good that is where the expected improvement
is. With a prior the set alone caps BO at the best candidate the robot can
walk: on the soft reality rig every prior run claimed the same candidate
(0.785 m/s re-walked) for 400 trials while BO without a prior refined past it
(docs/benchmarks.md, "Few-trial optimization"); a state saved before that
change (no ``local_with_prior`` key) resumes without them, the candidates it was saved with. The
session should put injected genomes in the candidate set.

**A prior that fades gives back bo without one** (``fresh_with_prior``). With
the prior's set alone a useless prior, even at ``a = 0``, kept bo in the set's
region (a corner prior on a 6-d peak: claims of 0.89 / 0.09 / 0.08 where bo
without a prior claims 0.85 / 0.86 / 0.77). So, once there is a model, every
ask adds ``candidates`` fresh uniform samples beside the set, and the prior off
its set is simple kriging on its 8 nearest candidates in a stationary field
fitted to the set (``gp.prior_field``, ``gp.kriged_prior``): it reverts to the
prior's mean where the set says nothing (a shuffled prior's field has no
correlation length: every fresh point gets the mean), and its variance ``v``
enters the latent variance as ``a^2 v q``, ``q = min(1, sd_r^2 / c)`` the share
of the residual's variance the walks left (walks near x tell the prior's error
there too). And the early batches explore as the weight falls: while
``trials < initial + n0`` (n0: bo without a prior's design size), a batch of k
free slots starts with ``explore_count = floor(k (1 - a))`` points of a Latin
hypercube of n0 points drawn at construction (a >= 0.75 in batches of 4:
today's prior-first batches; a = 0: the design bo without a prior walks). A
state saved before (no ``fresh_with_prior`` key), and ``learn_weight=False``,
keep the prior's set, the nearest candidate's value and no exploration.

**Acquisition: expected improvement** over the candidates,
``EI(x) = (mu - f*) Phi(z) + sigma phi(z)``, ``z = (mu - f*) / sigma``, with
sigma the latent (noise-free) posterior std and the incumbent ``f*`` the best
posterior *mean* over the observed genomes (the "plug-in" noisy EI: a lucky
trial does not raise the bar). EI needs no tuning constant (UCB's beta) and
is the robust default for budgets of tens of trials. A batch of k is picked
greedily with the Kriging believer: each pick (and each injected or design
genome of the same batch) is added as a fantasy observation at its posterior
mean, with the kernel hyperparameters fixed (``optimizer=None``: one
Cholesky per pick, no refit), which shrinks sigma around it so the next pick
goes elsewhere.

**Initial design** (``initial`` trials, chosen without the model): without a
prior a Latin hypercube (seeded); with a prior its best half of the
candidates, each at least ``0.1 * sqrt(n)`` from the others (ITE's first
trial is the map's best), and candidates at evenly spaced ranks of the rest
(``prior_design``: the weight is learned only from gaits the prior rates
differently). Defaults: without a prior max(2n, k) rounded up to whole
batches, at most half the budget (and at least one batch); with a prior one
batch. Injected genomes take the first slots of the next ask (at the start:
the initial design's first points).

**Failed trials.** ``tell`` takes NaN as "this genome failed for reasons of
its own" (infeasible; ``accepts_infeasible = True``; every optimizer checks a
tell with ``base.check_tell``, bo with ``infeasible_ok=True``, the others
refuse NaN). Such genomes never reach the GP: they are kept in the state and
no later candidate within ``infeasible_radius`` (Euclidean, genome units) of
one is asked. They count against the budget.

**Walks it did not ask for** (``observe``): a rig session's elite and
reference re-walks are walks of known genomes; ``observe`` keeps them and the
next ``tell`` adds them to the GP's data (the budget counts told trials only;
``ask`` does not change before that tell). ``noise=False`` keeps walks out of
the hyperparameter fit (the reference gait: its spread over a session is the
battery's and the servos' drift as much as a walk's noise, and drift is not
modelled), in the posterior all the same. The claim (``best``), the
incumbent and the local samples stay among the told trials. A state saved
before ``observe`` (no ``X_seen`` key) observes nothing for the whole session
(``observed`` is None).

**Exact resume.** ``state()`` holds the observations (X, y), the observed walks, the infeasible
genomes, the initial design, pending injections, the fitted hyperparameters
theta (log scale, as scikit-learn's ``kernel.theta``), the seed of the next
ask's candidates and the Generator's state. Every fit's random restarts take
their ``random_state`` from that Generator. ``from_state`` does not re-run
the optimizer: it rebuilds the posterior from (X, y, theta) with
``optimizer=None``, the same code path ``tell`` uses after its fit, so the
next ask is the same bit for bit and restoring costs one Cholesky. The prior
is in the state (m = 2,000, n = 9: ~0.4 MB of JSON) or, with
``state(prior_arrays=False)``, only its digest, and then ``from_state`` needs
the same ``Prior`` again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilgait.optimizer.base import budget_stop, check_adopt, check_inject, check_state, check_tell, rng_from_state, rng_state, to_list
from hilgait.optimizer.design import DESIGN_SPREAD, default_initial, latin_hypercube, prior_design, spread_top
from hilgait.optimizer.gp import (
    JITTER,
    WEIGHT_PRIOR,
    SpreadKernel,
    _spread,
    expected_improvement,
    fit_theta,
    kriged_prior,
    make_kernel,
    posterior,
    predict_latent,
    prior_field,
    prior_weight,
    prior_weights,
)
from hilgait.optimizer.prior import Prior, sq_dist

__all__ = ["JITTER", "WEIGHT_PRIOR", "BayesOpt", "make_kernel", "prior_weight"]

MIN_FIT = 3  # feasible observations before the hyperparameters are fitted (theta0 until then)
FIT_MAX = 150  # the hyperparameters are fitted on the most recent FIT_MAX feasible observations (the posterior uses all)
LOCAL_SIGMAS = (0.01, 0.03, 0.1)


def explore_count(free: int, weight: float) -> int:
    """Space-filling points in an early batch of ``free`` acquired slots: floor(free (1 - a)), a clipped to [0, 1]
    (a good prior, a >= 0.75 in batches of 4, keeps its prior-first batches; a = 0 explores as bo without a prior)."""
    return int(math.floor(free * (1.0 - min(max(weight, 0.0), 1.0)) + 1e-9))

@dataclass(frozen=True)
class _Model:
    gp: Any  # GaussianProcessRegressor on the standardized residuals
    weight: float  # y = weight * prior(x) + offset + scale * r (weight 1 without learning it; no prior: prior(x) = 0)
    offset: float
    scale: float
    mean_at_obs: np.ndarray  # posterior mean (fitness units) at the observed genomes
    extra: Any = None  # an ensemble prior's SpreadKernel, in the posterior's kernel (None: one twin, or no prior)


class BayesOpt:
    """GP Bayesian optimization maximizing fitness over [0, 1]^dim; see the module docstring."""

    kind = "bo"
    accepts_infeasible = True  # tell() takes NaN for a genome that failed for reasons of its own

    def __init__(
        self,
        dim: int,
        rng: np.random.Generator,
        pop: int = 4,
        generations: int = 10,
        *,
        budget: int | None = None,
        initial: int | None = None,
        prior: Prior | tuple[np.ndarray, np.ndarray] | None = None,
        candidates: int = 2000,
        local: int = 500,
        restarts: int = 1,
        infeasible_radius: float = 0.05,
        learn_weight: bool = True,
    ) -> None:
        """``pop`` is the batch size k; the budget is ``budget`` trials, else ``pop * generations``.

        ``learn_weight=False``: the prior at full weight (a = 1, b the residuals' mean), as states from before the weight.
        """
        if dim < 1 or pop < 1 or generations < 1:
            raise ValueError(f"dim, pop and generations must be >= 1, got {dim}, {pop}, {generations}")
        budget = pop * generations if budget is None else int(budget)
        if pop > budget:
            raise ValueError(f"pop {pop} is larger than the trial budget {budget}")
        if prior is not None and not isinstance(prior, Prior):
            prior = Prior(*prior)
        if prior is not None and prior.dim != dim:
            raise ValueError(f"the prior's genomes have {prior.dim} genes, the optimizer {dim}")
        initial = default_initial(dim, pop, budget, prior is not None) if initial is None else int(initial)
        if not 1 <= initial <= budget:
            raise ValueError(f"the initial design ({initial} trials) must be >= 1 and within the trial budget ({budget})")
        if candidates < 1 or local < 0 or restarts < 0 or infeasible_radius < 0:
            raise ValueError("candidates >= 1, local >= 0, restarts >= 0 and infeasible_radius >= 0 are required")
        self.dim, self.pop, self.budget, self.initial = dim, pop, budget, initial
        self.learn_weight = bool(learn_weight)  # False for states saved before the prior's weight was learned
        self.generations = math.ceil(budget / pop)
        self.prior = prior
        self.candidates, self.local, self.restarts, self.infeasible_radius = int(candidates), int(local), int(restarts), float(infeasible_radius)
        self.local_with_prior = True  # False only for states saved before local samples joined a prior's set (their resume stays exact)
        self.observes = True  # False for states saved before observe(): such a session observes nothing
        self.fresh_with_prior = self.learn_weight  # False for states saved before (and learn_weight=False): the prior's set only
        self.loo_weight = self.fresh_with_prior  # the weight by leave-one-out likelihood; False for states saved before
        self.rng = rng
        if prior is None:
            self.design = latin_hypercube(initial, dim, rng)
        else:
            self.design = prior_design(prior, initial, self.learn_weight)
        plain = default_initial(dim, pop, budget, False)  # bo without a prior's design: what a faded prior explores
        self.explore = latin_hypercube(plain, dim, rng) if prior is not None and self.fresh_with_prior else np.empty((0, dim))
        self.explored = 0  # rows of ``explore`` asked so far
        self._pending_explore = 0
        self._field: tuple[float, float, float] | None = None
        self.generation = 0
        self.trials = 0  # told genomes, infeasible included (the budget counts rig trials)
        self.X = np.empty((0, dim))
        self.y = np.empty(0)
        self.X_infeasible = np.empty((0, dim))
        self.X_seen = np.empty((0, dim))  # walks told by observe(), not asked: the first seen_told are in the model
        self.y_seen = np.empty(0)
        self.seen_in_fit = np.empty(0, dtype=bool)  # False: in the posterior, not in the hyperparameter fit (the reference gait)
        self.seen_told = 0
        self.rigs: list[str | None] = []  # per told feasible trial (y): the rig that walked it (None: one rig, or unlabelled)
        self.rigs_seen: list[str | None] = []  # per observed walk (y_seen)
        self._labels: list[str | None] | None = None  # the next tell's batch, labelled by ``label``
        self.injected = np.empty((0, dim))
        self.theta: list[float] | None = None
        self.ask_seed = int(rng.integers(2**63))
        self._model: _Model | None = None
        self._pending: np.ndarray | None = None

    # ---------------------------------------------------------------- ask/tell

    def ask(self) -> np.ndarray:
        """The next batch: injected genomes, then initial-design points, then EI picks (same until ``tell``)."""
        if self._pending is None:
            self._pending = self._next_batch()
        return self._pending.copy()

    def inject(self, genomes: Sequence[Sequence[float]]) -> None:
        """The genomes take the first slots of the next ask (at the start, in place of the first design points)."""
        g = check_inject(genomes, self.dim, self.pop - len(self.injected))
        self.injected = np.vstack([self.injected, g])
        self._pending = None

    def adopt(self, genomes: np.ndarray) -> float:
        """The journaled batch replaces the recomputed ask until ``tell``; returns the largest per-gene drift."""
        self._pending, drift = check_adopt(self.ask(), genomes)
        return drift

    @property
    def observed(self) -> int | None:
        """Walks told by ``observe`` so far (None: a state from before observe, which observes nothing)."""
        return len(self.y_seen) if self.observes else None

    def label(self, rigs: Sequence[str | None]) -> None:
        """The rig that walked each genome of the next ``tell``'s batch (a session over several rigs): with walks of two
        or more rigs the model learns a per-rig offset (``rig_offsets``)."""
        self._labels = list(rigs)

    def observe(self, genomes: np.ndarray, fitnesses: np.ndarray, *, noise: bool = True, rigs: Sequence[str | None] | None = None) -> None:
        """Walks of known genomes outside ask/tell (a rig session's elite and reference re-walks): the next ``tell``
        adds them to the GP's data; they do not count against the budget and do not change the pending ask.

        ``noise=False``: in the posterior, not in the hyperparameter fit (walks whose spread is drift, not noise).
        """
        if not self.observes:
            raise ValueError("this BO state was saved before observe(): its session observes nothing")
        g = np.asarray(genomes, dtype=float).reshape(-1, self.dim)
        f = np.asarray(fitnesses, dtype=float).reshape(-1)
        if len(f) != len(g) or not np.isfinite(g).all() or g.min(initial=0.0) < 0.0 or g.max(initial=0.0) > 1.0 or not np.isfinite(f).all():
            raise ValueError(f"observe() takes genomes of {self.dim} genes in [0, 1] and one finite fitness each, got {g.shape} and {f.shape}")
        self.X_seen = np.vstack([self.X_seen, g])
        self.y_seen = np.concatenate([self.y_seen, f])
        self.seen_in_fit = np.concatenate([self.seen_in_fit, np.full(len(f), bool(noise))])
        self.rigs_seen += list(rigs) if rigs is not None else [None] * len(f)

    def tell(self, genomes: np.ndarray, fitnesses: np.ndarray) -> None:
        """The asked genomes and one fitness each; NaN marks an infeasible genome (never shown to the GP).

        The walks observed since the last tell join the GP's data here.
        """
        g = self.ask()
        f = check_tell(g, genomes, fitnesses, infeasible_ok=True)
        ok = np.isfinite(f)
        labels = self._labels if self._labels is not None and len(self._labels) == len(g) else [None] * len(g)
        self.rigs += [r for r, good in zip(labels, ok) if good]
        self._labels = None
        self.X = np.vstack([self.X, g[ok]])
        self.y = np.concatenate([self.y, f[ok]])
        self.X_infeasible = np.vstack([self.X_infeasible, g[~ok]])
        self.seen_told = len(self.y_seen)
        self.trials += len(g)
        self.explored += self._pending_explore
        self.generation += 1
        self.injected = np.empty((0, self.dim))
        self.ask_seed = int(self.rng.integers(2**63))
        fit_seed = int(self.rng.integers(2**31))  # drawn every tell, so the stream does not depend on the data
        if len(self.y) >= MIN_FIT and self.trials + self.pop > self.initial:  # no fit while the next batch is all design
            X, r, fit, extra = self._targets(self.theta)  # the residual of the weight at the previous hyperparameters
            self.theta = fit_theta(X[fit][-FIT_MAX:], r[fit][-FIT_MAX:], self.theta, self.restarts, fit_seed, extra)
        self._refresh()

    def stop(self) -> list[str]:
        return budget_stop(self.generation, self.generations)

    # ---------------------------------------------------------------- the model

    def best(self) -> tuple[np.ndarray, float]:
        """The observed genome with the best posterior mean, and that mean (not the luckiest trial)."""
        if self._model is None:
            raise ValueError("no feasible trial yet")
        i = int(np.argmax(self._model.mean_at_obs))
        return self.X[i].copy(), float(self._model.mean_at_obs[i])

    def predict(self, genomes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and latent std (fitness units) at genomes (n, dim); the prior at its nearest candidate."""
        if self._model is None:
            raise ValueError("no feasible trial yet")
        Z = np.asarray(genomes, dtype=float).reshape(-1, self.dim)
        return self._mean_std(self._model.gp, Z, *self._prior_mv(Z))

    @property
    def noise_std(self) -> float | None:
        """The learned trial-to-trial noise s, in fitness units (None before any feasible trial)."""
        if self._model is None:
            return None
        return float(np.sqrt(np.exp(self._model.gp.kernel_.theta[-1])) * self._model.scale)

    def _prior_at(self, Z: np.ndarray) -> np.ndarray:
        """The prior mean at Z: its set's values; off the set the nearest candidate's (kriged with fresh candidates)."""
        if self.prior is not None and not self.fresh_with_prior:
            return self.prior.at(Z)
        return self._prior_mv(Z)[0]

    def _prior_mv(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The prior's mean and own variance at Z: ``kriged_prior`` (exact, variance 0, on its set); zeros without a prior.
        States without fresh candidates: the nearest candidate's value, variance 0."""
        if self.prior is None:
            return np.zeros(len(Z)), np.zeros(len(Z))
        if not self.fresh_with_prior:
            return self.prior.at(Z), np.zeros(len(Z))
        return kriged_prior(self.prior.genomes, self.prior.mean, self._prior_field(), Z)

    def _prior_field(self) -> tuple[float, float, float]:
        if self._field is None:
            assert self.prior is not None
            self._field = prior_field(self.prior.genomes, self.prior.mean)
        return self._field

    @property
    def prior_weight(self) -> float | None:
        """The prior's weight a in the model (1 when not learned); None without a prior or a feasible trial."""
        return None if self.prior is None or self._model is None else self._model.weight

    def prior_rank_correlation(self) -> float:
        """Spearman's rho of the prior and the walked fitness over the told trials (NaN without a prior, < 3 trials or no spread)."""
        if self.prior is None or len(self.y) < 3:
            return math.nan
        p = self._prior_at(self.X)
        if np.ptp(p) == 0 or np.ptp(self.y) == 0:
            return math.nan
        from scipy.stats import spearmanr

        return float(spearmanr(p, self.y).statistic)

    def _data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The GP's data: the told feasible trials, then the walks observed before the last tell; and which are fitted on."""
        k = self.seen_told
        X, y = np.vstack([self.X, self.X_seen[:k]]), np.concatenate([self.y, self.y_seen[:k]])
        return X, y, np.concatenate([np.ones(len(self.y), dtype=bool), self.seen_in_fit[:k]])

    def _weights(self, X: np.ndarray, y: np.ndarray, theta: Sequence[float] | None) -> tuple[float, Any, float]:
        """(a, b, s) of y = a prior(x) + b + s r: learned with a prior (``prior_weights``: by the walked points' leave-one-out
        likelihood, or for states saved before it ``prior_weight``'s marginal likelihood), else a = 1, b their mean, s their std.

        With walks of two or more rigs, b is per observation: b + c_rig (``_rig_weights``)."""
        if len(self._rig_names()) >= 2:
            a, offsets, s, _ = self._rig_weights(X, y, theta)
            return a, offsets, s
        p = self._prior_at(X)
        if self.prior is None or not self.learn_weight:
            res = y - p
            return 1.0, float(res.mean()), _spread(res)
        K = make_kernel(self.dim, theta)(X)
        if not self.loo_weight:
            return prior_weight(K, p, y)
        a, beta, s = prior_weights(K, p, y, loo=True)
        return a, float(beta[0]), s

    def _data_rigs(self) -> list[str | None]:
        """The rig of each row of ``_data``: the told trials', then the observed walks' before the last tell."""
        told = self.rigs + [None] * (len(self.y) - len(self.rigs))
        seen = self.rigs_seen + [None] * (len(self.y_seen) - len(self.rigs_seen))
        return told + seen[: self.seen_told]

    def _rig_names(self) -> list[str]:
        return sorted({r for r in self._data_rigs() if r is not None})

    def _rig_weights(self, X: np.ndarray, y: np.ndarray, theta: Sequence[float] | None) -> tuple[float, np.ndarray, float, dict[str, float]]:
        """(a, offsets, s, c): y = a prior(x) + b + c_rig + s r with c of the first rig (by name; unlabelled walks too) 0.

        ``prior_weights`` under the kernel, H = [prior(X) 1 D] (D: one column per other rig), a ~ N(``WEIGHT_PRIOR``)
        with a prior whose weight is learned (by LOO likelihood when ``loo_weight``), else a = 1; b and c flat. ``offsets`` is b + c_rig per observation; the
        returned c is each rig's offset from the rigs' mean (what ``rig_offsets`` reports), and a new genome is predicted
        at the rigs' mean (the optimizer looks for the gait that walks best on the fleet, not on one rig)."""
        from scipy.linalg import cho_factor, cho_solve

        names = self._rig_names()
        rows = self._data_rigs()
        D = np.array([[float(r == n) for n in names[1:]] for r in rows]).reshape(len(rows), len(names) - 1)
        p = self._prior_at(X)
        K = make_kernel(self.dim, theta)(X)
        if self.prior is not None and self.learn_weight:
            a, beta, _ = prior_weights(K, p, y, D, loo=self.loo_weight)
        else:
            H = np.column_stack([np.ones(len(y)), D])
            KiH = cho_solve(cho_factor(K + JITTER * np.eye(len(K)), lower=True), H)
            a, beta = 1.0, np.linalg.solve(H.T @ KiH, KiH.T @ (y - p))
        b, c = float(beta[0]), beta[1:]
        per_rig = np.concatenate([[0.0], c])
        offsets = b + D @ c
        mean_c = float(per_rig.mean())
        s = _spread(y - a * p - offsets)
        return a, offsets, s, {n: float(v - mean_c) for n, v in zip(names, per_rig)}

    def rig_offsets(self) -> dict[str, float]:
        """Each rig's learned offset from the rigs' mean (fitness units); empty with walks of fewer than two rigs."""
        if len(self._rig_names()) < 2:
            return {}
        X, y, _ = self._data()
        return self._rig_weights(X, y, self.theta)[3]

    def _targets(self, theta: Sequence[float] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
        """(X, r, fit, extra): the GP's data, standardized residuals r = (y - a prior(X) - b) / s at ``theta``'s weight,
        and the ensemble prior's spread kernel at that weight (None without one)."""
        X, y, fit = self._data()
        a, b, s = self._weights(X, y, theta)
        return X, (y - a * self._prior_at(X) - b) / s, fit, self._spread_kernel(a, s)

    def _spread_kernel(self, a: float, s: float) -> Any:
        """An ensemble prior's uncertainty in the residual's units: its members' std scaled by the weight, (a / s)^2.
        The weight is learned against the stationary kernel first, then the spread joins it (one pass, a pure function)."""
        if self.prior is None or self.prior.std is None:
            return None
        return SpreadKernel(self.prior.genomes, self.prior.std, (a / s) ** 2)

    def _refresh(self) -> None:
        """The posterior from (X, y, theta): after a tell and in ``from_state``, one code path."""
        self._pending = None
        if len(self.y) == 0:
            self._model = None
            return
        X, y, _ = self._data()
        a, b, s = self._weights(X, y, self.theta)
        extra = self._spread_kernel(a, s)
        gp = posterior(X, (y - a * self._prior_at(X) - b) / s, self.theta, extra)
        if not np.isscalar(b):  # per-rig offsets: new genomes at the rigs' mean offset
            rigs = self._data_rigs()
            b = float(np.mean([np.asarray(b)[rigs.index(n) if n in rigs else 0] for n in self._rig_names()]))
        mu = a * self._prior_at(self.X) + b + s * gp.predict(self.X)
        self._model = _Model(gp, a, float(b), s, mu, extra)

    def _mean_std(self, gp, Z: np.ndarray, prior_z: np.ndarray, prior_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean a prior + b + s mu_r and latent std sqrt(s^2 sd_r^2 + a^2 v q): v the prior's own variance off
        its set (``kriged_prior``), q = min(1, sd_r^2 / c) the share of the residual's variance c the walks left, as if
        the prior's error were correlated like the residual (walks near x tell its error there too)."""
        m = self._model
        assert m is not None
        mu, sd = predict_latent(gp, Z)
        mean = m.weight * prior_z + m.offset + m.scale * mu
        if not prior_var.any():  # on the prior's set, or no prior: the residual's std alone (as before fresh candidates)
            return mean, m.scale * sd
        share = np.minimum(1.0, sd * sd / float(np.exp(gp.kernel_.theta[0])))
        return mean, np.sqrt((m.scale * sd) ** 2 + m.weight**2 * prior_var * share)

    # ---------------------------------------------------------------- acquisition

    def _next_batch(self) -> np.ndarray:
        remaining = self.budget - self.trials
        k = min(self.pop, remaining) if remaining > 0 else self.pop
        fixed = [row for row in self.injected[:k]]
        while len(fixed) < k and self.trials + len(fixed) < self.initial:
            fixed.append(self.design[self.trials + len(fixed)])
        self._pending_explore = 0
        if self._model is not None and self.trials < self.initial + len(self.explore):  # early batches: explore as a fades
            j = min(explore_count(k - len(fixed), self._model.weight), len(self.explore) - self.explored)
            fixed += list(self.explore[self.explored : self.explored + j])
            self._pending_explore = j
        fixed_arr = np.array(fixed, dtype=float).reshape(-1, self.dim)
        if len(fixed_arr) == k:
            return fixed_arr
        return np.vstack([fixed_arr, self._acquire(fixed_arr, k - len(fixed_arr))])

    def _candidate_set(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(candidates, their prior mean, the prior's variance there): the prior's set (else uniform samples), plus once
        there is a model ``candidates`` fresh uniform samples beside a prior's set (``fresh_with_prior``) and local samples
        around the best posterior means, drawn from ``ask_seed``."""
        rng = np.random.default_rng(self.ask_seed)
        if self.prior is not None:
            C = self.prior.genomes
            if self._model is not None and self.fresh_with_prior:
                C = np.vstack([C, rng.random((self.candidates, self.dim))])
        else:
            C = rng.random((self.candidates, self.dim))
        if self._model is not None and self.local and (self.prior is None or self.local_with_prior):
            top = self.X[np.argsort(-self._model.mean_at_obs, kind="stable")[:3]]
            centres = top[np.arange(self.local) % len(top)]
            sigma = np.array(LOCAL_SIGMAS)[rng.integers(len(LOCAL_SIGMAS), size=self.local)]
            L = np.clip(centres + sigma[:, None] * rng.standard_normal((self.local, self.dim)), 0.0, 1.0)
            C = np.vstack([C, L])
        if self.prior is None:
            return C, np.zeros(len(C)), np.zeros(len(C))
        m = len(self.prior)
        off_mean, off_var = self._prior_mv(C[m:])
        return C, np.concatenate([self.prior.mean, off_mean]), np.concatenate([np.zeros(m), off_var])

    def _allowed(self, C: np.ndarray) -> np.ndarray:
        """Candidates farther than ``infeasible_radius`` from every infeasible genome (all, if none would be left)."""
        if len(self.X_infeasible) == 0:
            return np.ones(len(C), dtype=bool)
        ok = sq_dist(C, self.X_infeasible).min(axis=1) > max(self.infeasible_radius**2, 1e-12)
        return ok if ok.any() else np.ones(len(C), dtype=bool)

    def _acquire(self, fixed: np.ndarray, n: int) -> np.ndarray:
        C, prior_c, prior_v = self._candidate_set()
        allowed = self._allowed(C)
        if self._model is None:  # no feasible trial yet: the prior's best, or the first uniform samples
            score = prior_c if self.prior is not None else -np.arange(len(C), dtype=float)
            idx = spread_top(C[allowed], score[allowed], n, DESIGN_SPREAD * math.sqrt(self.dim) if self.prior is not None else 0.0)
            return C[allowed][idx]
        model = self._model
        incumbent = float(model.mean_at_obs.max())
        X, r = model.gp.X_train_, model.gp.y_train_
        gp = model.gp
        if len(fixed):  # the batch's injected/design genomes as Kriging-believer fantasies
            X, r = np.vstack([X, fixed]), np.concatenate([r, gp.predict(fixed)])
            gp = posterior(X, r, self.theta, model.extra)
        picks: list[int] = []
        for j in range(n):
            mu, sd = self._mean_std(gp, C, prior_c, prior_v)
            ei = expected_improvement(mu, sd, incumbent)
            ei[~allowed] = -np.inf
            ei[picks] = -np.inf
            if not ei.max() > 0:  # EI underflows everywhere: optimism decides
                ei = np.where(np.isfinite(ei), mu + 2.0 * sd, -np.inf)
            i = int(np.argmax(ei))
            picks.append(i)
            if j < n - 1:
                X, r = np.vstack([X, C[i : i + 1]]), np.concatenate([r, gp.predict(C[i : i + 1])])
                gp = posterior(X, r, self.theta, model.extra)
        return C[picks].copy()

    # ---------------------------------------------------------------- state

    def state(self, prior_arrays: bool = True) -> dict[str, Any]:
        """JSON-able; ``prior_arrays=False`` stores only the prior's digest (``from_state`` then needs the prior)."""
        return {
            "kind": self.kind,
            "dim": self.dim,
            "pop": self.pop,
            "generations": self.generations,
            "budget": self.budget,
            "initial": self.initial,
            "candidates": self.candidates,
            "local": self.local,
            "local_with_prior": self.local_with_prior,
            **({"fresh_with_prior": True, "explore": to_list(self.explore), "explored": self.explored} if self.fresh_with_prior else {}),
            **({"loo_weight": True} if self.loo_weight else {}),
            "learn_weight": self.learn_weight,
            "restarts": self.restarts,
            "infeasible_radius": self.infeasible_radius,
            "generation": self.generation,
            "trials": self.trials,
            "X": to_list(self.X),
            "y": to_list(self.y),
            "X_infeasible": to_list(self.X_infeasible),
            **({"X_seen": to_list(self.X_seen), "y_seen": to_list(self.y_seen), "seen_in_fit": self.seen_in_fit.tolist(), "seen_told": self.seen_told}
               if self.observes else {}),
            **({"rigs": list(self.rigs), "rigs_seen": list(self.rigs_seen)} if any(r is not None for r in self.rigs + self.rigs_seen) else {}),
            "design": to_list(self.design),
            "injected": to_list(self.injected),
            "theta": self.theta,
            "ask_seed": self.ask_seed,
            "rng": rng_state(self.rng),
            "prior": None if self.prior is None else self.prior.to_json(arrays=prior_arrays),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any], prior: Prior | None = None) -> BayesOpt:
        check_state(state, cls.kind)
        bo = cls.__new__(cls)
        dim = bo.dim = int(state["dim"])
        bo.pop, bo.generations, bo.budget, bo.initial = int(state["pop"]), int(state["generations"]), int(state["budget"]), int(state["initial"])
        bo.candidates, bo.local, bo.restarts = int(state["candidates"]), int(state["local"]), int(state["restarts"])
        bo.infeasible_radius = float(state["infeasible_radius"])
        bo.local_with_prior = bool(state.get("local_with_prior", False))  # absent: a state from before (the prior's set only)
        bo.learn_weight = bool(state.get("learn_weight", False))  # absent: from before the weight (a = 1, b the residuals' mean)
        bo.fresh_with_prior = bool(state.get("fresh_with_prior", False))  # absent: from before (the prior's set, no exploration)
        bo.observes = "X_seen" in state  # absent: from before observe() (this session observes nothing)
        bo.loo_weight = bool(state.get("loo_weight", False))  # absent: from before (the weight by marginal likelihood)
        bo.generation, bo.trials = int(state["generation"]), int(state["trials"])

        def rows(key: str) -> np.ndarray:
            return np.array(state[key], dtype=float).reshape(-1, dim)

        bo.X, bo.X_infeasible, bo.design, bo.injected = rows("X"), rows("X_infeasible"), rows("design"), rows("injected")
        bo.explore = rows("explore") if bo.fresh_with_prior else np.empty((0, dim))
        bo.explored, bo._pending_explore, bo._field = int(state.get("explored", 0)), 0, None
        bo.y = np.array(state["y"], dtype=float).reshape(-1)
        bo.X_seen = rows("X_seen") if bo.observes else np.empty((0, dim))
        bo.y_seen = np.array(state.get("y_seen", []), dtype=float).reshape(-1)
        bo.seen_in_fit = np.array(state.get("seen_in_fit", []), dtype=bool).reshape(-1)
        bo.seen_told = int(state.get("seen_told", 0))
        bo.rigs = list(state.get("rigs", [None] * len(bo.y)))  # absent: one rig (no per-rig offset; the state resumes exactly)
        bo.rigs_seen = list(state.get("rigs_seen", [None] * len(bo.y_seen)))
        bo._labels = None
        bo.theta = None if state["theta"] is None else [float(t) for t in state["theta"]]
        bo.ask_seed = int(state["ask_seed"])
        bo.rng = rng_from_state(state["rng"])
        stored = state["prior"]
        if stored is None:
            if prior is not None:
                raise ValueError("this BO state has no prior")
            bo.prior = None
        elif "genomes" in stored:
            bo.prior = Prior.from_json(stored)
            if prior is not None and prior.digest != bo.prior.digest:
                raise ValueError("the prior given does not match the one in the state")
        else:
            if prior is None or prior.digest != stored["digest"]:
                raise ValueError(f"this BO state needs its prior (digest {stored['digest'][:12]}...), stored apart from it")
            bo.prior = prior
        if len(bo.X) != len(bo.y) or len(bo.X) + len(bo.X_infeasible) != bo.trials:
            raise ValueError("BO state is inconsistent: observations do not add up to the trials told")
        if not len(bo.X_seen) == len(bo.y_seen) == len(bo.seen_in_fit) or not 0 <= bo.seen_told <= len(bo.y_seen):
            raise ValueError("BO state is inconsistent: the observed walks do not add up")
        bo._refresh()
        return bo
