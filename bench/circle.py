"""circle_gauge against exact truth, the Cramer-Rao bound and OpenCV's usual approach."""

import time

import cv2
import numpy as np

from measurement.camera import Calibration, image_to_plane, plane_to_image
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage
from measurement.synthetic.plane_disk import demo_scene, render_plane_disk

# Per-axis centre CRB of a whole disk image (contrast 150, noise 2, blur 1 px) against its
# radius in pixels, from the accuracy notes; interpolated in log-log.
CRB_RADIUS = np.array([5.0, 10.0, 20.0, 40.0, 80.0])
CRB_CENTRE = np.array([0.0065, 0.0046, 0.0033, 0.0023, 0.0016])


def crb_centre(radius_px: float) -> float:
    return float(np.exp(np.interp(np.log(radius_px), np.log(CRB_RADIUS), np.log(CRB_CENTRE))))


def opencv_baseline(image: np.ndarray) -> np.ndarray:
    """Otsu threshold + findContours + fitEllipse: the ellipse centre in pixels."""
    _, mask = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    (cx, cy), _, _ = cv2.fitEllipse(max(contours, key=cv2.contourArea))
    return np.array([cx, cy])


def main(quick: bool) -> None:
    pipe = get_pipeline("circle_gauge")
    n = 10 if quick else 60
    err_px, err_d_mm, base_px, crb, stage_ms, ms, u_ratio = [], [], [], [], [], [], []
    for seed in range(n):
        rng = np.random.default_rng(seed)
        centre = (rng.uniform(-8, 8), rng.uniform(-6, 6))
        radius = rng.uniform(4, 12)
        scene = demo_scene(centre, radius)
        image = render_plane_disk(scene, rng)
        cal = Calibration({"c1": scene.camera}, {"c1": scene.plane})
        t0 = time.perf_counter()
        res = pipe.run(
            [InputImage.of("c1", "x", image)], cal, pipe.params_type(), lambda f, s: None
        )
        ms.append((time.perf_counter() - t0) * 1e3)
        stage_ms.append(res.stage_ms)
        f = {x.name: x for x in res.features}
        true_px = plane_to_image(np.array([centre]), scene.camera, scene.plane)[0]
        meas_px = plane_to_image(
            np.array([[f["centre_x"].value, f["centre_y"].value]]), scene.camera, scene.plane
        )[0]
        err_px.append(meas_px - true_px)
        err_d_mm.append(f["diameter"].value - 2 * radius)
        u_ratio.append(
            np.array([f["centre_x"].value - centre[0], f["centre_y"].value - centre[1]])
            / np.array([f["centre_x"].uncertainty, f["centre_y"].uncertainty])
        )
        # the baseline's ellipse centre, compared in the plane like the pipeline's
        b = image_to_plane(opencv_baseline(image)[None], scene.camera, scene.plane)[0]
        base_px.append(plane_to_image(b[None], scene.camera, scene.plane)[0] - true_px)
        rim = plane_to_image(
            np.array(centre) + radius * np.array([[1.0, 0.0], [-1.0, 0.0]]),
            scene.camera,
            scene.plane,
        )
        crb.append(crb_centre(np.linalg.norm(rim[0] - rim[1]) / 2))
    err_px, base_px = np.array(err_px), np.array(base_px)
    bound = float(np.sqrt(np.mean(np.square(crb))))
    print(
        f"circle_gauge on {n} rendered disks (radius 17-53 px, contrast 150, noise 2, blur 1, "
        "perspective + distortion)"
    )
    print(f"{'method':44} {'centre RMS px/axis':>18} {'x CRB':>7} {'diameter RMS mm':>16}")
    rms = float(np.sqrt(np.mean(err_px**2)))
    print(
        f"{'logistic edges per ray + plane circle fit':44} {rms:18.4f} {rms / bound:7.2f} "
        f"{np.sqrt(np.mean(np.square(err_d_mm))):16.5f}"
    )
    brms = float(np.sqrt(np.mean(base_px**2)))
    print(
        f"{'OpenCV threshold + findContours + fitEllipse':44} {brms:18.4f} "
        f"{brms / bound:7.2f} {'':>16}"
    )
    print(f"Cramer-Rao bound (RMS over the disks)          {bound:18.4f}")
    z = np.concatenate(u_ratio)
    print(
        f"stated centre uncertainty: |error| < 2u in {np.mean(np.abs(z) < 2) * 100:.0f} % "
        f"of {z.size} axes (95 % expected); error/u RMS {np.sqrt(np.mean(z**2)):.2f}"
    )
    print(f"mean diameter bias {np.mean(err_d_mm) * 1e3:+.2f} um")
    stages = {k: np.median([s[k] for s in stage_ms]) for k in stage_ms[0]}
    print(
        f"ms per image (median): total {np.median(ms):.1f}; "
        + ", ".join(f"{k} {v:.1f}" for k, v in stages.items())
    )
