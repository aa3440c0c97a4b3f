"""The 3D view: the stored scene, the viser nodes built from it, the bounded server pool."""

import json

import numpy as np
import pytest

from app.errors import Conflict
from app.viewer.build import (
    FAIL,
    NEUTRAL,
    NOT_MEASURED,
    PASS,
    VISER_FOV_RAD,
    FeatureMark,
    SceneView,
    add_deviations,
    add_scene,
    default_exaggeration,
    exaggerated,
    initial_camera,
)
from app.viewer.pool import ViewerBusy, ViewerPool
from app.viewer.scene_codec import decode_scene, encode_scene
from app.viewer.servers import snapshot_html, start_server, stop_server
from measurement.scene import (
    Scene3D,
    SceneCamera,
    SceneCurve,
    SceneDeviation,
    SceneFrame,
    ScenePlane,
    ScenePoints,
    SceneSphere,
    SceneTrajectory,
)
from tests.conftest import eventually


def hole_scene() -> Scene3D:
    """Two hole rims on a plate seen by one camera 500 mm above; hole 'h2' sits 0.1 mm off."""
    t = np.linspace(0, 2 * np.pi, 37)
    rim = np.column_stack([5 * np.cos(t), 5 * np.sin(t), np.zeros_like(t)])
    K = np.array([[2000.0, 0, 640], [0, 2000.0, 480], [0, 0, 1]])
    return Scene3D(
        frame="part",
        points=(ScenePoints("h1 rim", rim.copy(), "h1_position"),),
        curves=(
            SceneCurve("h1", rim, "h1_position"),
            SceneCurve("h2", rim + np.array([40.0, 0, 0]), "h2_position"),
        ),
        planes=(ScenePlane("datum A", np.array([20.0, 0, 0]), np.array([0, 0, 1.0]), (80, 30)),),
        deviations=(
            SceneDeviation("h2", np.array([40.0, 0, 0]), np.array([40.1, 0, 0]), "h2_position"),
        ),
        cameras=(
            SceneCamera("c1", np.diag([1.0, -1, -1]), np.array([20.0, 0, 500]), K, 1280, 960),
        ),
        spheres=(SceneSphere("ball 1", np.array([0.0, 30, 10]), 6.35, "h1_position"),),
        frames=(SceneFrame("target", np.eye(3), np.array([0.0, 30, 10]), 15.0),),
        trajectories=(
            SceneTrajectory("ball 1 path", rim[:5] + np.array([0, 30, 10]), np.arange(5) * 0.01),
        ),
    )


def marks() -> dict[str, FeatureMark]:
    return {
        "h1_position": FeatureMark("h1_position", 0.012, "mm", True),
        "h2_position": FeatureMark("h2_position", 0.1, "mm", False),
        "flatness": FeatureMark("flatness", 0.004, "mm", None),
    }


def colour(handle) -> tuple[int, ...]:  # type: ignore[no-untyped-def]
    """The first element's colour of a node (one colour for all, or one per element)."""
    return tuple(int(v) for v in np.asarray(handle.colors).reshape(-1, 3)[0])


def test_the_scene_codec_round_trips_exactly_with_binary_arrays() -> None:
    scene = hole_scene()
    data = encode_scene(scene)
    back = decode_scene(data)
    assert back.frame == "part"
    assert np.array_equal(back.curves[1].points, scene.curves[1].points)
    assert np.array_equal(back.deviations[0].measured, [40.1, 0, 0])
    assert np.array_equal(back.cameras[0].camera_matrix, scene.cameras[0].camera_matrix)
    assert back.planes[0].size == (80.0, 30.0)
    assert back.points[0].feature == "h1_position"
    assert back.spheres[0].radius == 6.35 and back.frames[0].axis_mm == 15.0
    assert np.array_equal(back.trajectories[0].times_s, scene.trajectories[0].times_s)
    # a large coloured cloud travels as binary: about its own bytes, not ten times them
    rng = np.random.default_rng(1)
    cloud = ScenePoints("cloud", rng.normal(size=(500_000, 3)).astype(np.float32))
    colours = rng.integers(0, 255, (500_000, 3), dtype=np.uint8)
    big = Scene3D(
        "part", points=(cloud, ScenePoints("rgb", cloud.points[:1000], None, colours[:1000]))
    )
    data = encode_scene(big)
    assert len(data) < 1.05 * 500_000 * 3 * 4  # its float32 bytes, not a JSON text
    back = decode_scene(data)
    assert back.points[0].points.dtype == np.float32
    assert np.array_equal(back.points[0].points, big.points[0].points)
    assert back.points[1].colours.dtype == np.uint8
    assert np.array_equal(back.points[1].colours, colours[:1000])


