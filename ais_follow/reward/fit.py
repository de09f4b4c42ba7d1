"""Fit the lognormal time-gap distribution of following samples (the reward calibration).

Parameterisation (the study's): ``mu`` and ``sigma`` are the mean and standard deviation of
``ln T``. In scipy terms the distribution is ``scipy.stats.lognorm(s=sigma, loc=0,
scale=exp(mu))``.

- :func:`fit_lognormal`: the study's fit, maximum likelihood on the samples with
  ``0 < T <= t_max`` (closed form: mean and population standard deviation of ``ln T``);
- :func:`fit_truncated_lognormal`: maximum likelihood that knows the samples were cut at
  ``t_max`` (the plain fit is biased towards short gaps when the cut removes a tail);
- :func:`bootstrap_ci`: confidence intervals resampling whole events, since the samples of one
  event are not independent;
- :func:`goodness_of_fit`: Kolmogorov-Smirnov statistic and AIC of lognormal, gamma and
  Weibull fits on the same data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from ais_follow.errors import AisFollowError

MIN_SAMPLES = 30


class FitError(AisFollowError):
    """The data cannot support a fit."""


@dataclass(frozen=True)
class LognormalFit:
    """A lognormal fit of the time gap.

    Parameters
    ----------
    mu, sigma
        Mean and standard deviation of ln T (T in s).
    n_samples
        Samples used.
    """

    mu: float
    sigma: float
    n_samples: int

    @property
    def scipy(self) -> stats.rv_continuous:
        """The frozen scipy distribution, ``lognorm(s=sigma, scale=exp(mu))``."""
        return stats.lognorm(s=self.sigma, scale=math.exp(self.mu))

    @property
    def mode_s(self) -> float:
        """Most likely time gap, s."""
        return math.exp(self.mu - self.sigma**2)

    @property
    def median_s(self) -> float:
        """Median time gap, s."""
        return math.exp(self.mu)


def in_range(time_gap_s: np.ndarray, t_max_s: float) -> np.ndarray:
    """Mask of time gaps inside the fitted range ``0 < T <= t_max``."""
    t = np.asarray(time_gap_s, float)
    return np.isfinite(t) & (t > 0) & (t <= t_max_s)


def fit_lognormal(time_gap_s: np.ndarray) -> LognormalFit:
    """Maximum-likelihood lognormal with location 0 (the study's fit).

    Parameters
    ----------
    time_gap_s
        Positive time gaps, s (already restricted to the fitted range).

    Returns
    -------
    LognormalFit
        ``mu = mean(ln T)``, ``sigma = std(ln T)`` (population, the MLE).
    """
    t = np.asarray(time_gap_s, float)
    if len(t) < MIN_SAMPLES:
        raise FitError(f"need at least {MIN_SAMPLES} time gaps to fit, got {len(t)}")
    if np.any(~np.isfinite(t) | (t <= 0)):
        raise FitError("time gaps must be positive and finite")
    logs = np.log(t)
    if np.ptp(t) == 0:
        raise FitError(f"all {len(t)} time gaps are equal ({t[0]:g} s): a lognormal needs spread")
    return LognormalFit(float(logs.mean()), float(logs.std()), len(t))


def sample_bounds(time_gap_s: np.ndarray, cap_s: np.ndarray, t_max_s: float) -> np.ndarray:
    """Each sample's upper bound for the capped fit, s: ``min(t_max, cap)``.

    ``t_max`` where the cap is unknown (NaN), and never below the sample itself (a cap
    computed in floating point may fall a hair under the time gap it bounds).

    Parameters
    ----------
    time_gap_s
        Time gaps, s.
    cap_s
        Their caps from extraction (``time_gap_cap_s = max_gap / v``), s.
    t_max_s
        Upper end of the fitted range, s.
    """
    cap = np.asarray(cap_s, float)
    cap = np.where(np.isfinite(cap), np.minimum(cap, t_max_s), t_max_s)
    return np.maximum(cap, np.asarray(time_gap_s, float))


def fit_truncated_lognormal(time_gap_s: np.ndarray, t_max_s: float) -> LognormalFit:
    """Maximum-likelihood lognormal for samples known to be cut at ``t_max``.

    The cap-aware fit (:func:`fit_capped_lognormal`) with the same cap for every sample.

    Parameters
    ----------
    time_gap_s
        Time gaps in ``(0, t_max]``, s.
    t_max_s
        The cut, s.
    """
    t = np.asarray(time_gap_s, float)
    return fit_capped_lognormal(t, np.full(len(t), float(t_max_s)))


def fit_capped_lognormal(time_gap_s: np.ndarray, cap_s: np.ndarray) -> LognormalFit:
    """Maximum-likelihood lognormal of samples each cut at its own upper bound.

    A sample is only observed when ``T <= cap`` (the fitted range ``t_max``, and the gap
    cap of extraction: ``gap <= max_gap`` is ``T <= max_gap / v`` at the follower's speed
    through the water ``v``), so each contributes ``log f(T_i) - log F(cap_i)``. With one
    cap for all this is the truncation-aware fit; with caps far above the data, the plain
    fit.

    Parameters
    ----------
    time_gap_s
        Time gaps, s, each in ``(0, cap_i]``.
    cap_s
        Each sample's upper bound, s.

    Returns
    -------
    LognormalFit
        The maximum-likelihood ``mu`` and ``sigma`` (of ln T).
    """
    t = np.asarray(time_gap_s, float)
    start = fit_lognormal(t)
    caps, inverse = np.unique(np.log(np.asarray(cap_s, float)), return_inverse=True)
    cap_counts = np.bincount(inverse, minlength=len(caps)).astype(float)[None, :]
    logs = np.log(t)
    stats_ = (np.array([len(t)], float), np.array([logs.sum()]), np.array([(logs**2).sum()]))
    mu, sigma = _capped_mle(
        *stats_, cap_counts, caps, np.array([start.mu]), np.array([start.sigma])
    )
    return LognormalFit(float(mu[0]), float(sigma[0]), len(t))


def _capped_mle(
    n: np.ndarray,
    sum_log: np.ndarray,
    sum_log2: np.ndarray,
    cap_counts: np.ndarray,
    log_caps: np.ndarray,
    mu0: np.ndarray,
    sigma0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The capped lognormal MLE of many independent data sets at once.

    Data set ``r`` is summarised by its count ``n[r]``, the sums of ``ln T`` and ``ln T^2``,
    and how many of its samples have each cap (``cap_counts[r, b]`` at ``ln cap = log_caps[b]``).
    The negative log-likelihoods of all sets are summed and minimised together (they share
    no parameter, so this is each set's own MLE) with L-BFGS and exact gradients.
    """
    n_sets = len(n)

    def objective(params: np.ndarray) -> tuple[float, np.ndarray]:
        mu, log_sigma = params[:n_sets], params[n_sets:]
        sigma = np.exp(log_sigma)
        z2 = (sum_log2 - 2 * mu * sum_log + n * mu**2) / sigma**2
        a = (log_caps[None, :] - mu[:, None]) / sigma[:, None]
        log_cdf = stats.norm.logcdf(a)
        ratio = np.exp(stats.norm.logpdf(a) - log_cdf)  # phi / Phi
        value = 0.5 * z2 + n * log_sigma + (cap_counts * log_cdf).sum(axis=1)
        d_mu = -(sum_log - n * mu) / sigma**2 - (cap_counts * ratio).sum(axis=1) / sigma
        d_log_sigma = -z2 + n - (cap_counts * ratio * a).sum(axis=1)
        return float(value.sum()), np.concatenate([d_mu, d_log_sigma])

    result = optimize.minimize(
        objective,
        np.concatenate([mu0, np.log(sigma0)]),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": 2000, "gtol": 1e-9 * max(float(n.max()), 1.0), "ftol": 1e-15},
    )
    if not np.all(np.isfinite(result.x)) or (not result.success and result.nit >= 2000):
        raise FitError(f"capped lognormal fit did not converge: {result.message}")
    return result.x[:n_sets], np.exp(result.x[n_sets:])


CAP_BIN_LOG = 1e-3
"""Width of the ln-cap bins the bootstrap groups caps into (0.1 % of a cap)."""


def bootstrap_ci(
    time_gap_s: np.ndarray,
    event_id: np.ndarray,
    n_boot: int = 1000,
    level: float = 0.95,
    seed: int = 0,
    cap_s: np.ndarray | None = None,
) -> dict[str, list[float]]:
    """Percentile bootstrap intervals of mu and sigma, resampling whole events.

    Parameters
    ----------
    time_gap_s
        Time gaps in the fitted range, s.
    event_id
        Event of each sample (a following episode: the resampled unit).
    n_boot
        Bootstrap replicates.
    level
        Confidence level.
    seed
        Seed of the random generator (results are reproducible).
    cap_s
        Each sample's upper bound, s, for the intervals of the capped (truncation-aware)
        fit, refitted in every replicate (caps grouped in bins of :data:`CAP_BIN_LOG` in
        ln); ``None``: of the plain fit (closed form).

    Returns
    -------
    dict
        ``{"mu": [low, high], "sigma": [low, high]}``.
    """
    logs = np.log(np.asarray(time_gap_s, float))
    _, event = np.unique(np.asarray(event_id), return_inverse=True)
    n_events = int(event.max()) + 1
    count = np.bincount(event, minlength=n_events).astype(float)
    sum1 = np.bincount(event, weights=logs, minlength=n_events)
    sum2 = np.bincount(event, weights=logs**2, minlength=n_events)
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(n_events, np.full(n_events, 1.0 / n_events), size=n_boot).astype(float)
    n = draws @ count
    mean = (draws @ sum1) / n
    sd = np.sqrt(np.maximum((draws @ sum2) / n - mean**2, 0.0))
    if cap_s is not None:
        bins = np.round(np.log(np.asarray(cap_s, float)) / CAP_BIN_LOG).astype(np.int64)
        labels, cap_bin = np.unique(bins, return_inverse=True)
        per_event = np.zeros((n_events, len(labels)))
        np.add.at(per_event, (event, cap_bin), 1.0)
        mean, sd = _capped_mle(
            n, draws @ sum1, draws @ sum2, draws @ per_event, labels * CAP_BIN_LOG, mean, sd
        )
    tail = (1 - level) / 2 * 100
    return {
        "mu": [float(v) for v in np.percentile(mean, [tail, 100 - tail])],
        "sigma": [float(v) for v in np.percentile(sd, [tail, 100 - tail])],
    }


def goodness_of_fit(time_gap_s: np.ndarray, fit: LognormalFit) -> dict[str, float]:
    """KS statistic of the lognormal and AIC of lognormal, gamma and Weibull fits.

    Parameters
    ----------
    time_gap_s
        The fitted time gaps, s.
    fit
        The lognormal fit.

    Returns
    -------
    dict
        ``ks_statistic`` (lognormal) and ``aic_lognormal``, ``aic_gamma``, ``aic_weibull``
        (location fixed at 0, two parameters each; lower is better). The KS p-value is not
        reported: parameters are estimated from the same data and samples within an event
        are correlated, so it would not mean what it says.
    """
    t = np.asarray(time_gap_s, float)
    ks = stats.kstest(t, fit.scipy.cdf).statistic
    gamma_shape, _, gamma_scale = stats.gamma.fit(t, floc=0)
    weibull_shape, _, weibull_scale = stats.weibull_min.fit(t, floc=0)
    log_l = {
        "lognormal": fit.scipy.logpdf(t).sum(),
        "gamma": stats.gamma(gamma_shape, scale=gamma_scale).logpdf(t).sum(),
        "weibull": stats.weibull_min(weibull_shape, scale=weibull_scale).logpdf(t).sum(),
    }
    out = {"ks_statistic": float(ks)}
    out.update({f"aic_{name}": float(4 - 2 * value) for name, value in log_l.items()})
    out["gamma_shape"], out["gamma_scale_s"] = float(gamma_shape), float(gamma_scale)
    out["weibull_shape"], out["weibull_scale_s"] = float(weibull_shape), float(weibull_scale)
    return out
