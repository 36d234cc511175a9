"""The Gaussian-process algebra behind bo (``hilgait.optimizer.bo``): the kernel, its MAP hyperparameters, the posterior,
the prior's learned weight, the latent std and expected improvement; pure functions of their arrays.

scikit-learn's ``GaussianProcessRegressor`` does the GP itself. ``SpreadKernel`` is the one kernel of our own: an ensemble
prior's uncertainty, ``c s(x) s(x') Matern(x, x'; SPREAD_LENGTH)`` with ``s`` the members' std at the nearest candidate,
added to the residual's kernel (no hyperparameters: theta, and so every stored state, keeps its layout).
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from hilgait.optimizer.prior import nearest, sq_dist

AMPLITUDE_BOUNDS = (0.05, 20.0)  # c, in units of the standardized target's variance
LENGTH_BOUNDS = (0.02, 10.0)  # l_i, in units of the genome cube's side (10: the gene hardly matters)
NOISE_BOUNDS = (1e-6, 1.0)  # s^2, in units of the standardized target's variance
LENGTH_PRIOR = (0.5, 1.0)  # log-normal hyperprior on each l_i: median (cube sides), sigma of log l
NOISE_PRIOR = (0.05, 2.0)  # log-normal hyperprior on s^2: median (standardized variance), sigma of log s^2
THETA0 = (1.0, LENGTH_PRIOR[0], NOISE_PRIOR[0])  # initial amplitude, length scales, noise before the first fit
WEIGHT_PRIOR = (1.0, 1.0)  # Gaussian hyperprior on the prior's weight a: mean, std (b, the offset, has a flat one)
WEIGHT_SWEEPS = 4  # fixed-point sweeps of (a, b) against the residual's scale s = std(y - a prior)
SPREAD_LENGTH = 0.5  # the ensemble prior's error correlation length (cube sides; LENGTH_PRIOR's median), fixed
JITTER = 1e-10  # GaussianProcessRegressor's alpha: added to K's diagonal, here too
FIELD_LENGTHS = np.geomspace(*LENGTH_BOUNDS, 61)  # the prior field's correlation lengths tried (cube sides)


def make_kernel(dim: int, theta: Sequence[float] | None = None):
    """c * Matern(nu=2.5, ARD) + White, at ``theta`` (log scale) or at ``THETA0``."""
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    c, length, noise = THETA0
    kernel = ConstantKernel(c, AMPLITUDE_BOUNDS) * Matern(np.full(dim, length), LENGTH_BOUNDS, nu=2.5) + WhiteKernel(noise, NOISE_BOUNDS)
    return kernel if theta is None else kernel.clone_with_theta(np.asarray(theta, dtype=float))


def fit_theta(X: np.ndarray, r: np.ndarray, theta0: Sequence[float] | None, restarts: int, seed: int, extra: Any = None) -> list[float]:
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

    kernel = make_kernel(dim, theta0) if extra is None else make_kernel(dim, theta0) + extra
    gp = GaussianProcessRegressor(kernel, optimizer=map_lbfgs, n_restarts_optimizer=restarts, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning at a bound is expected with few trials
        gp.fit(X, r)
    return [float(t) for t in gp.kernel_.theta]


def posterior(X: np.ndarray, r: np.ndarray, theta: Sequence[float] | None, extra: Any = None):
    """The GP posterior given (X, r) with the kernel fixed at ``theta`` (no optimizer: one Cholesky); ``extra``: a kernel added
    (an ensemble prior's ``SpreadKernel``)."""
    from sklearn.gaussian_process import GaussianProcessRegressor

    kernel = make_kernel(X.shape[1], theta) if extra is None else make_kernel(X.shape[1], theta) + extra
    gp = GaussianProcessRegressor(kernel, optimizer=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gp.fit(X, r)
    return gp


def prior_weight(K: np.ndarray, p: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(a, b, s): the prior's weight a >= 0 and offset b in y = a p + b + s r, and s = std(y - a p) (1 if 0).

    ``K`` is the residual's covariance in units of s^2 (the standardized kernel plus noise). Given s, (a, b)
    is the MAP under a ~ N(``WEIGHT_PRIOR``), b flat: GLS, [a b] = (H^T (s^2 K)^-1 H + B^-1)^-1 (H^T (s^2 K)^-1 y
    + B^-1 [1 0]); a < 0 is clipped to 0 (b is then the GLS mean). s depends on a: ``WEIGHT_SWEEPS`` fixed-point sweeps from a = 1.
    """
    a, beta, s = prior_weights(K, p, y)
    return a, float(beta[0]), s


def prior_weights(
    K: np.ndarray, p: np.ndarray, y: np.ndarray, D: np.ndarray | None = None, loo: bool = False
) -> tuple[float, np.ndarray, float]:
    """(a, beta, s): the prior's weight a >= 0 and the flat coefficients beta (the offset b, then one per column of ``D``:
    other rigs' offsets) in y = a p + b + D c + s r, s = std(y - a p) (1 if 0); ``K`` as in ``prior_weight``.

    Given s, the MAP [a beta] = (H^T W H / s^2 + B^-1)^-1 (H^T W y / s^2 + B^-1 [1 0..0]), H = [p 1 D], a ~ N(``WEIGHT_PRIOR``),
    beta flat, a < 0 clipped to 0. ``loo=False``: W = K^-1, the marginal likelihood (``prior_weight``'s GLS). ``loo=True``:
    the leave-one-out predictive likelihood of the walked points instead (Rasmussen & Williams 5.4.2): the LOO residual of
    point i is [K^-1 e]_i / [K^-1]_ii with variance s^2 / [K^-1]_ii, e = y - H [a beta], so sum_i log p(y_i | y_-i) =
    const - e^T K^-1 Q K^-1 e / (2 s^2), Q = diag(1 / [K^-1]_ii): W = K^-1 Q K^-1. It weighs what the walked points'
    neighbours cannot predict, so a prior whose ranking among nearby walked gaits is wrong loses weight even where its
    large-scale shape (walking vs falling) is right. ``WEIGHT_SWEEPS`` fixed-point sweeps in s from a = 1.
    """
    from scipy.linalg import cho_factor, cho_solve

    n = len(y)
    H = np.column_stack([p, np.ones(n)] + ([] if D is None else [D]))
    factor = cho_factor(K + JITTER * np.eye(n), lower=True)
    if loo:
        Ki = cho_solve(factor, np.eye(n))
        KiH = Ki @ ((Ki @ H) / np.diag(Ki)[:, None])  # W H, W = K^-1 Q K^-1 (symmetric)
    else:
        KiH = cho_solve(factor, H)
    A, c = H.T @ KiH, KiH.T @ y
    centre, width = WEIGHT_PRIOR
    ridge = np.zeros(H.shape[1])
    ridge[0] = 1.0 / width**2
    a = centre
    beta = np.zeros(H.shape[1])
    for _ in range(WEIGHT_SWEEPS):
        s2 = _spread(y - a * p) ** 2
        beta = np.linalg.solve(A / s2 + np.diag(ridge), c / s2 + ridge * centre)
        if beta[0] < 0.0:  # clipped: the flat coefficients' GLS without the prior (s^2 cancels)
            beta = np.concatenate([[0.0], np.linalg.solve(A[1:, 1:], c[1:])])
        a = float(beta[0])
    return a, beta[1:], _spread(y - a * p)


def matern52(d: np.ndarray, length: float) -> np.ndarray:
    """Matern 5/2 correlation at distance d: (1 + r + r^2 / 3) exp(-r), r = sqrt(5) d / length."""
    r = math.sqrt(5.0) * np.asarray(d, dtype=float) / length
    return (1.0 + r + r * r / 3.0) * np.exp(-r)


def prior_field(genomes: np.ndarray, mean: np.ndarray) -> tuple[float, float, float]:
    """(mu, sigma^2, length): the prior's values on its set read as a stationary field, f ~ mu + sigma Matern_5/2(length).

    mu and sigma^2 are the values' mean and variance; the length is the one of ``FIELD_LENGTHS`` whose semivariogram
    sigma^2 (1 - rho(d)) fits best (least squares) the nearest-neighbour pairs' semivariances (f_i - f_j)^2 / 2 at
    their distances d_ij: a prior whose neighbours agree gets a long length, a shuffled one the shortest."""
    f = np.asarray(mean, dtype=float)
    mu, var = float(f.mean()), float(f.var())
    if len(f) < 2 or var == 0.0:
        return mu, var, float(LENGTH_BOUNDS[0])
    d2 = sq_dist(genomes, genomes)
    np.fill_diagonal(d2, np.inf)
    j = np.argmin(d2, axis=1)
    d = np.sqrt(d2[np.arange(len(f)), j])
    g = 0.5 * (f - f[j]) ** 2
    err = [float(((var * (1.0 - matern52(d, ell)) - g) ** 2).sum()) for ell in FIELD_LENGTHS]
    return mu, var, float(FIELD_LENGTHS[int(np.argmin(err))])


def kriged_prior(
    genomes: np.ndarray, mean: np.ndarray, field: tuple[float, float, float], Z: np.ndarray, k: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """The prior off its set by simple kriging on its ``k`` nearest candidates N in ``prior_field``'s field: weights
    w = R_NN^-1 r_N(x), mean mu + w . (f_N - mu), variance sigma^2 (1 - w . r_N(x)), R Matern_5/2 correlations at the
    field's length; exact on the set (a candidate's own value, variance 0)."""
    mu, var, length = field
    Z = np.asarray(Z, dtype=float).reshape(-1, genomes.shape[1])
    k = min(k, len(mean))
    d2 = sq_dist(Z, genomes)
    N = np.argpartition(d2, k - 1, axis=1)[:, :k]
    r = matern52(np.sqrt(np.take_along_axis(d2, N, axis=1)), length)
    G = genomes[N]
    R = matern52(np.sqrt(((G[:, :, None, :] - G[:, None, :, :]) ** 2).sum(axis=-1)), length) + 1e-6 * np.eye(k)  # nugget: conditioning
    w = np.linalg.solve(R, r[..., None])[..., 0]
    c = np.argmin(d2, axis=1)
    on_set = d2[np.arange(len(c)), c] < 1e-12  # sq_dist's rounding: a candidate itself is ~1e-16 away
    m = mu + (w * (mean[N] - mu)).sum(axis=1)
    v = var * np.maximum(1.0 - (w * r).sum(axis=1), 0.0)
    return np.where(on_set, mean[c], m), np.where(on_set, 0.0, v)


def _spread(res: np.ndarray) -> float:
    """The std of residuals, or 1 when it is 0 (one observation, or all equal): the standardization's scale."""
    scale = float(res.std()) if len(res) > 1 else 0.0
    return scale if scale > 0 else 1.0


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


def SpreadKernel(points: np.ndarray, spread: np.ndarray, coef: float = 1.0, length: float = SPREAD_LENGTH) -> Any:  # noqa: N802  # a class, made on first use
    """k(x, x') = coef s(x) s(x') Matern_5/2(x, x'; ``length``): the ensemble prior's error, a field as uncertain as the
    members disagree (``spread``, their std at each of ``points``; off the set its nearest point's), in the residual's
    standardized units (``coef`` = (a / s)^2). No hyperparameters: the GP's theta is unchanged. A scikit-learn ``Kernel``,
    whose class is made at the first call: importing scikit-learn (~1.5 s of CPU) waits until a GP is built, not bo's import."""
    return _spread_kernel_class()(points, spread, coef, length)


@functools.cache
def _spread_kernel_class() -> type:
    from sklearn.gaussian_process.kernels import Kernel, Matern

    class SpreadKernel(Kernel):  # scikit-learn's Kernel
        def __init__(self, points: np.ndarray, spread: np.ndarray, coef: float = 1.0, length: float = SPREAD_LENGTH) -> None:
            self.points, self.spread, self.coef, self.length = points, spread, coef, length

        def _s(self, X: np.ndarray) -> np.ndarray:
            return np.asarray(self.spread)[nearest(np.asarray(self.points), np.atleast_2d(X))]

        def __call__(self, X: np.ndarray, Y: np.ndarray | None = None, eval_gradient: bool = False) -> Any:
            X = np.atleast_2d(X)
            corr = Matern(self.length, "fixed", nu=2.5)
            if Y is None:
                s = self._s(X)
                K = self.coef * np.outer(s, s) * corr(X)
                return (K, np.empty((len(X), len(X), 0))) if eval_gradient else K
            if eval_gradient:
                raise ValueError("the gradient is defined only when Y is None")
            Y = np.atleast_2d(Y)
            return self.coef * np.outer(self._s(X), self._s(Y)) * corr(X, Y)

        def diag(self, X: np.ndarray) -> np.ndarray:
            return self.coef * self._s(X) ** 2

        def is_stationary(self) -> bool:
            return False

        def __repr__(self) -> str:
            return f"SpreadKernel(m={len(self.points)}, coef={self.coef:.3g}, length={self.length:g})"

    return SpreadKernel
