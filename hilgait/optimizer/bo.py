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

**Prior (Intelligent Trial and Error, Cully et al. 2015).** With a ``Prior``
(m genomes and the twin's predicted fitness of each), the GP models the
residual ``r(x) = y(x) - prior(x)`` and the posterior mean is
``prior(x) + mu_r(x)``: far from any trial the twin's ranking decides, near
trials the robot's. The session never waits on the twin, so off the set the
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
change (no ``local_with_prior`` key) resumes without them, as it was. The
session should put injected genomes in the candidate set.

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
prior a Latin hypercube (seeded); with a prior the best candidates of the
prior, each at least ``0.1 * sqrt(n)`` from the others (ITE's first trial is
the map's best). Defaults: without a prior max(2n, k) rounded up to whole
batches, at most half the budget (and at least one batch); with a prior one
batch. Injected genomes take the first slots of the next ask (at the start:
the initial design's first points).

**Failed trials.** ``tell`` takes NaN as "this genome failed for reasons of
its own" (infeasible; ``accepts_infeasible = True``; every optimizer checks a
tell with ``base.check_tell``, bo with ``infeasible_ok=True``, the others
refuse NaN). Such genomes never reach the GP: they are kept in the state and
no later candidate within ``infeasible_radius`` (Euclidean, genome units) of
one is asked. They count against the budget.

**Exact resume.** ``state()`` holds the observations (X, y), the infeasible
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
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilgait.optimizer.base import budget_stop, check_adopt, check_inject, check_state, check_tell, rng_from_state, rng_state, to_list
from hilgait.optimizer.prior import Prior, sq_dist

AMPLITUDE_BOUNDS = (0.05, 20.0)  # c, in units of the standardized target's variance
LENGTH_BOUNDS = (0.02, 10.0)  # l_i, in units of the genome cube's side (10: the gene hardly matters)
NOISE_BOUNDS = (1e-6, 1.0)  # s^2, in units of the standardized target's variance
LENGTH_PRIOR = (0.5, 1.0)  # log-normal hyperprior on each l_i: median (cube sides), sigma of log l
NOISE_PRIOR = (0.05, 2.0)  # log-normal hyperprior on s^2: median (standardized variance), sigma of log s^2
THETA0 = (1.0, LENGTH_PRIOR[0], NOISE_PRIOR[0])  # initial amplitude, length scales, noise before the first fit
MIN_FIT = 3  # feasible observations before the hyperparameters are fitted (theta0 until then)
FIT_MAX = 150  # the hyperparameters are fitted on the most recent FIT_MAX feasible observations (the posterior uses all)
LOCAL_SIGMAS = (0.01, 0.03, 0.1)
DESIGN_SPREAD = 0.1  # prior design: min distance between picks, per sqrt(gene)


def make_kernel(dim: int, theta: Sequence[float] | None = None):
    """c * Matern(nu=2.5, ARD) + White, at ``theta`` (log scale) or at ``THETA0``."""
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    c, length, noise = THETA0
    kernel = ConstantKernel(c, AMPLITUDE_BOUNDS) * Matern(np.full(dim, length), LENGTH_BOUNDS, nu=2.5) + WhiteKernel(noise, NOISE_BOUNDS)
    return kernel if theta is None else kernel.clone_with_theta(np.asarray(theta, dtype=float))


def fit_theta(X: np.ndarray, r: np.ndarray, theta0: Sequence[float] | None, restarts: int, seed: int) -> list[float]:
    """MAP hyperparameters (log scale) from ``theta0`` plus ``restarts`` random starts seeded by ``seed``.

    scikit-learn's own marginal likelihood and gradient; its ``optimizer`` hook adds the log-normal
    hyperpriors (``LENGTH_PRIOR``, ``NOISE_PRIOR``): -log p(theta) = sum (theta_i - log m_i)^2 / (2 s_i^2).
    """
    from scipy.optimize import minimize
    from sklearn.gaussian_process import GaussianProcessRegressor

    dim = X.shape[1]
    centre, width = np.zeros(dim + 2), np.full(dim + 2, np.inf)  # theta = [log c, log l_1..l_n, log s^2]; c has no prior
    centre[1:-1], width[1:-1] = math.log(LENGTH_PRIOR[0]), LENGTH_PRIOR[1]
    centre[-1], width[-1] = math.log(NOISE_PRIOR[0]), NOISE_PRIOR[1]

    def map_lbfgs(obj_func, theta: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, float]:
        def neg_log_posterior(t: np.ndarray) -> tuple[float, np.ndarray]:
            nll, grad = obj_func(t, eval_gradient=True)
            z = (t - centre) / width
            return float(nll + 0.5 * (z * z).sum()), grad + z / width

        res = minimize(neg_log_posterior, theta, jac=True, bounds=bounds, method="L-BFGS-B")
        return res.x, float(res.fun)

    gp = GaussianProcessRegressor(make_kernel(dim, theta0), optimizer=map_lbfgs, n_restarts_optimizer=restarts, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning at a bound is expected with few trials
        gp.fit(X, r)
    return [float(t) for t in gp.kernel_.theta]


def posterior(X: np.ndarray, r: np.ndarray, theta: Sequence[float] | None):
    """The GP posterior given (X, r) with the kernel fixed at ``theta`` (no optimizer: one Cholesky)."""
    from sklearn.gaussian_process import GaussianProcessRegressor

    gp = GaussianProcessRegressor(make_kernel(X.shape[1], theta), optimizer=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gp.fit(X, r)
    return gp


def predict_latent(gp, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and latent std at Z: var_f = var_y - s^2 (the White term is only on the diagonal)."""
    noise = float(np.exp(gp.kernel_.theta[-1]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mu, sd = gp.predict(Z, return_std=True)
    return mu, np.sqrt(np.maximum(sd * sd - noise, 0.0))


_ERFC = np.vectorize(math.erfc, otypes=[float])


def expected_improvement(mu: np.ndarray, sigma: np.ndarray, best: float) -> np.ndarray:
    """EI(x) = d Phi(d / sigma) + sigma phi(d / sigma), d = mu - best; d^+ where sigma = 0 (maximization)."""
    d = np.asarray(mu, dtype=float) - best
    s = np.asarray(sigma, dtype=float)
    z = np.divide(d, s, out=np.zeros_like(d), where=s > 0)
    cdf = 0.5 * _ERFC(-z / math.sqrt(2.0))
    pdf = np.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
    return np.where(s > 0, d * cdf + s * pdf, np.maximum(d, 0.0))


def latin_hypercube(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """n points, one per 1/n stratum in every gene: x_ij = (pi_j(i) + u_ij) / n."""
    strata = rng.permuted(np.tile(np.arange(n), (dim, 1)), axis=1).T
    return (strata + rng.random((n, dim))) / n


def spread_top(genomes: np.ndarray, score: np.ndarray, k: int, min_dist: float) -> np.ndarray:
    """Indices of k high scorers, greedily, each >= min_dist from those taken (then the best of the rest)."""
    order = np.argsort(-score, kind="stable")
    taken: list[int] = []
    for i in order:
        if len(taken) == k:
            break
        if not taken or sq_dist(genomes[i : i + 1], genomes[taken]).min() >= min_dist**2:
            taken.append(int(i))
    chosen = set(taken)
    rest = [int(i) for i in order if int(i) not in chosen]
    return np.array(taken + rest[: k - len(taken)], dtype=int)


def default_initial(dim: int, pop: int, budget: int, prior: bool) -> int:
    """One batch with a prior; else max(2 dim, pop) rounded up to whole batches, <= half the budget, >= one batch."""
    if prior:
        return min(pop, budget)
    n = math.ceil(max(2 * dim, pop) / pop) * pop
    return min(n, max(pop, budget // 2 // pop * pop), budget)


@dataclass(frozen=True)
class _Model:
    gp: Any  # GaussianProcessRegressor on the standardized residuals
    offset: float  # y = prior(x) + offset + scale * r
    scale: float
    mean_at_obs: np.ndarray  # posterior mean (fitness units) at the observed genomes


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
    ) -> None:
        """``pop`` is the batch size k; the budget is ``budget`` trials, else ``pop * generations``."""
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
        self.generations = math.ceil(budget / pop)
        self.prior = prior
        self.candidates, self.local, self.restarts, self.infeasible_radius = int(candidates), int(local), int(restarts), float(infeasible_radius)
        self.local_with_prior = True  # False only for states saved before local samples joined a prior's set (their resume stays exact)
        self.rng = rng
        if prior is None:
            self.design = latin_hypercube(initial, dim, rng)
        else:
            self.design = prior.genomes[spread_top(prior.genomes, prior.mean, initial, DESIGN_SPREAD * math.sqrt(dim))].copy()
        self.generation = 0
        self.trials = 0  # told genomes, infeasible included (the budget counts rig trials)
        self.X = np.empty((0, dim))
        self.y = np.empty(0)
        self.X_infeasible = np.empty((0, dim))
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

    def tell(self, genomes: np.ndarray, fitnesses: np.ndarray) -> None:
        """The asked genomes and one fitness each; NaN marks an infeasible genome (never shown to the GP)."""
        g = self.ask()
        f = check_tell(g, genomes, fitnesses, infeasible_ok=True)
        ok = np.isfinite(f)
        self.X = np.vstack([self.X, g[ok]])
        self.y = np.concatenate([self.y, f[ok]])
        self.X_infeasible = np.vstack([self.X_infeasible, g[~ok]])
        self.trials += len(g)
        self.generation += 1
        self.injected = np.empty((0, self.dim))
        self.ask_seed = int(self.rng.integers(2**63))
        fit_seed = int(self.rng.integers(2**31))  # drawn every tell, so the stream does not depend on the data
        if len(self.y) >= MIN_FIT and self.trials + self.pop > self.initial:  # no fit while the next batch is all design
            r, _, _ = self._targets()
            self.theta = fit_theta(self.X[-FIT_MAX:], r[-FIT_MAX:], self.theta, self.restarts, fit_seed)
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
        return self._mean_std(self._model.gp, Z, self._prior_at(Z))

    @property
    def noise_std(self) -> float | None:
        """The learned trial-to-trial noise s, in fitness units (None before any feasible trial)."""
        if self._model is None:
            return None
        return float(np.sqrt(np.exp(self._model.gp.kernel_.theta[-1])) * self._model.scale)

    def _prior_at(self, Z: np.ndarray) -> np.ndarray:
        return np.zeros(len(Z)) if self.prior is None else self.prior.at(Z)

    def _targets(self) -> tuple[np.ndarray, float, float]:
        """Standardized residuals r = (y - prior(X) - offset) / scale (offset: their mean, scale: their std or 1)."""
        res = self.y - self._prior_at(self.X)
        offset = float(res.mean())
        scale = float(res.std()) if len(res) > 1 else 0.0
        scale = scale if scale > 0 else 1.0
        return (res - offset) / scale, offset, scale

    def _refresh(self) -> None:
        """The posterior from (X, y, theta): after a tell and in ``from_state``, one code path."""
        self._pending = None
        if len(self.y) == 0:
            self._model = None
            return
        r, offset, scale = self._targets()
        gp = posterior(self.X, r, self.theta)
        mu = self._prior_at(self.X) + offset + scale * gp.predict(self.X)
        self._model = _Model(gp, offset, scale, mu)

    def _mean_std(self, gp, Z: np.ndarray, prior_z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        assert self._model is not None
        mu, sd = predict_latent(gp, Z)
        return prior_z + self._model.offset + self._model.scale * mu, self._model.scale * sd

    # ---------------------------------------------------------------- acquisition

    def _next_batch(self) -> np.ndarray:
        remaining = self.budget - self.trials
        k = min(self.pop, remaining) if remaining > 0 else self.pop
        fixed = [row for row in self.injected[:k]]
        while len(fixed) < k and self.trials + len(fixed) < self.initial:
            fixed.append(self.design[self.trials + len(fixed)])
        fixed_arr = np.array(fixed, dtype=float).reshape(-1, self.dim)
        if len(fixed_arr) == k:
            return fixed_arr
        return np.vstack([fixed_arr, self._acquire(fixed_arr, k - len(fixed_arr))])

    def _candidate_set(self) -> tuple[np.ndarray, np.ndarray]:
        """(candidates, their prior mean): the prior's set (else uniform samples), plus local samples around
        the best posterior means once there is a model, drawn from ``ask_seed``."""
        rng = np.random.default_rng(self.ask_seed)
        if self.prior is not None:
            C, prior_c = self.prior.genomes, self.prior.mean
        else:
            C = rng.random((self.candidates, self.dim))
            prior_c = np.zeros(len(C))
        if self._model is not None and self.local and (self.prior is None or self.local_with_prior):
            top = self.X[np.argsort(-self._model.mean_at_obs, kind="stable")[:3]]
            centres = top[np.arange(self.local) % len(top)]
            sigma = np.array(LOCAL_SIGMAS)[rng.integers(len(LOCAL_SIGMAS), size=self.local)]
            L = np.clip(centres + sigma[:, None] * rng.standard_normal((self.local, self.dim)), 0.0, 1.0)
            C, prior_c = np.vstack([C, L]), np.concatenate([prior_c, self._prior_at(L)])
        return C, prior_c

    def _allowed(self, C: np.ndarray) -> np.ndarray:
        """Candidates farther than ``infeasible_radius`` from every infeasible genome (all, if none would be left)."""
        if len(self.X_infeasible) == 0:
            return np.ones(len(C), dtype=bool)
        ok = sq_dist(C, self.X_infeasible).min(axis=1) > max(self.infeasible_radius**2, 1e-12)
        return ok if ok.any() else np.ones(len(C), dtype=bool)

    def _acquire(self, fixed: np.ndarray, n: int) -> np.ndarray:
        C, prior_c = self._candidate_set()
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
            gp = posterior(X, r, self.theta)
        picks: list[int] = []
        for j in range(n):
            mu, sd = self._mean_std(gp, C, prior_c)
            ei = expected_improvement(mu, sd, incumbent)
            ei[~allowed] = -np.inf
            ei[picks] = -np.inf
            if not ei.max() > 0:  # EI underflows everywhere: optimism decides
                ei = np.where(np.isfinite(ei), mu + 2.0 * sd, -np.inf)
            i = int(np.argmax(ei))
            picks.append(i)
            if j < n - 1:
                X, r = np.vstack([X, C[i : i + 1]]), np.concatenate([r, gp.predict(C[i : i + 1])])
                gp = posterior(X, r, self.theta)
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
            "restarts": self.restarts,
            "infeasible_radius": self.infeasible_radius,
            "generation": self.generation,
            "trials": self.trials,
            "X": to_list(self.X),
            "y": to_list(self.y),
            "X_infeasible": to_list(self.X_infeasible),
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
        bo.generation, bo.trials = int(state["generation"]), int(state["trials"])

        def rows(key: str) -> np.ndarray:
            return np.array(state[key], dtype=float).reshape(-1, dim)

        bo.X, bo.X_infeasible, bo.design, bo.injected = rows("X"), rows("X_infeasible"), rows("design"), rows("injected")
        bo.y = np.array(state["y"], dtype=float).reshape(-1)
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
        bo._refresh()
        return bo
