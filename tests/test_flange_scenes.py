"""Paper 002's flange scenes agree with their own truth (ray caster at quarter scale; one
Mitsuba frame where Mitsuba is installed), independently of any pipeline."""

import importlib.util

import cv2
import numpy as np
import pytest

from measurement.synthetic.capture import Capture, exposure, image_points
from measurement.synthetic.cells import flange
from measurement.synthetic.sensor import SensorModel

NOISE = SensorModel(noise_sigma_dn=2.0)
CAMS = flange.rig(scale=0.25)
HAS_MITSUBA = importlib.util.find_spec("mitsuba") is not None


def ring_coloured(bgr: np.ndarray) -> np.ndarray:
    """The ring's colour (orange-red, saturated, not dark) in an 8-bit BGR image."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    return cv2.inRange(hsv, (0, 120, 60), (15, 255, 255)) > 0


def circle_px(truth: dict, role: str, radius: float, n: int = 720) -> np.ndarray:
    """(n, 2) integer pixels of a circle on the flange's face about its centre, in ``role``."""
    centre, normal = np.array(truth["centre_world_mm"]), np.array(truth["normal_world"])
    u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    points = centre + radius * (np.outer(np.cos(a), u) + np.outer(np.sin(a), v))
    cam = next(c for c in CAMS if c.role == role)
    return np.round(image_points(cam, points)).astype(int)


@pytest.fixture(scope="module")
def busy() -> Capture:
    """The loading arm across the ring, a distractor plate, the right camera in less light."""
    spec = flange.FlangeSpec(
        1200.0, 20.0, -10.0, occluder=True, distractor=True, light_gains=(1.0, 0.6)
    )
    return flange.capture(spec, CAMS, NOISE, np.random.default_rng(3))


def test_the_centre_projects_inside_the_ring_of_any_size() -> None:
    cap = flange.flange_capture(
        1000.0, -15.0, 25.0, CAMS, NOISE, np.random.default_rng(4), interface_diameter_mm=180.0
    )
    truth = cap.truth
    assert truth["interface_diameter_mm"] == 180.0
    assert truth["ring_radii_mm"] == pytest.approx([105 * 0.72, 125 * 0.72])
    assert truth["face_radius_mm"] == pytest.approx(150 * 0.72)
    for role, frame in cap.frames.items():
        mask = ring_coloured(frame)
        centre = np.array(truth["centre_px"][role])
        assert not mask[round(centre[1]), round(centre[0])]  # the bore
        # every way out of the centre crosses the ring, where the truth has it
        mid = circle_px(truth, role, float(np.mean(truth["ring_radii_mm"])))
        assert mask[mid[:, 1], mid[:, 0]].mean() > 0.97
        inner = circle_px(truth, role, 0.9 * truth["ring_radii_mm"][0])
        assert not mask[inner[:, 1], inner[:, 0]].any()


def test_the_occluder_hides_a_fifth_of_the_ring_in_both_views(busy: Capture) -> None:
    hidden = busy.truth["occluder"]["ring_hidden_fraction"]
    for role, frame in busy.frames.items():
        assert 0.15 <= hidden[role] <= 0.25
        mid = circle_px(busy.truth, role, float(np.mean(busy.truth["ring_radii_mm"])))
        seen = ring_coloured(frame)[mid[:, 1], mid[:, 0]]
        assert abs((1 - seen.mean()) - hidden[role]) < 0.03
        # what hides it is dark grey
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)[mid[:, 1], mid[:, 0]]
        assert np.median(grey[~seen]) < 50 < np.median(grey[seen])


def test_the_distractor_is_a_solid_ring_coloured_plate_apart_from_the_ring(
    busy: Capture,
) -> None:
    corners = np.array(busy.truth["distractor"]["corners_world_mm"])
    for role, frame in busy.frames.items():
        cam = next(c for c in CAMS if c.role == role)
        quad = np.array(image_points(cam, corners))
        h, w = frame.shape[:2]
        assert (quad > 0).all() and (quad[:, 0] < w - 1).all() and (quad[:, 1] < h - 1).all()
        mask = ring_coloured(frame).astype(np.uint8)
        _, labels = cv2.connectedComponents(mask)
        plate = labels == labels[tuple(np.round(quad.mean(axis=0)[::-1]).astype(int))]
        area = cv2.contourArea(quad.astype(np.float32))
        assert plate.sum() == pytest.approx(area, rel=0.1)  # solid: no hole in the middle
        mid = circle_px(busy.truth, role, float(np.mean(busy.truth["ring_radii_mm"])))
        assert not plate[mid[:, 1], mid[:, 0]].any()  # not part of the ring's blob


def test_light_gains_darken_the_right_frame_towards_its_right(busy: Capture) -> None:
    gain = flange.light_gain(CAMS[1], 0.6)[0, :, 0]
    assert gain[0] == pytest.approx(0.66) and gain[-1] == pytest.approx(0.54)
    assert (flange.light_gain(CAMS[1], 1.0) == 1.0).all()
    left, right = (cv2.cvtColor(busy.frames[r], cv2.COLOR_BGR2GRAY) for r in ("left", "right"))
    assert right.mean() / left.mean() == pytest.approx(0.6, abs=0.05)
    w = left.shape[1]
    ratios = [
        right[:, s].mean() / left[:, s].mean() for s in (slice(0, w // 3), slice(-w // 3, None))
    ]
    assert ratios[0] > ratios[1] + 0.03


def test_an_offset_moves_the_flange_sideways() -> None:
    spec = flange.FlangeSpec(1000.0, 0.0, 0.0, offset_mm=(300.0, -100.0))
    scene = flange.flange_scene(spec, CAMS, np.random.default_rng(0))
    truth = flange.truth(scene, CAMS)
    f = CAMS[0].intrinsics.camera_matrix[0, 0]
    centre = np.array(truth["centre_px"]["left"]) - CAMS[0].intrinsics.camera_matrix[:2, 2]
    assert centre == pytest.approx(np.array([300.0, -100.0]) * f / 1000.0, rel=0.05)


@pytest.mark.skipif(not HAS_MITSUBA, reason="Mitsuba 3 is not installed (extra 'validation')")
def test_mitsuba_draws_the_ring_where_the_truth_has_it() -> None:
    from measurement.synthetic import pathtraced

    mi = pathtraced.load(rgb=True)
    cams = tuple(pathtraced.undistorted(c) for c in CAMS)
    spec = flange.FlangeSpec(1200.0, 20.0, -10.0)
    scene = flange.flange_scene(spec, cams, np.random.default_rng(5))
    left = cams[0]
    rad = pathtraced.render(mi, pathtraced.flange_shapes(mi, scene, cams), left, 4, rgb=True)
    mask = ring_coloured(exposure(rad, NOISE, np.random.default_rng(0)))
    r_in, r_out = scene.size.ring
    mid, inner, outer = (
        np.array(image_points(left, scene.circle(r))) for r in ((r_in + r_out) / 2, r_in, r_out)
    )
    on = np.round(mid).astype(int)
    assert mask[on[:, 1], on[:, 0]].mean() > 0.97
    centre = np.round(flange.truth(scene, cams)["centre_px"]["left"]).astype(int)
    assert not mask[centre[1], centre[0]]
    # and nowhere else: the ring's area in the image
    area = cv2.contourArea(outer.astype(np.float32)) - cv2.contourArea(inner.astype(np.float32))
    assert mask.sum() == pytest.approx(area, rel=0.15)
