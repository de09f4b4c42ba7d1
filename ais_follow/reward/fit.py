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


def fit_truncated_lognormal(time_gap_s: np.ndarray, t_max_s: float) -> LognormalFit:
    """Maximum-likelihood lognormal for samples known to be cut at ``t_max``.

    Maximises ``sum(log f(T_i)) - n log F(t_max)`` over (mu, log sigma), from the plain fit.

    Parameters
    ----------
    time_gap_s
        Time gaps in ``(0, t_max]``, s.
    t_max_s
        The cut, s.
    """
    start = fit_lognormal(time_gap_s)
    logs = np.log(np.asarray(time_gap_s, float))
    log_cut = math.log(t_max_s)

    def negative_log_likelihood(params: np.ndarray) -> float:
        mu, log_sigma = params
        sigma = math.exp(log_sigma)
        z = (logs - mu) / sigma
        log_f = -0.5 * z**2 - np.log(sigma) - logs - 0.5 * math.log(2 * math.pi)
        log_cdf_cut = stats.norm.logcdf((log_cut - mu) / sigma)
        return float(-(log_f.sum() - len(logs) * log_cdf_cut))

    result = optimize.minimize(
        negative_log_likelihood,
        x0=np.array([start.mu, math.log(start.sigma)]),
        method="Nelder-Mead",
        options={"xatol": 1e-7, "fatol": 1e-9, "maxiter": 4000},
    )
    if not result.success:
        raise FitError(f"truncated lognormal fit did not converge: {result.message}")
    return LognormalFit(float(result.x[0]), float(math.exp(result.x[1])), len(logs))


def bootstrap_ci(
    time_gap_s: np.ndarray,
    event_id: np.ndarray,
    n_boot: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, list[float]]:
    """Percentile bootstrap intervals of mu and sigma, resampling whole events.

    Parameters
    ----------
    time_gap_s
        Time gaps in the fitted range, s.
    event_id
        Event of each sample.
    n_boot
        Bootstrap replicates.
    level
        Confidence level.
    seed
        Seed of the random generator (results are reproducible).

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
    var = np.maximum((draws @ sum2) / n - mean**2, 0.0)
    tail = (1 - level) / 2 * 100
    return {
        "mu": [float(v) for v in np.percentile(mean, [tail, 100 - tail])],
        "sigma": [float(v) for v in np.percentile(np.sqrt(var), [tail, 100 - tail])],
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
