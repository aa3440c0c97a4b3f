"""Stated uncertainties checked against residuals, form errors with the noise's share off,
and one-sided tolerances."""

import numpy as np
import pytest

from measurement.consistency import Consistency, correlation_factor, mahalanobis_chi2
from measurement.gauging import edge_noise, fit_edge, form_error


def test_residuals_the_u_explains_pass_and_larger_ones_inflate_it() -> None:
    rng = np.random.default_rng(0)
    cov = np.tile(np.diag([1.0, 4.0, 9.0]) * 1e-6, (200, 1, 1))
    fine = rng.multivariate_normal(np.zeros(3), cov[0], 200)
    check = Consistency("test residuals", mahalanobis_chi2(fine, cov), 3 * 200)
    assert 0.9 < check.birge_ratio < 1.1
    assert check.factor == 1.0 and check.warning() is None
    wide = Consistency("test residuals", mahalanobis_chi2(3 * fine, cov), 3 * 200)
    assert wide.factor == pytest.approx(wide.birge_ratio) and 2.7 < wide.factor < 3.3
    assert "test residuals are 3.0x" in wide.warning() and "u inflated 3.0x" in wide.warning()
    # a handful of residuals a little large is no evidence
    assert Consistency("few", 9.0, 4).factor == 1.0


def test_correlated_residuals_are_worth_fewer_points() -> None:
    rng = np.random.default_rng(1)
    assert correlation_factor(rng.normal(size=4000)) < 1.2
    smooth = np.convolve(rng.normal(size=4000), np.ones(9) / 9, mode="same")
    assert 6 < correlation_factor(smooth) < 12  # about the window's 9 points


def test_edge_noise_ignores_a_smooth_form() -> None:
    rng = np.random.default_rng(2)
    white = rng.normal(0, 0.002, 2000)
    noise = np.empty_like(white)
    noise[0] = white[0]
    for i in range(1, len(white)):
        noise[i] = 0.5 * noise[i - 1] + np.sqrt(1 - 0.25) * white[i]
    form = 0.02 * np.sin(np.linspace(0, 6 * np.pi, 2000))
    sigma, rho = edge_noise(noise + form)
    assert sigma == pytest.approx(0.002, rel=0.1) and rho == pytest.approx(0.5, abs=0.1)


@pytest.mark.parametrize("lobes", [0.0, 0.01])
def test_roundness_takes_the_noise_off(lobes: float) -> None:
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 2 * np.pi, 800))
    r = 18.0 + lobes / 2 * np.cos(3 * t) + rng.normal(0, 0.003, t.size)
    pts = np.column_stack([r * np.cos(t), r * np.sin(t)])
    circle, inliers = fit_edge(pts, "circle")
    form = form_error(circle, pts[inliers], 50)
    assert form.filtered_pv > lobes  # the raw peak-to-valley reads the noise too
    assert abs(form.value - lobes) < 2.5 * form.uncertainty
    assert form.uncertainty < 0.005
