"""Paper 000 on the rendered cell: circle-grid pitches, stitched 12-hole positions against
truth, repeatability over 5 captures, flaw robustness, the detector comparison (edge
enhancement vs Hough vs k-medoids) on the same images, and speed per stage (2 cores).

The rig is calibrated from rendered chessboard views (never the truth). Full scale is the
paper's 2 x 4000 x 3000; --quick runs at quarter scale with fewer views.
"""

import statistics
import time
import warnings

import cv2
import numpy as np
from pydantic import TypeAdapter

from measurement.camera import Calibration
from measurement.geometry import rigid_transform
from measurement.holes.baselines import hough_holes, kmedoid_holes
from measurement.holes.extract import EdgeEnhancement, RegionLimits, extract_holes
from measurement.holes.stereo import StereoPair, match_holes, triangulate_holes
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import hole_plate
from measurement.synthetic.sensor import SensorModel

SENSOR = SensorModel(blur_sigma_px=0.8, noise_sigma_dn=2.0)
PAPER = {"pitch_mean": 0.0068, "pitch_std": 0.0023, "local_ms": 300.0, "part_ms": 800.0}
LIMITS = {"pitch_mean": 0.002, "pitch_std": 0.001, "rms": 0.03, "repeat": 0.01, "flaw": 0.01}
TURNS = (1.2, -0.8, 0.5)