def test_scenes_stored_as_json_before_the_binary_codec_still_open() -> None:
    legacy = {
        "format": 1,
        "frame": "reference plane",
        "points": [{"name": "left", "feature": "length", "points": [[0, 0, 0], [1, 2, 3]]}],
        "curves": [],
        "planes": [
            {"name": "p", "feature": None, "centre": [0, 0, 0], "normal": [0, 0, 1], "size": [4, 5]}
        ],
        "deviations": [],
        "cameras": [],
    }
    back = decode_scene(json.dumps(legacy).encode())
    assert back.points[0].points.shape == (2, 3) and back.planes[0].size == (4.0, 5.0)
    with pytest.raises(ValueError, match="format"):
        decode_scene(json.dumps({"format": 99}).encode())


def test_scene_arrays_are_checked_and_read_only() -> None:
    with pytest.raises(ValueError, match="shape"):
        ScenePoints("bad", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="colours"):
        ScenePoints("bad", np.zeros((4, 3)), colours=np.zeros((3, 3)))
    points = ScenePoints("p", np.zeros((4, 3)))
    with pytest.raises(ValueError):
        points.points[0, 0] = 1.0


def test_scene_nodes_keep_millimetres_and_colour_by_verdict() -> None:
    view = SceneView(3, hole_scene(), marks())
    server = start_server("127.0.0.1", 0)
    try:
        add_scene(server.scene, view)
        add_deviations(server.scene, view, 100.0)
        node = server.scene.get_handle_by_name
        assert colour(node("/job/3/points/h1 rim")) == PASS
        assert colour(node("/job/3/curves/h2")) == FAIL
        pts = node("/job/3/points/h1 rim").points
        assert pts.dtype == np.float32 and pts[0] == pytest.approx([5, 0, 0])
        assert node("/job/3/planes/datum A").opacity == pytest.approx(0.35)
        assert node("/job/3/cameras/c1/frustum") is not None
        assert np.allclose(node("/job/3/cameras/c1").position, [20, 0, 500])
        assert "h2_position = 0.1000 mm FAIL" in node("/job/3/labels/h2_position").text
        assert node("/job/3/spheres/ball 1").radius == pytest.approx(6.35)
        assert np.allclose(node("/job/3/frames/target").position, [0, 30, 10])
        assert node("/job/3/trajectories/ball 1 path").points.shape == (4, 2, 3)
        # a feature without geometry is listed beside the scene
        assert "flatness = 0.0040 mm" in node("/job/3/labels/other features").text
        # the deviation of 0.1 mm drawn 100 x: the measured marker 10 mm from nominal
        measured = node("/job/3/deviations/h2/measured").position
        assert np.allclose(measured, [50.0, 0, 0])
        arrow = node("/job/3/deviations/h2/arrow").points
        assert np.allclose(arrow[0], [[40, 0, 0], [50, 0, 0]])
    finally:
        stop_server(server)


