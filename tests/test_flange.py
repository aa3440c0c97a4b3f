"""flange_pose against the rendered flange's exact pose: both methods, the refusals, and an
approach sequence with an occluded and a refused frame."""

import cv2
import numpy as np
import pytest
from pydantic import TypeAdapter

from measurement.camera import Calibration, CameraPose
from measurement.errors import InvalidInput, MeasurementError
from measurement.flange import paper
from measurement.flange.segment import HsvRange, find_ring, propose_thresholds
from measurement.flange.trajectory import smooth
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage, PipelineResult
from measurement.synthetic.cameras import true_calibration
from measurement.synthetic.capture import image_points
from measurement.synthetic.cells import flange
from measurement.synthetic.sensor import SensorModel

PIPE = get_pipeline("flange_pose")
SENSOR = SensorModel(noise_sigma_dn=2.0)
COLOURS = {"hsv_lower": [170, 100, 60], "hsv_upper": [15, 255, 255]}


def _params(**overrides: object):  # type: ignore[no-untyped-def]
    return TypeAdapter(PIPE.params_type).validate_python(COLOURS | overrides)


def _capture(spec: flange.FlangeSpec, scale: float, seed: int = 0) -> tuple[dict, dict]:
    cap = flange.capture(spec, flange.rig(scale=scale), SENSOR, np.random.default_rng(seed))
    return cap.frames, cap.truth


def _run(
    frames: list[dict[str, np.ndarray]], calibration: Calibration, **params: object
) -> PipelineResult:
    images = [
        InputImage.of(role, f"f{k}_{role}.png", px, k if len(frames) > 1 else None)
        for k, f in enumerate(frames)
        for role, px in f.items()
    ]
    return PIPE.run(images, calibration, _params(**params), lambda f, s: None)


def _value(result: PipelineResult, name: str) -> float:
    value = next(f for f in result.features if f.name == name).value
    assert value is not None
    return value


@pytest.fixture(scope="module")
def tilted() -> tuple[dict, dict, Calibration]:
    """A 250 mm interface 1.2 m off, tilted 20 deg and 10 deg, half resolution (640 x 480),
    with the arm across it and a ring-coloured plate beside it."""
    frames, truth = _capture(flange.FlangeSpec(1200, 20, 10, occluder=True, distractor=True), 0.5)
    return frames, truth, true_calibration(flange.rig(scale=0.5))


def test_both_methods_find_the_pose_through_an_arm_and_beside_a_distractor(tilted) -> None:
    frames, truth, calibration = tilted
    result = _run([frames], calibration)
    centre = np.array([_value(result, f"centre_{a}") for a in "xyz"])
    n = np.array(truth["normal_world"])
    c_true = np.array(truth["centre_world_mm"])
    assert np.linalg.norm(centre - c_true) < 0.5
    tilt = next(f for f in result.features if f.name == "normal_tilt")
    assert tilt.value == pytest.approx(np.degrees(np.arccos(-n[2])), abs=0.1)
    assert tilt.uncertainty is not None and 0 < tilt.uncertainty < 0.1
    assert _value(result, "diameter") == pytest.approx(2 * truth["ring_radii_mm"][1], abs=0.3)
    # the paper's method ran as the cross-check: a centroid's ray, centimetres at worst
    assert 0 < _value(result, "methods.centre_disagreement") < 20
    assert {o.name for o in result.overlays} == {"left_ring.png", "right_ring.png"}
    assert result.scene is not None and len(result.scene.cameras) == 2
    paper = _run([frames], calibration, method="paper", cross_check=False)
    assert np.linalg.norm(
        np.array([_value(paper, f"centre_{a}") for a in "xyz"]) - c_true
    ) < 0.05 * np.linalg.norm(c_true)  # the paper's 1 % of range
    assert "diameter" not in {f.name for f in paper.features}
    # cross-checked by the 3D circle, the paper's stated u grows where the circle rejects it:
    # its error within 3u here (bench flange: 92-93 % of the truth within 2u over 40 poses)
    checked = {f.name: f for f in _run([frames], calibration, method="paper").features}
    assert "3D circle" in str(checked["centre_z"].details.get("warning"))
    for k, a in enumerate("xyz"):
        f = checked[f"centre_{a}"]
        assert f.value is not None and f.uncertainty is not None
        assert abs(f.value - c_true[k]) <= 3 * f.uncertainty, (a, f.details.get("warning"))