def _frames(radiances: dict, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {role: exposure(r, SENSOR, rng) for role, r in radiances.items()}


def _verdict(value: float, limit: float) -> str:
    return "ok" if value <= limit else "FAIL"


def _truth_ref(cams, station: int) -> np.ndarray:
    """Exact hole centres (12, 3) of a station in the left camera's frame."""
    R, t = hole_plate.station_pose(station, turn_deg=TURNS[station])
    world = np.column_stack([hole_plate.hole_centres(), np.zeros(12)]) @ R.T + t
    return cams[0].world_to_cam(world)


def _calibration_against_truth(cal: Calibration, truth: Calibration) -> None:
    """The computed calibration's errors in units of its own stated standard deviations."""
    role = next(iter(cal.poses))
    pose, true_pose = cal.poses[role], truth.poses[role]
    rvec = [cv2.Rodrigues(p.R_cam_ref)[0].ravel() for p in (pose, true_pose)]
    err = np.r_[rvec[0] - rvec[1], pose.t_cam_ref - true_pose.t_cam_ref]
    z = err / np.sqrt(np.diag(pose.covariance)[:6])
    print(
        f"calibration vs truth: {role} camera's translation off by "
        f"{', '.join(f'{1e3 * e:.1f}' for e in err[3:])} um (x, y, z) = "
        f"{', '.join(f'{v:.1f}' for v in z[3:])} stated sigma; rotation "
        f"{', '.join(f'{v:.1f}' for v in z[:3])} sigma"
    )
    for r, cam in cal.cameras.items():
        names = cam.covariance_params
        zc = (cam.parameters(names) - truth.camera(r).parameters(names)) / np.sqrt(
            np.diag(cam.covariance)
        )
        worst = int(np.argmax(np.abs(zc)))
        print(
            f"  camera {r}: intrinsics within {np.abs(zc).max():.1f} sigma (worst {names[worst]})"
        )


def main(quick: bool) -> None:
    scale, views = (0.25, 8) if quick else (1.0, 15)
    cams = hole_plate.rig(scale)
    w, h = cams[0].intrinsics.width, cams[0].intrinsics.height
    print(f"Paper 000 hole array, 2 x {w}x{h}, rig calibrated from {views} rendered chessboards")
    t0 = time.perf_counter()
    cal = hole_plate.calibrate_rig(cams, views, SENSOR, np.random.default_rng(11))
    print(f"(rendering and calibration {time.perf_counter() - t0:.0f} s)")
    _calibration_against_truth(cal, hole_plate.true_calibration(cams))
    pair = StereoPair.of(*((cal.camera(c.role), *cal.pose(c.role)) for c in cams))
    f_px = cams[0].intrinsics.camera_matrix[0, 0]
    edge = EdgeEnhancement()

    # circle grid
    grid = hole_plate.circle_grid_capture(cams, SENSOR, np.random.default_rng(5))
    lim5 = RegionLimits.for_diameters(np.array([5.0]), f_px, (150, 400))
    dots = [extract_holes(grid.frames[c.role], cal.camera(c.role), lim5, edge).holes for c in cams]
    m = match_holes(pair, *dots, np.array([5.0]), (150.0, 400.0), 2.0)
    c = triangulate_holes(pair, *dots, m).centres
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    err = d[np.triu(np.abs(d - 10.0) < 1.0, 1)] - 10.0
    print(f"\n10 mm circle grid: {len(m.pairs)} dots, {err.size} neighbour pitches")
    print(f"{'':24}{'measured':>10}{'limit':>8}{'paper':>8}")
    for name, value in (("mean error mm", abs(err.mean())), ("std mm", err.std())):
        key = "pitch_mean" if "mean" in name else "pitch_std"
        print(
            f"{name:24}{value:10.5f}{LIMITS[key]:8.3f}{PAPER[key]:8.4f}  "
            f"{_verdict(value, LIMITS[key])}"
        )

    # the part: 3 stations, 5 captures each
    flaws = hole_plate.PlateFlaws.random(np.random.default_rng(12))
    radiances = {k: hole_plate.station_radiances(k, cams, flaws, TURNS[k]) for k in range(3)}
    pipe = get_pipeline("hole_array")
    params = TypeAdapter(pipe.params_type).validate_python(hole_plate.recipe_params(cams[0]))
    nominal = np.column_stack([hole_plate.hole_centres(), np.zeros(12)])
    runs, sigmas, totals, stages = [], [], [], []
    for n in range(5):
        frames = {k: _frames(r, 200 + 10 * n + k) for k, r in radiances.items()}
        images = [InputImage(r, f"{k}{r}", px, k) for k, f in frames.items() for r, px in f.items()]
        start = time.perf_counter()
        result = pipe.run(images, cal, params, lambda f, s: None)
        totals.append((time.perf_counter() - start) * 1e3)
        stages.append(result.stage_ms)
        v = {f.name: f for f in result.features}
        names = [[f"hole_{k:02d}.{a}" for a in "xyz"] for k in range(1, 13)]
        runs.append(np.array([[v[n].value for n in row] for row in names]))
        sigmas.append(np.array([[v[n].uncertainty for n in row] for row in names]))
    stacked = np.array(runs)
    rms = np.sqrt(np.mean(np.sum((stacked - nominal) ** 2, axis=2)))
    repeat = np.linalg.norm(stacked - stacked.mean(axis=0), axis=2).max()
    per_axis = np.abs(stacked - stacked.mean(axis=0)).max(axis=(0, 1))
    print("\n12-hole plate, 3 stations stitched, best-fit part frame, 5 captures")
    print(f"{'':34}{'measured':>10}{'limit':>8}   paper")
    print(
        f"{'3D position RMS vs truth mm':34}{rms:10.4f}{LIMITS['rms']:8.3f}   < 0.1  "
        f"{_verdict(rms, LIMITS['rms'])}"
    )
    print(
        f"{'repeatability max 3D dev. mm':34}{repeat:10.4f}{LIMITS['repeat']:8.3f}   < 0.03 "
        f"{_verdict(repeat, LIMITS['repeat'])}  (X {per_axis[0]:.4f}, Y {per_axis[1]:.4f}, "
        f"Z {per_axis[2]:.4f})"
    )
    # the stated uncertainties against the errors: z = error / u per hole and axis
    z = (stacked - nominal) / np.array(sigmas)
    print(
        f"{'error / stated u (k=1), RMS':34}{np.sqrt(np.mean(z**2)):10.2f}{'':8}   -      "
        f"(X {np.sqrt(np.mean(z[..., 0] ** 2)):.2f}, Y {np.sqrt(np.mean(z[..., 1] ** 2)):.2f}, "
        f"Z {np.sqrt(np.mean(z[..., 2] ** 2)):.2f}; within 2u: {np.mean(np.abs(z) <= 2):.0%})"
    )

    # flaws: the same station with and without burrs, defects and highlights
    clean = hole_plate.PlateFlaws(flaws.burrs[:0], np.zeros((0, 2)), np.zeros((0, 2)))
    lim10 = RegionLimits.for_diameters(np.array([10.0]), f_px, (150, 400))
    centres = []
    for rad in (radiances[1], hole_plate.station_radiances(1, cams, clean, TURNS[1])):
        fr = _frames(rad, 7)
        vs = [extract_holes(fr[c.role], cal.camera(c.role), lim10, edge).holes for c in cams]
        cc = triangulate_holes(
            pair, *vs, match_holes(pair, *vs, np.array([10.0]), (150.0, 400.0), 2.0)
        ).centres
        centres.append(cc[np.lexsort((cc[:, 1], cc[:, 0]))])
    shift = np.linalg.norm(centres[0] - centres[1], axis=1).max()
    print(
        f"{'flaws move a centre by, max mm':34}{shift:10.4f}{LIMITS['flaw']:8.3f}   -      "
        f"{_verdict(shift, LIMITS['flaw'])}"
    )

    # detectors on the same images (station 1, 5 captures)
    truth = _truth_ref(cams, 1)
    detectors = {
        "edge enhancement": lambda f, cam: extract_holes(f, cam, lim10, edge).holes,
        "circular Hough": lambda f, cam: hough_holes(f, cam, lim10, edge),
        "k-medoids": lambda f, cam: kmedoid_holes(f, cam, lim10, edge, np.random.default_rng(0)),
    }
    # the baselines' centres are off by pixels, more at higher resolution: pair them within
    # 5 px per 1000 px of width, so that their error shows as error, not as missed holes
    baseline_tol = 5.0 * w / 1000
    print(
        "\nDetectors on station 1, same 5 captures (local stereo, no stitching, paired "
        f"within {baseline_tol:.0f} px of the epipolar line)"
    )
    print(
        f"{'detector':20}{'holes':>6}{'repeat. max mm':>16}{'3D error RMS mm':>17}"
        f"{'ms / image':>12}"
    )
    for name, detect in detectors.items():
        found, ms = [], []
        for n in range(5):
            fr = _frames(radiances[1], 200 + 10 * n + 1)
            start = time.perf_counter()
            vs = [detect(fr[c.role], cal.camera(c.role)) for c in cams]
            ms.append((time.perf_counter() - start) * 500)
            mm = match_holes(pair, *vs, np.array([10.0]), (150.0, 400.0), baseline_tol)
            if len(mm.pairs) == 0:  # a baseline may pair nothing: that capture counts as lost
                continue
            cc = triangulate_holes(pair, *vs, mm).centres
            nearest = np.argmin(np.linalg.norm(cc[:, None] - truth[None], axis=2), axis=1)
            full = np.full((12, 3), np.nan)
            full[nearest] = cc
            found.append(full)
        if not found:
            print(f"{name:20}{0:6d}  no hole matched between the views")
            continue
        arr = np.array(found)  # (captures, 12, 3), NaN where the detector missed a hole
        found_in = np.isfinite(arr).all(axis=2)
        # repeatability per hole over the captures that found it; 3D error per capture
        # after a rigid alignment to the truth (the paper's ICP to ATOS)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # holes no capture found
            dev = np.nanmax(np.linalg.norm(arr - np.nanmean(arr, axis=0), axis=2))
        sq = [
            np.sum(rigid_transform(run[ok], truth[ok]).residuals ** 2, axis=1)
            for run, ok in zip(arr, found_in, strict=True)
            if ok.sum() >= 3
        ]
        rms_d = np.sqrt(np.mean(np.concatenate(sq))) if sq else np.nan
        holes = found_in.sum(axis=1).mean()
        print(f"{name:20}{holes:6.1f}{dev:16.4f}{rms_d:17.4f}{statistics.median(ms):12.0f}")

    # speed
    print("\nSpeed (median of 5 runs, 2 cores; the paper's times include image capture)")
    med = {k: statistics.median(s[k] for s in stages) for k in stages[0]}
    local = [
        sum(s[f"station{k}.{x}"] for x in ("extract", "stereo", "identify"))
        for s in stages
        for k in range(3)
    ]
    total = statistics.median(totals)
    print(f"{'stage':28}{'ms':>8}")
    for k, v in med.items():
        print(f"{k:28}{v:8.1f}")
    _, png = cv2.imencode(".png", _frames(radiances[1], 1)["left"])
    decode = []
    for _ in range(5):
        start = time.perf_counter()
        cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
        cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
        decode.append((time.perf_counter() - start) * 1e3)
    lm = statistics.median(local)
    print(
        f"{'local measurement (2 images -> 3D)':36}{lm:8.1f} ms  limit 300  paper 300 "
        f"(ratio {lm / PAPER['local_ms']:.2f})  {_verdict(lm, 300)}"
    )
    print(
        f"{'full stitched part (3 stations)':36}{total:8.1f} ms  limit 800  paper 800 "
        f"(ratio {total / PAPER['part_ms']:.2f})  {_verdict(total, 800)}"
    )
    print(f"{'decoding 2 PNG frames (separate)':36}{statistics.median(decode):8.1f} ms")