def test_a_large_job_labels_its_toleranced_features_one_label_per_hole() -> None:
    ring = np.column_stack(
        [np.cos(np.linspace(0, 2 * np.pi, 25)), np.sin(np.linspace(0, 2 * np.pi, 25)), np.zeros(25)]
    )
    points, curves, marks = [], [], {}
    for k in range(13):
        centre = np.array([20.0 * k, 0.0, 0.0])
        points.append(ScenePoints(f"hole {k}", centre[None], f"hole_{k:02d}.position"))
        curves.append(SceneCurve(f"hole {k} rim", centre + 5 * ring, f"hole_{k:02d}.diameter"))
        passed = True if k < 3 else None  # only the first three holes have tolerances
        for what, value in (("position", 0.01), ("diameter", 10.0)):
            name = f"hole_{k:02d}.{what}"
            marks[name] = FeatureMark(name, value, "mm", passed)
    for k in range(10):
        marks[f"pitch_{k}"] = FeatureMark(f"pitch_{k}", 20.0, "mm", True)
    plane = ScenePlane("centres", np.array([120.0, 0, 0]), np.array([0, 0, 1.0]), (260, 10))
    view = SceneView(4, Scene3D("part", tuple(points), tuple(curves), (plane,)), marks)
    server = start_server("127.0.0.1", 0)
    try:
        add_scene(server.scene, view)
        node = server.scene.get_handle_by_name
        # a hole's two features share one label, headed by the hole
        text = node("/job/4/labels/hole_01.position").text
        assert text == "hole_01\nposition = 0.0100 mm PASS\ndiameter = 10.0000 mm PASS"
        assert node("/job/4/labels/hole_01.diameter") is None
        assert node("/job/4/labels/hole_05.position") is None  # no tolerance: the table has it
        others = node("/job/4/labels/other features").text.split("\n")
        assert others[0] == "pitch_0 = 20.0000 mm PASS" and others[-1] == "... 2 more in the table"
        # the plane's first side runs along X
        corners = node("/job/4/planes/centres").vertices
        assert np.ptp(corners[:, 0]) == pytest.approx(260) and np.ptp(
            corners[:, 1]
        ) == pytest.approx(10)
    finally:
        stop_server(server)