def _refusal(frames: list[dict], calibration: Calibration, **params: object) -> str:
    with pytest.raises(MeasurementError) as exc:
        _run(frames, calibration, **params)
    return str(exc.value)


def test_refusals_say_why(tilted) -> None:
    frames, _, calibration = tilted
    assert "no ring found" in _refusal(
        [frames], calibration, hsv_lower=[60, 100, 60], hsv_upper=[80, 255, 255]
    )
    assert "scatters" in _refusal([frames], calibration, max_ellipse_rms_px=0.001)
    # a calibration whose right camera tipped 0.3 deg since (about X: a vertical offset no
    # pose of the ring explains): the views disagree
    pose = calibration.poses["right"]
    turned = cv2.Rodrigues(np.array([np.radians(0.3), 0.0, 0.0]))[0] @ pose.R_cam_ref
    moved = Calibration(
        calibration.cameras, poses={"right": CameraPose("left", turned, pose.t_cam_ref)}
    )
    assert "disagree" in _refusal([frames], moved)
    # a solid ring-coloured disk where the ring was: no annulus
    filled = {}
    for role, px in frames.items():
        blob = find_ring(px, HsvRange((170, 100, 60), (15, 255, 255)))
        img = px.copy()
        e = blob.outer
        box = ((float(e.centre[0]), float(e.centre[1])), (2 * e.a, 2 * e.b), np.degrees(e.angle))
        cv2.ellipse(img, box, (26, 64, 217), -1)
        filled[role] = img
    assert "not an annulus" in _refusal([filled], calibration, cross_check=False)


def test_a_ring_cut_by_the_border_is_refused() -> None:
    frames, _ = _capture(flange.FlangeSpec(1000, 0, 0, offset_mm=(330.0, 0.0)), 0.25)
    calibration = true_calibration(flange.rig(scale=0.25))
    assert "image border" in _refusal([frames], calibration)


def test_ransac_keeping_under_half_refuses_the_paper_method(tilted, monkeypatch) -> None:
    frames, _, calibration = tilted
    matched = paper._disparities

    def scattered(*args, **kwargs):  # type: ignore[no-untyped-def]
        """SGBM's disparities, three in five thrown off the ring's plane by up to 8 px."""
        d = matched(*args, **kwargs)
        rng = np.random.default_rng(2)
        off = rng.random(d.shape) < 0.6
        d[off] += rng.uniform(2.0, 8.0, d.shape)[off]
        return d

    monkeypatch.setattr(paper, "_disparities", scattered)
    assert "RANSAC" in _refusal([frames], calibration, method="paper")
    # as the cross-check it is reported, and the 3D circle still measures the pair
    result = _run([frames], calibration)
    missing = next(f for f in result.features if f.name == "methods.normal_disagreement")
    assert missing.not_measured is not None and "RANSAC" in missing.not_measured


def test_frames_of_16_bits_or_with_alpha_are_measured(tilted) -> None:
    frames, truth, calibration = tilted
    deep = {role: px.astype(np.uint16) * 257 for role, px in frames.items()}
    alpha = {
        role: np.dstack([px, np.full(px.shape[:2], 255, np.uint8)]) for role, px in frames.items()
    }
    for variant in (deep, alpha):
        result = _run([variant], calibration)
        assert _value(result, "range") == pytest.approx(
            np.linalg.norm(truth["centre_world_mm"]), abs=0.5
        )
        assert _value(result, "methods.centre_disagreement") < 20  # the paper's ran too


