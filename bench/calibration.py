"""Calibration accuracy against rendered truth (several seeds) and OpenCV's real sample."""

import glob
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from measurement.calibration.bundle import bundle_adjust
from measurement.calibration.cross_check import CORE
from measurement.calibration.detect import detect_target
from measurement.calibration.drift import check_drift
from measurement.calibration.drift_limits import DRIFT_VERDICTS
from measurement.calibration.mono import MonoCalibration, View, calibrate_mono
from measurement.calibration.session import Shot, run_session
from measurement.calibration.target import TargetSpec
from measurement.camera import (
    Calibration,
    CameraIntrinsics,
    CameraPose,
    project_points,
    undistort_points,
)
from measurement.pose import rotation_angle_deg
from measurement.synthetic.cameras import RigCamera
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.cells import hole_plate
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import _project, calibration_views, random_board_pose

REAL = Path(__file__).resolve().parents[1] / "tests" / "data" / "opencv-stereo-chessboard"
SENSOR = SensorModel(noise_sigma_dn=2.0)
TARGET = TargetSpec()


def displacement(cam: CameraIntrinsics, px: np.ndarray) -> np.ndarray:
    """How far the lens model moves each pixel (N, 2): observed minus ideal pinhole pixel."""
    xy = undistort_points(px, cam)
    ideal = xy @ cam.camera_matrix[:2, :2].T + cam.camera_matrix[:2, 2]
    return px - ideal


