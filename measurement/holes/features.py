"""A hole_array job's features: per station what it gave, per hole and pitch the values with
their uncertainty and checks, and the reason for each feature not measured."""

import re
from collections.abc import Mapping, Sequence

import numpy as np

from measurement.consistency import Consistency
from measurement.errors import MeasurementError
from measurement.holes.checks import JOINS, Checks
from measurement.holes.recipe import HoleArrayParams, features_of
from measurement.holes.report import array_features
from measurement.holes.sensitivity import stitched_centre_covariance
from measurement.holes.station import StationReport
from measurement.holes.stitch import (
    Layout,
    StationFit,
    Stitched,
)
from measurement.pipelines.base import (
    MeasuredFeature,
    MeasuredVector,
)
from measurement.pipelines.inputs import PosedCamera


def _station_feature(
    r: StationReport, fit: StationFit | None, error: str | None
) -> MeasuredFeature:
    """What a station gave: its hole count (0: it failed, with the error), its status and
    how it was stitched, its residuals and their checks."""
    details: dict[str, float | str] = {"status": "failed" if error else "ok"}
    if error:
        details["error"] = error
    elif fit is not None and fit.base:
        details["stitch"] = "base"  # the stitched frame is this station's
    elif fit is not None:
        details["stitch_rms_mm"] = fit.residual_rms_mm
        details["shared_holes"] = " ".join(sorted(fit.shared))
        if fit.dof > 0:
            details["stitch_birge_ratio"] = Consistency(JOINS, fit.chi2, fit.dof).birge_ratio
    if r.missing and not error:
        details["status"] = "incomplete"
        details["error"] = (
            f"hole(s) {', '.join(r.missing)} lie in view of both cameras but were not "
            "found: occluded, damaged or dirty?"
        )
    if r.stereo is not None:
        details["reprojection_rms_px"] = float(np.sqrt(np.mean(r.stereo.residual_px**2)))
    for key, check in (("reprojection", r.rays), ("radius", r.radii)):
        if check is not None and check.dof > 0:
            details[f"{key}_birge_ratio"] = check.birge_ratio
    count = 0 if error or r.holes is None else len(r.holes.ids)
    return MeasuredFeature(f"station_{r.station}.holes", float(count), "count", None, details)


def job_features(
    params: HoleArrayParams,
    layout: Layout,
    reports: Sequence[StationReport],
    stitched: Stitched | None,
    checks: Checks,
    cameras: tuple[PosedCamera, ...],
    pose_covariance: np.ndarray | None,
) -> tuple[list[MeasuredFeature], tuple[MeasuredVector, ...]]:
    """The recipe's features, and each measured hole's centre in the part frame with its
    3 x 3 covariance."""
    failed = {r.station: r.error for r in reports if r.error}
    fits = {f.station: f for f in stitched.stations} if stitched is not None else {}
    for s, f in fits.items():
        if f.error:
            failed[s] = f"not stitched: {f.error}"
    out = [_station_feature(r, fits.get(r.station), failed.get(r.station)) for r in reports]
    if stitched is None or not stitched.ids:
        reason = "no station measured any hole: " + "; ".join(
            f"station {s}: {e}" for s, e in failed.items()
        )
        return out + [
            MeasuredFeature.missing(n, spec.unit, reason)
            for n, spec in features_of(params).items()
            if not n.startswith("station_")
        ], ()
    usable = stitched.usable()
    ids = tuple(stitched.ids[k] for k in usable)
    datum = params.part_datum(ids)
    reason_by_hole = _why_unmeasured(layout, reports, failed, ids)
    shared = None
    if pose_covariance is not None:
        shared = stitched_centre_covariance(
            [r.images for r in reports if r.images is not None],
            cameras,
            pose_covariance,
            ids,
            params.icp_distance_mm,
        )
    try:
        computed = array_features(
            ids,
            stitched.centres[usable],
            stitched.covariances[usable],
            layout,
            datum,
            params.pitch_pairs(),
            shared,
        )
    except MeasurementError as exc:
        return out + [
            MeasuredFeature.missing(n, spec.unit, f"the part frame could not be set: {exc}")
            for n, spec in features_of(params).items()
            if not n.startswith("station_")
        ], ()
    values = {
        n: (v, u, uc)
        for n, v, u, uc in zip(
            computed.names,
            computed.values,
            computed.uncertainties,
            computed.u_calibration,
            strict=True,
        )
    }
    for k, h in zip(usable, ids, strict=True):
        values[f"hole_{h}.diameter"] = (stitched.diameters[k], stitched.diameter_std[k], None)
    seen = {stitched.ids[k]: stitched.seen_in[k] for k in usable}
    for name, spec in features_of(params).items():
        if name.startswith("station_"):
            continue
        if name not in values or not np.isfinite(values[name][0]):
            holes = re.findall(r"hole_(\w+)\.|pitch_(\w+)_(\w+)", name)
            reason = "; ".join(
                reason_by_hole.get(h, "") for group in holes for h in group if h in reason_by_hole
            ) or ("fewer than 4 holes measured" if name == "flatness" else "not measured")
            out.append(MeasuredFeature.missing(name, spec.unit, reason))
            continue
        value, u, u_cal = values[name]
        details: dict[str, float | str] = {"datum": params.datum}
        if u_cal is not None and shared is not None:
            details["u_calibration"] = float(u_cal)
        elif u_cal is not None:
            details["u_calibration_missing"] = "the calibration has no pose covariance"
        hole = name.split(".")[0][5:] if name.startswith("hole_") else None
        if hole is not None:
            details["stations"] = " ".join(str(s) for s in seen[hole])
        details.update(checks.of(name))
        out.append(
            MeasuredFeature(name, float(value), spec.unit, float(u), details, spec.natural_zero)
        )
    centres = tuple(
        MeasuredVector(
            f"hole_{h}.centre", ("x", "y", "z"), ("mm",) * 3, *computed.centre(h), "part"
        )
        for h in sorted(ids)
    )
    return out, centres


def _why_unmeasured(
    layout: Layout,
    reports: Sequence[StationReport],
    failed: Mapping[int, str | None],
    ids: Sequence[str],
) -> dict[str, str]:
    """Why each layout hole missing from ``ids`` was not measured: the stations that had it
    in view but did not find it, else the failed stations."""
    out = {}
    for h in layout.ids:
        if h in ids:
            continue
        missed = [r.station for r in reports if h in r.missing and r.station not in failed]
        if missed:
            where = ", ".join(str(s) for s in missed)
            out[h] = (
                f"hole {h} was in view of both cameras at station {where} but not found there: "
                "occluded, damaged or dirty?"
            )
            continue
        why = f"hole {h} was seen by no station that was measured and stitched"
        if failed:
            why += " (" + "; ".join(f"station {s}: {e}" for s, e in failed.items()) + ")"
        out[h] = why
    return out