def test_the_calibrations_uncertainty_is_its_effect_on_the_pose(tilted) -> None:
    """u_calibration of the range against the range measured with the baseline moved by
    its stated sigma: the first-order share and the refit agree."""
    frames, _, calibration = tilted
    pose = calibration.poses["right"]
    sigma = 0.05  # mm, of the right camera's translation along X only
    cov = np.zeros((6, 6))
    cov[3, 3] = sigma**2
    stated = Calibration(
        calibration.cameras,
        poses={"right": CameraPose("left", pose.R_cam_ref, pose.t_cam_ref, cov)},
    )
    result = _run([frames], stated, cross_check=False)
    rng = next(f for f in result.features if f.name == "range")
    moved = Calibration(
        calibration.cameras,
        poses={
            "right": CameraPose(
                "left", pose.R_cam_ref, pose.t_cam_ref + np.array([sigma, 0.0, 0.0])
            )
        },
    )
    shift = _value(_run([frames], moved, cross_check=False), "range") - rng.value
    assert rng.details["u_calibration"] == pytest.approx(abs(shift), rel=0.1)
    assert rng.uncertainty is not None and rng.uncertainty >= rng.details["u_calibration"]
    # the paper's method takes the 3D circle's share where it ran as the cross-check
    paper_range = next(
        f for f in _run([frames], stated, method="paper").features if f.name == "range"
    )
    assert paper_range.details["u_calibration"] == pytest.approx(
        rng.details["u_calibration"], rel=0.2
    )


def test_timestamps_must_rise_with_the_frames(tilted) -> None:
    frames, _, calibration = tilted
    images = [
        InputImage.of(role, f"f{k}_{role}.png", px, k, timestamp_s=t)
        for k, t in enumerate((0.0, 0.0))
        for role, px in frames.items()
    ]
    with pytest.raises(InvalidInput, match="timestamps must increase"):
        PIPE.run(images, calibration, _params(), lambda f, s: None)


def test_thresholds_proposed_from_a_point_select_the_ring(tilted) -> None:
    frames, _, _ = tilted
    cam = flange.rig(scale=0.5)[0]
    R, t = flange.flange_pose(1200, 20, 10)
    # on the ring's left side (the arm crosses its right)
    on_ring = image_points(cam, (t + R @ np.array([-115.0, 0.0, 0.0]))[None])[0]
    x, y = (round(float(v)) for v in on_ring)
    proposal = propose_thresholds(frames["left"], (x, y, x, y))
    blob = find_ring(frames["left"], proposal.colours)
    assert blob.inner.a < blob.outer.a
    assert proposal.marked_area_px > 1000
    with pytest.raises(MeasurementError, match="grey"):
        propose_thresholds(frames["left"], (2, 2, 2, 2))  # the textured grey wall


def test_an_approach_smooths_over_an_occluded_and_a_refused_frame() -> None:
    scale = 0.25
    cams = flange.rig(scale=scale)
    distances, tilts = (1500, 1400, 1300, 1200), (12.0, 11.0, 10.0, 9.0)
    frames = []
    for k, (d, tilt) in enumerate(zip(distances, tilts, strict=True)):
        spec = flange.FlangeSpec(d, tilt, 0.0, occluder=k == 1)
        frames.append(_capture(spec, scale, k)[0])
    # frame 2: the arm up close hides the ring's right half in both views
    for px in frames[2].values():
        px[:, px.shape[1] // 2 :] = 30
    result = _run(frames, true_calibration(cams))
    by_name = {f.name: f for f in result.features}
    assert by_name["frame_2.range"].not_measured is not None
    assert "frame 2" in by_name["frame_2.range"].not_measured
    for k in (0, 1, 3):
        f = by_name[f"frame_{k}.range"]
        assert f.value == pytest.approx(np.hypot(distances[k], 0), abs=1.0)
        assert "smoothed_range" in f.details
    # the pose features are the last frame's, smoothed: within its u of the truth
    assert by_name["range"].value == pytest.approx(1200, abs=1.0)
    assert [d.name for d in result.files] == ["trajectory.csv"]
    assert result.scene is not None and len(result.scene.trajectories) == 1


def test_the_smoother_follows_a_steady_approach_and_averages_its_noise() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(20.0)
    truth = 2000.0 - 50.0 * t
    sigma = np.full((20, 1), 2.0)
    s = smooth(t, (truth + rng.normal(0, 2.0, 20))[:, None], sigma, np.array([5.0]))
    assert np.all(s.sigmas[1:-1, 0] < 2.0)  # the neighbours' frames add to each one
    assert np.sqrt(np.mean((s.values[:, 0] - truth) ** 2)) < 2.0
