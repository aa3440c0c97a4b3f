"""planar_gauge's features: each dimension with its uncertainty budget and warnings."""

from collections.abc import Mapping

import numpy as np

from measurement.consistency import Consistency
from measurement.gauging import FORM_KINDS, FormError, form_error
from measurement.pipelines.base import MeasuredFeature
from measurement.planar.edges import RegionEdge
from measurement.planar.recipe import Measurement, PlanarGaugeParams


def features(
    params: PlanarGaugeParams,
    found: Mapping[str, RegionEdge],
    values: np.ndarray,
    u_fit: np.ndarray,
    u_cal: np.ndarray,
    *,
    frames: int,
    with_covariance: bool,
    repeat: Consistency | None,
    warnings: Mapping[str, str],
) -> tuple[MeasuredFeature, ...]:
    """One feature per measurement: the value (form: the filtered peak-to-valley) and its
    standard uncertainty, the fit and calibration parts of it in ``details``, and warnings
    (the side-wall checks given, and the split-half check's where the fits understate)."""
    scope = (
        "edge fits, calibration covariance and part height"
        if with_covariance
        else "edge fits and part height (the calibration carries no covariance)"
    )
    out = []
    for m, v, uf, uc in zip(params.measurements, values, u_fit, u_cal, strict=True):
        form = _form(params, m, found[m.regions[0]]) if m.kind in FORM_KINDS else None
        if form is not None:
            v, uf = form.value, form.uncertainty
        details: dict[str, float | str] = {
            "edge_points": float(sum(found[r].inliers.sum() for r in m.regions)),
            "rejected_points": float(sum((~found[r].inliers).sum() for r in m.regions)),
            "u_fit": float(uf),
            "u_calibration": float(uc),
            "frames": float(frames),
            "uncertainty_scope": scope,
        }
        if form is not None:
            details["form_filtered_pv"] = form.filtered_pv
            details["form_noise_pv"] = form.noise_pv
            details["form_filter"] = _form_filter(params, m)
        warning = warnings.get(m.feature)
        if repeat is not None and m.kind not in FORM_KINDS:
            details["repeat_birge_ratio"] = repeat.birge_ratio
            if (why := repeat.warning()) is not None:
                details["u_inflation"] = repeat.factor
                warning = "; ".join(w for w in (warning, why) if w)
        if warning:
            details["warning"] = warning
        out.append(
            MeasuredFeature(
                m.feature,
                float(v),
                m.unit,
                float(np.hypot(uf, uc)),
                details,
                natural_zero=m.kind in FORM_KINDS,
            )
        )
    return tuple(out)


def _form(params: PlanarGaugeParams, m: Measurement, f: RegionEdge) -> FormError:
    cutoff = params.roundness_cutoff_upr if m.kind == "roundness" else params.straightness_cutoff_mm
    return form_error(f.edge, f.points_mm[f.inliers], cutoff)


def _form_filter(params: PlanarGaugeParams, m: Measurement) -> str:
    if m.kind == "roundness":
        return f"Gaussian, {params.roundness_cutoff_upr} UPR (ISO 12181-2)"
    return f"Gaussian, cut-off {params.straightness_cutoff_mm} mm (ISO 12780-2)"