def test_a_hole_array_gets_one_line_labels_and_its_unmeasured_hole_at_nominal() -> None:
    from measurement.camera import CameraIntrinsics
    from measurement.holes.scene import StationCamera
    from measurement.holes.scene import hole_scene as plate_scene

    ids = [f"{k:02d}" for k in range(1, 12)]  # hole 12 was covered
    nominal = np.array([[30.0 * (k % 4), 40.0 * (k // 4), 0.0] for k in range(12)])
    measured = nominal[:11] + np.array([0.002, -0.001, 0.0])
    K = np.array([[2400.0, 0, 1000], [0, 2400.0, 750], [0, 0, 1]])
    cam = CameraIntrinsics(K, np.zeros(5), 2000, 1500)
    above = StationCamera("station 0 left", np.diag([1.0, -1, -1]), np.array([45.0, 40, 400]), cam)
    scene = plate_scene(
        ids, measured, np.full(11, 10.0), nominal[:11], [above], {"12": nominal[11]}
    )
    marks = {}
    for h in [*ids, "12"]:
        for what in ("position", "diameter"):
            name = f"hole_{h}.{what}"
            value = None if h == "12" else (0.004 if what == "position" else 10.0)
            marks[name] = FeatureMark(
                name,
                value,
                "mm",
                h != "12" and not (h == "03" and what == "diameter"),
                "not_proven" if (h, what) == ("04", "diameter") else None,
            )
    view = SceneView(5, scene, marks)
    server = start_server("127.0.0.1", 0)
    try:
        add_scene(server.scene, view)
        node = server.scene.get_handle_by_name
        assert node("/job/5/labels/hole_01.position").text == "hole_01 PASS"
        assert node("/job/5/labels/hole_03.position").text == "hole_03 FAIL diameter"
        assert node("/job/5/labels/hole_04.position").text == "hole_04 NOT PROVEN diameter"
        assert node("/job/5/labels/hole_12.position").text == "hole_12 NOT MEASURED"
        unmeasured = node("/job/5/points/hole 12 not measured")
        assert np.allclose(unmeasured.points, [nominal[11]]) and colour(unmeasured) == NOT_MEASURED
    finally:
        stop_server(server)
    # the start view holds the part and the camera with its frustum
    start = initial_camera(view)
    sight = (start.look_at - start.position) / np.linalg.norm(start.look_at - start.position)
    for p in [above.t_part_cam, *nominal]:
        to = (p - start.position) / np.linalg.norm(p - start.position)
        assert np.arccos(np.clip(to @ sight, -1, 1)) < VISER_FOV_RAD / 2


def test_default_exaggeration_is_a_round_factor() -> None:
    view = SceneView(1, hole_scene(), marks())
    # 5 % of an 80 mm scene over 0.1 mm is 40: the 1-2-5 step below it
    assert default_exaggeration(view) == 20.0
    d = view.scene.deviations[0]
    assert np.allclose(exaggerated(d, 1.0), d.measured)
    no_devs = SceneView(1, Scene3D("part", points=hole_scene().points), {})
    assert default_exaggeration(no_devs) == 1.0
    assert view.colour(None) == NEUTRAL


def test_snapshot_is_one_self_contained_page() -> None:
    html = snapshot_html(SceneView(1, hole_scene(), marks()))
    assert html.startswith("<!") and "__VISER_EMBED_DATA__" in html
    assert "http://" not in html.split("__VISER_EMBED_DATA__")[1][:200]


def test_pool_shares_a_job_server_and_stays_bounded() -> None:
    loaded = []

    def load(job_id: int) -> SceneView:
        if job_id == 404:
            raise Conflict("job 404 has no 3D scene", "no_scene")
        loaded.append(job_id)
        return SceneView(job_id, hole_scene(), marks())

    now = [0.0]
    pool = ViewerPool(
        load, host="127.0.0.1", port=0, max_servers=2, idle_seconds=120, clock=lambda: now[0]
    )
    try:
        a1, a2, b = pool.open(1), pool.open(1), pool.open(2)
        assert a1 is a2 and loaded == [1, 2]  # one server per job, shared
        assert a1.server.get_host() == "127.0.0.1"
        assert a1.url.startswith("ws://127.0.0.1:")
        assert pool.get(1).server.scene.get_handle_by_name("/job/1/curves/h1") is not None
        with pytest.raises(ViewerBusy, match="all 2 3D views are in use"):
            pool.open(3)
        with pytest.raises(Conflict):
            pool.open(404)
        pool.close(b)
        assert pool.open(3).job_id == 3  # the idle job-2 server made room
        assert pool.get(2) is None
        pool.close(a1)
        pool.close(a2)
        assert pool.reap() == []  # job 1 was left just now
        now[0] += 119.9
        assert pool.reap() == []
        now[0] += 0.1
        assert pool.reap() == [1]
    finally:
        pool.shutdown()
    assert pool.get(3) is None


def test_each_viewer_has_an_own_exaggeration_slider() -> None:
    """The controls a viewer gets on connecting (here on the server's own GUI and scene,
    which take the same calls as a client's)."""
    from types import SimpleNamespace

    from app.viewer.pool import client_controls

    view = SceneView(5, hole_scene(), marks())
    server = start_server("127.0.0.1", 0)
    try:
        client = SimpleNamespace(gui=server.gui, scene=server.scene)
        slider = client_controls(client, view)  # type: ignore[arg-type]
        measured = server.scene.get_handle_by_name("/job/5/deviations/h2/measured")
        assert np.allclose(measured.position, [42.0, 0, 0])  # the default 20 x
        assert slider is not None and slider.value == 20.0
        slider.value = 100.0
        eventually(  # callbacks run on viser's thread pool
            lambda: np.allclose(
                server.scene.get_handle_by_name("/job/5/deviations/h2/measured").position,
                [50.0, 0, 0],
            )
        )
    finally:
        stop_server(server)
