"""Stated uncertainties checked against the residuals they predict.

A measurement that states its uncertainty also predicts how far its own redundant data may
disagree: two stations' views of the same holes, a point's rays in two cameras, the points
along one edge. The chi-square of those residuals, normalised by the covariances the
uncertainty was built from, has its degrees of freedom as expectation; its ratio (the Birge
ratio, sqrt(chi2 / dof)) says by how much the stated u is too small. Where the chi-square
test rejects the stated u (p below SIGNIFICANCE), u is inflated by the Birge ratio, and the
result says so and why: the residuals then support the larger u, not the model's.
"""

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2 as chi2_distribution

SIGNIFICANCE = 0.01
MAX_CORRELATION_FACTOR = 25.0  # no fewer independent points than one in 25


@dataclass(frozen=True)
class Consistency:
    """The check of one set of residuals: ``what`` they are, their chi-square on ``dof``."""

    what: str
    chi2: float
    dof: int

    @property
    def birge_ratio(self) -> float:
        return float(np.sqrt(self.chi2 / self.dof)) if self.dof > 0 else float("nan")

    @property
    def p_value(self) -> float:
        return float(chi2_distribution.sf(self.chi2, self.dof)) if self.dof > 0 else 1.0

    @property
    def factor(self) -> float:
        """What the stated standard uncertainties are multiplied by: the Birge ratio where
        the test rejects them, else 1."""
        if self.dof <= 0 or self.p_value >= SIGNIFICANCE or self.birge_ratio <= 1:
            return 1.0
        return self.birge_ratio

    def warning(self) -> str | None:
        """Why u was inflated, for people; None where it was not."""
        if self.factor == 1.0:
            return None
        return (
            f"{self.what} are {self.birge_ratio:.1f}x what the stated uncertainties predict "
            f"(chi-square {self.chi2:.1f} on {self.dof} degrees of freedom, p = "
            f"{self.p_value:.1g}): u inflated {self.factor:.1f}x"
        )


def mahalanobis_chi2(residuals: np.ndarray, covariances: np.ndarray) -> float:
    """Sum over N residual vectors (N, D) of r^T S^-1 r with their covariances (N, D, D)."""
    r = np.asarray(residuals, dtype=np.float64)
    solved = np.linalg.solve(covariances, r[..., None])[..., 0]
    return float(np.sum(r * solved))


def correlation_factor(ordered_residuals: np.ndarray) -> float:
    """Variance factor for fit residuals (N,) in their order along an edge: how many times
    fewer independent points they are worth (never below 1).

    A fit's covariance assumes independent points. Neighbouring edge points share pixels,
    blur and the pixel grid's phase; light, texture and stains bias whole stretches of an
    edge alike. Their errors correlate along the edge, over short and long lags: the factor
    is the long-run variance of the residuals over their variance, 1 + 2 sum_k rho_k, rho_k
    their lag-k autocorrelation, summed up to the first lag where it turns negative (Geyer's
    initial positive sequence: the fit itself takes out the longest correlations, which
    would show as negative ones), at most MAX_CORRELATION_FACTOR: a real form (a lobed
    circle) correlates too, yet hardly moves a size or a centre.
    """
    r = np.asarray(ordered_residuals, dtype=np.float64)
    r = r - r.mean()
    n = len(r)
    denominator = max(float(r @ r), 1e-300)
    total = 0.0
    for k in range(1, n // 2):
        rho = float(r[k:] @ r[:-k]) / denominator
        if rho <= 0:
            break
        total += rho
    return min(1.0 + 2.0 * total, MAX_CORRELATION_FACTOR)