def detection_error(cal, k: int, view, role: str) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(N, 2) detected minus true image points, as the calibration used them (circle-grid
    centres after their perspective correction): residual + (reprojected - truth)."""
    reprojected = project_points(
        np.array(view.truth["object_points"]) @ cal.R_cam_board[k].T + cal.t_cam_board[k],
        cal.intrinsics,
    )
    return cal.residuals[k] + reprojected - np.array(view.truth["image_points"][role])


def synthetic(target: TargetSpec, seeds: int, n_views: int) -> None:
    print(
        f"\nStereo rig 2 x 1280x960, 8 mm, {target.kind} {target.cols}x{target.rows} "
        f"{target.pitch_mm:g} mm, {n_views} views, noise 2, blur 0.8, model k1 k2 p1 p2, "
        f"{seeds} seeds"
    )
    print(
        f"{'seed':>4} {'cam':>5} {'f err %':>8} {'cx err':>7} {'cy err':>7} {'|err|/std':>14} "
        f"{'dist RMS':>8} {'worst':>6} {'RMS':>6} {'RMS/noise':>9}  baseline err %  row err"
        "  jackknife/formal"
    )
    for seed in range(seeds):
        cams = calibration_rig(2)
        views = calibration_views(
            target,
            cams,
            n_views,
            SENSOR,
            np.random.default_rng(seed),
            tilt_max_deg=50,
            fill=(0.45, 0.75),
        )
        shots = {
            c.role: [
                Shot(f"{k:02d}", f"{c.role}{k:02d}", v.frames[c.role]) for k, v in enumerate(views)
            ]
            for c in cams
        }
        res = run_session(
            shots,
            target,
            "pinhole",
            "stereo",
            {c.role: (1280, 960) for c in cams},
            lambda f, s: None,
        )
        s = res.stereo[("left", "right")]
        for cam in cams:
            cal = res.cameras[cam.role].calibration
            K, K0 = cal.intrinsics.camera_matrix, cam.intrinsics.camera_matrix
            # the RMS that detection noise alone explains: 2-D noise less the fitted share
            det = np.concatenate(
                [
                    detection_error(cal, k, views[int(name[-2:])], cam.role)
                    for k, name in enumerate(cal.views)
                ]
            )
            n_obs, n_par = 2 * len(det), 8 + 6 * len(cal.views)
            expected = np.sqrt(2 * np.mean(det**2) * (1 - n_par / n_obs))
            covered = np.concatenate([np.array(v.truth["image_points"][cam.role]) for v in views])
            d = displacement(cal.intrinsics, covered) - displacement(cam.intrinsics, covered)
            dn = np.linalg.norm(d, axis=1)
            ratios = [
                abs(K[i, j] - K0[i, j]) / cal.std[n]
                for n, (i, j) in (("fx", (0, 0)), ("cx", (0, 2)), ("cy", (1, 2)))
            ]
            print(
                f"{seed:4d} {cam.role:>5} {100 * (K[0, 0] / K0[0, 0] - 1):+8.4f} "
                f"{K[0, 2] - K0[0, 2]:+7.3f} {K[1, 2] - K0[1, 2]:+7.3f} "
                f"{' '.join(f'{r:4.1f}' for r in ratios):>14} {np.sqrt(np.mean(dn**2)):8.4f} "
                f"{dn.max():6.3f} {cal.rms:6.4f} {cal.rms / expected:9.2f}  "
                f"{100 * (s.baseline_mm / 120 - 1):+12.4f} {s.row_error_rms:8.4f}"
                f"  {_ratio(cal):>16}"
            )
    print(
        "  |err|/std: fx, cx, cy errors against the stated sigma; jackknife/formal: how far "
        "leaving one view out moves fx, fy, cx, cy against the formal sigma (RMS; ~1: agree)"
    )


def _ratio(cal: MonoCalibration) -> str:
    j = cal.jackknife
    if j is None or j.ratio is None:
        return "-"
    return f"{j.ratio:.2f}" + (" raised" if j.disagrees else "")


def sigma_table(title: str, cals: dict[str, MonoCalibration]) -> None:
    """Per camera: formal, leave-one-view-out and stated sigma of fx, fy, cx, cy."""
    print(f"\n{title}: stated sigma against the leave-one-view-out scatter (px)")
    print(
        f"{'camera':>8} {'param':>5} {'formal':>8} {'jackknife':>9} {'stated':>8} {'stated/jk':>9}"
    )
    for role, cal in cals.items():
        j = cal.jackknife
        if j is None:
            continue
        for name in CORE:
            formal = j.formal_std.get(name)
            print(
                f"{role:>8} {name:>5} {formal if formal else float('nan'):8.4f} "
                f"{j.std[name]:9.4f} {cal.std[name]:8.4f} {cal.std[name] / j.std[name]:9.2f}"
            )
        print(f"{role:>8} ratio {_ratio(cal)} over {j.views} views (goal: stated/jk 0.67-1.5)")


def fisheye(seeds: int, n_views: int) -> None:
    """Fisheye sigmas (the jackknife's: no formal covariance) against the scatter of the
    same camera calibrated from fresh renders, and against the truth."""
    print(
        f"\nFisheye 1280x960 (Kannala-Brandt), {n_views} views per calibration, {seeds} "
        "renders: stated sigma against the scatter over renders and the error"
    )
    cam = calibration_rig(1, fisheye=True)[0]
    rows, stated = [], []
    for seed in range(seeds):
        views = calibration_views(
            TARGET, [cam], n_views, SENSOR, np.random.default_rng(100 + seed), 45, (0.45, 0.7)
        )
        found = [
            View(f"v{k}", detect_target(v.frames[cam.role], TARGET).points, TARGET.object_points())
            for k, v in enumerate(views)
        ]
        cal = calibrate_mono(found, (1280, 960), "fisheye")
        rows.append(cal.intrinsics.parameters(CORE))
        stated.append([cal.std[n] for n in CORE])
    truth = cam.intrinsics.parameters(CORE)
    values, sigma = np.array(rows), np.array(stated)
    print(f"{'param':>5} {'mean err':>9} {'scatter':>8} {'stated':>8} {'scatter/stated':>14}")
    for k, name in enumerate(CORE):
        scatter = values[:, k].std(ddof=1) if seeds > 1 else float("nan")
        print(
            f"{name:>5} {values[:, k].mean() - truth[k]:+9.4f} {scatter:8.4f} "
            f"{sigma[:, k].mean():8.4f} {scatter / sigma[:, k].mean():14.2f}"
        )


def real() -> None:
    files = sorted(glob.glob(str(REAL / "left*.jpg")))
    views = [
        View(Path(f).name, detect_target(cv2.imread(f, 0), TARGET).points, TARGET.object_points())
        for f in files
    ]
    all_views = calibrate_mono(views, (640, 480), "pinhole_k3", reject_outliers=False)
    cleaned = calibrate_mono(views, (640, 480), "pinhole_k3")
    print(
        "\nOpenCV sample, left camera (reference: fx 535.916, cx 342.283, cy 235.571, RMS 0.3926)"
    )
    right = [
        View(Path(f).name, detect_target(cv2.imread(f, 0), TARGET).points, TARGET.object_points())
        for f in sorted(glob.glob(str(REAL / "right*.jpg")))
    ]
    for name, cal in (("all 13 views", all_views), ("outliers rejected", cleaned)):
        K = cal.intrinsics.camera_matrix
        rej = ", ".join(r.name for r in cal.rejected) or "none"
        print(
            f"  {name:18} fx {K[0, 0]:8.3f} fy {K[1, 1]:8.3f} cx {K[0, 2]:8.3f} "
            f"cy {K[1, 2]:8.3f} RMS {cal.rms:.4f}  rejected: {rej}"
        )
    shots = {
        side: [
            Shot(Path(f).stem[-2:], Path(f).name, cv2.imread(f, 0))
            for f in sorted(glob.glob(str(REAL / f"{side}*.jpg")))
        ]
        for side in ("left", "right")
    }
    res = run_session(
        shots,
        TARGET,
        "pinhole_k3",
        "stereo",
        {"left": (640, 480), "right": (640, 480)},
        lambda f, s: None,
    )
    s = res.stereo[("left", "right")]
    print(
        f"  stereo: RMS {s.rms:.3f} px, baseline {s.baseline_mm:.2f} mm, rectified row "
        f"error {s.row_error_rms:.3f} px, verdict {res.verdict}"
    )
    sigma_table(
        "OpenCV sample (outliers rejected)",
        {"left": cleaned, "right": calibrate_mono(right, (640, 480), "pinhole_k3")},
    )


def _noisy_corners(camera: RigCamera, poses: list, rng: np.random.Generator) -> list[View]:
    obj = TARGET.object_points()
    out = []
    for k, (R, t) in enumerate(poses):
        px = _project(camera, R, t, obj)[0]
        out.append(View(f"v{k}", px + rng.normal(0, 0.1, px.shape), obj))
    return out


def self_checks(trials: int) -> None:
    """The calibration's own checks on exact corners with 0.1 px noise: how far the
    leave-one-view-out ratio strays by chance where the formal sigma is right, and the
    richer-model F test on a lens the views show well (wide, boards to the corners) and on
    one whose k3 they cannot show (narrow)."""
    cams = hole_plate.rig(0.25)
    size = (cams[0].intrinsics.width, cams[0].intrinsics.height)
    print(f"\nLeave-one-view-out ratio where the formal sigma is right ({trials} calibrations)")
    print(f"{'views':>5} {'median':>7} {'90th pct':>8} {'worst':>6} {'raised':>6}")
    for n in (10, 16):
        rng = np.random.default_rng(0)
        poses = [random_board_pose(TARGET, list(cams), rng) for _ in range(n)]
        checks = [
            calibrate_mono(
                _noisy_corners(cams[0], poses, rng), size, "pinhole_k3", reject_outliers=False
            ).jackknife
            for _ in range(trials)
        ]
        r = np.array([c.ratio for c in checks if c is not None and c.ratio is not None])
        raised = sum(c.disagrees for c in checks if c is not None)
        print(f"{n:5d} {np.median(r):7.2f} {np.percentile(r, 90):8.2f} {r.max():6.2f} {raised:6d}")
    print("\nModel check: a lens with k3 calibrated with pinhole (16 views, 640 x 480)")
    print(f"{'lens':>24} {'RMS':>7} {'k3 RMS':>7} {'F':>8} {'k2 err/sigma':>12}  flagged")
    base = calibration_rig(1, scale=0.5)[0]
    for label, f, d, fill in (
        ("f 450, k3 -0.08, full", 450.0, (-0.3, 0.1, 0, 0, -0.08), (0.6, 0.95)),
        ("f 1066, k3 -1.5, middle", 1066.7, (-0.12, 0.08, 0, 0, -1.5), (0.35, 0.6)),
    ):
        K = base.intrinsics.camera_matrix.copy()
        K[0, 0] = K[1, 1] = f
        lens = replace(
            base, intrinsics=replace(base.intrinsics, camera_matrix=K, dist_coeffs=np.array(d))
        )
        rng = np.random.default_rng(3)
        poses = [
            random_board_pose(TARGET, [lens], rng, fill=fill, tilt_max_deg=45) for _ in range(16)
        ]
        cal = calibrate_mono(_noisy_corners(lens, poses, rng), (640, 480), "pinhole")
        mc = cal.model_check
        assert mc is not None
        k2 = (cal.intrinsics.dist_coeffs[1] - d[1]) / cal.std["k2"]
        print(
            f"{label:>24} {cal.rms:7.4f} {mc.rms_px:7.4f} {mc.f_statistic:8.1f} {k2:12.1f}  "
            f"{mc.richer_fits_better}"
        )


def bundle(seeds: int, n_views: int) -> None:
    """Three rendered 1280 x 960 cameras: the rig's poses from the bundle adjustment against
    the pairwise stereo calibrations (each camera's intrinsics held), both against the truth."""
    print(
        f"\nThree cameras 1280x960, 8 mm, chessboard, {n_views} views seen by all, noise 2, "
        f"{seeds} seeds: further cameras' poses, bundle adjustment against pairwise"
    )
    print(
        f"{'seed':>4} {'cam':>4} {'pair t err':>10} {'bundle':>7} {'sigma':>6} {'err/sigma':>9} "
        f"{'pair deg':>8} {'bundle':>7} {'f err % own':>11} {'bundle':>7}  loop deg, mm   "
        "BA RMS  BA ms"
    )
    cover = []
    for seed in range(seeds):
        cams = calibration_rig(3)
        views = calibration_views(
            TARGET,
            cams,
            n_views,
            SENSOR,
            np.random.default_rng(seed),
            tilt_max_deg=40,
            fill=(0.45, 0.7),
        )
        shots = {
            c.role: [
                Shot(f"{k:02d}", f"{c.role}_{k:02d}", v.frames[c.role]) for k, v in enumerate(views)
            ]
            for c in cams
        }
        res = run_session(
            shots,
            TARGET,
            "pinhole",
            "multi",
            {c.role: (1280, 960) for c in cams},
            lambda f, s: None,
        )
        ba = res.bundle
        assert ba is not None and res.loop is not None
        t0 = time.perf_counter()
        bundle_adjust(
            list(shots),
            {r: {v.name[-2:]: v for v in res.cameras[r].calibration.solved_views()} for r in shots},
            {r: c.calibration for r, c in res.cameras.items()},
            {b: res.pair_pose("c1", b) for b in ("c2", "c3")},
        )
        ms = 1000 * (time.perf_counter() - t0)
        for cam in cams[1:]:
            R_true, t_true = cam.R_world_cam.T, -cam.R_world_cam.T @ cam.t_world_cam
            pair, pose = res.stereo[("c1", cam.role)], ba.poses[cam.role]
            e_pair = float(np.linalg.norm(pair.t - t_true))
            e_ba = pose.t_cam_ref - t_true
            cov_t = pose.covariance[3:6, 3:6]
            sigma = float(np.sqrt(np.trace(cov_t)))
            ratio = float(np.sqrt(e_ba @ np.linalg.solve(cov_t, e_ba) / 3))
            cover.append(ratio)
            f0 = cam.intrinsics.camera_matrix[0, 0]
            f_own = res.cameras[cam.role].calibration.intrinsics.camera_matrix[0, 0]
            f_ba = ba.intrinsics[cam.role].camera_matrix[0, 0]
            print(
                f"{seed:4d} {cam.role:>4} {e_pair:10.3f} {np.linalg.norm(e_ba):7.3f} {sigma:6.3f} "
                f"{ratio:9.2f} {rotation_angle_deg(pair.R @ R_true.T):8.4f} "
                f"{rotation_angle_deg(pose.R_cam_ref @ R_true.T):7.4f} "
                f"{100 * (f_own / f0 - 1):+11.4f} {100 * (f_ba / f0 - 1):+7.4f}  "
                f"{res.loop[0]:.4f}, {res.loop[1]:.3f}  {ba.rms:6.3f} {ms:6.0f}"
            )
    print(
        f"  t err: |translation error| mm; err/sigma: the error against the bundle's stated "
        f"3-D covariance (RMS over axes; ~1: honest); median {np.median(cover):.2f}, worst "
        f"{max(cover):.2f}"
    )


def drift_checks(trials: int) -> None:
    """Drift checks of a 1280 x 960 stereo pair with 4 shots of exact corners and 0.1 px
    noise, against the calibration of the rig as built: how often each verdict comes out
    for the rig unchanged, refocused, turned on its mount, or with a longer baseline."""
    cams = calibration_rig(2)
    truth = Calibration(
        {c.role: c.intrinsics for c in cams},
        {},
        {
            "right": CameraPose(
                "left", cams[1].R_world_cam.T, -cams[1].R_world_cam.T @ cams[1].t_world_cam
            )
        },
    )

    def refocused(cam: RigCamera, factor: float) -> RigCamera:
        K = cam.intrinsics.camera_matrix.copy()
        K[:2, :2] *= factor
        return replace(cam, intrinsics=replace(cam.intrinsics, camera_matrix=K))

    def turned(cam: RigCamera, deg: float) -> RigCamera:
        R = cv2.Rodrigues(np.array([np.radians(deg), 0.0, 0.0]))[0]
        return replace(cam, R_world_cam=cam.R_world_cam @ R)

    changes = {
        "unchanged": cams,
        "both refocused +0.2 %": [refocused(c, 1.002) for c in cams],
        "both refocused +1 %": [refocused(c, 1.01) for c in cams],
        "right turned 0.02 deg": [cams[0], turned(cams[1], 0.02)],
        "right turned 0.05 deg": [cams[0], turned(cams[1], 0.05)],
        "baseline +1 mm": [cams[0], replace(cams[1], t_world_cam=cams[1].t_world_cam * 121 / 120)],
        "parallel, both +2 %": [
            refocused(cams[0], 1.02),
            refocused(replace(cams[1], R_world_cam=np.eye(3)), 1.02),
        ],
    }
    parallel = Calibration(
        truth.cameras, {}, {"right": CameraPose("left", np.eye(3), -cams[1].t_world_cam)}
    )
    obj = TARGET.object_points()
    print(f"\nDrift checks: stereo pair 1280x960, 4 shots, 0.1 px noise, {trials} trials each")
    print(
        f"{'rig':>24} {'stable':>7} {'inconcl.':>8} {'watch':>6} {'drifting':>8} {'drift px':>9} "
        "focus resp. px"
    )
    for label, rig in changes.items():
        counts = dict.fromkeys(DRIFT_VERDICTS, 0)
        drift, response = [], []
        for seed in range(trials):
            rng = np.random.default_rng(seed)
            flat = label.startswith("parallel")  # boards tilted 5 degrees at most
            poses = [
                random_board_pose(
                    TARGET, rig, rng, fill=(0.45, 0.7), tilt_max_deg=5 if flat else 40
                )
                for _ in range(4)
            ]
            views = {
                c.role: {
                    f"s{k}": View(
                        f"{c.role}{k}",
                        _project(c, R, t, obj)[0] + rng.normal(0, 0.1, (len(obj), 2)),
                        obj,
                    )
                    for k, (R, t) in enumerate(poses)
                }
                for c in rig
            }
            check = check_drift(views, parallel if flat else truth)
            counts[check.verdict] += 1
            drift.append(check.drift_px)
            response.append(check.pairs[("left", "right")].focus_response_px)
        print(
            f"{label:>24} {counts['stable']:7d} {counts['inconclusive']:8d} {counts['watch']:6d} "
            f"{counts['drifting']:8d} {np.median(drift):9.3f} {min(response):6.3f}-"
            f"{max(response):.3f}"
        )
    print(
        "  alarm limit 0.5 px; drift px: the median over trials of the drift that decided; focus "
        "resp.: how far the board's size moves for a common refocus that moves the pixels by "
        "the limit (the parallel rig's boards are tilted 5 degrees at most)"
    )


def main(quick: bool) -> None:
    for target in (TARGET, TargetSpec("circles", 7, 6, 20.0, dot_radius_mm=6.0)):
        synthetic(target, 1 if quick else 4, 15 if quick else 20)
    real()
    fisheye(3 if quick else 8, 12 if quick else 16)
    self_checks(20 if quick else 40)
    bundle(1 if quick else 4, 10 if quick else 14)
    drift_checks(10 if quick else 40)
