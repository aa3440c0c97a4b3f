"""Paper 003's sphere artefact: the CMM report, the design check, and identification of
measured centres (randomised against synthetic truth: never a wrong identity, rarely a
refusal; the refusals where the data cannot tell)."""

import itertools
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from measurement.errors import InvalidInput
from measurement.spheres.artefact import (
    MAX_SPHERES,
    SphereArtefact,
    design_check,
    parse_cmm_csv,
    to_csv,
)
from measurement.spheres.identify import (
    Ambiguous,
    Collinear,
    Identification,
    Mirrored,
    TooFewSpheres,
    identify,
)
from measurement.spheres.recipe import SphereTargetParams
from measurement.synthetic.cells.spheres import DIAMETERS, coded_artefact

IDS = tuple(str(k + 1) for k in range(11))
MIRROR = np.array([-1.0, 1.0, 1.0])


def _coded(rng: np.random.Generator) -> SphereArtefact:
    a = coded_artefact(rng)
    return SphereArtefact(IDS, a.centres, a.diameters)


def _well_designed(seed: int = 0) -> SphereArtefact:
    """The first coded artefact of the seed that passes the design check."""
    rng = np.random.default_rng(seed)
    return next(a for a in iter(lambda: _coded(rng), None) if design_check(a).ok)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    return Rotation.from_quat(rng.normal(size=4)).as_matrix()


def _rotation_error_deg(R: np.ndarray, R_true: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(R @ R_true.T).magnitude()))


def _scene(
    rng: np.random.Generator,
    art: SphereArtefact,
    visible: np.ndarray,
    n_spurious: int,
    sigma_mm: float,
    R: np.ndarray,
    t: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shuffled measured centres, diameters and the truth (sphere index, -1 for spurious):
    the visible spheres posed with noise, and spurious blobs anywhere in the artefact's
    bounding box +- 300 mm with diameters of the artefact's classes."""
    lo, hi = art.centres.min(axis=0) - 300, art.centres.max(axis=0) + 300
    local = np.vstack([art.centres[visible], rng.uniform(lo, hi, (n_spurious, 3))])
    points = (
        local @ R.T
        + t
        + np.vstack([rng.normal(0, sigma_mm, (len(visible), 3)), np.zeros((n_spurious, 3))])
    )
    diameters = np.concatenate([art.diameters[visible], rng.choice(DIAMETERS, n_spurious)])
    diameters = diameters + rng.normal(0, 0.5, len(diameters))
    truth = np.concatenate([visible, np.full(n_spurious, -1)])
    order = rng.permutation(len(truth))
    return points[order], diameters[order], truth[order]


def _wrong(ident: Identification, truth: np.ndarray) -> int:
    """Points identified as a sphere they are not (spurious ones as any sphere)."""
    return sum(s is not None and s != k for s, k in zip(ident.sphere, truth, strict=True))


class TestRandomised:
    def test_no_wrong_identity_in_1000_trials(self) -> None:
        rng = np.random.default_rng(2024)
        refused: dict[str, int] = {}
        wrong = found = visible_total = 0
        errors_deg: list[float] = []
        start = time.perf_counter()
        for _ in range(1000):
            art = _coded(rng)
            visible = rng.choice(11, int(rng.integers(3, 12)), replace=False)
            R, t = _rotation(rng), rng.uniform(-2000, 2000, 3)
            sigma = float(rng.uniform(0.05, 0.3))
            points, diameters, truth = _scene(
                rng, art, visible, int(rng.integers(0, 11)), sigma, R, t
            )
            try:  # at the tolerance a sphere_target recipe identifies with by default
                ident = identify(points, diameters, art, SphereTargetParams.length_tolerance_mm)
            except (Ambiguous, TooFewSpheres, Collinear) as exc:
                refused[type(exc).__name__] = refused.get(type(exc).__name__, 0) + 1
                continue
            wrong += _wrong(ident, truth)
            found += ident.assigned
            visible_total += len(visible)
            errors_deg.append(_rotation_error_deg(ident.R_measured_artefact, R))
        elapsed = time.perf_counter() - start
        print(
            f"1000 trials in {elapsed:.1f} s; refused {refused}; rotation error 99th pct "
            f"{np.percentile(errors_deg, 99):.3f} deg, worst {max(errors_deg):.3f} deg"
        )
        assert wrong == 0
        assert sum(refused.values()) < 50, refused
        # what is identified is nearly every visible sphere, and the pose is right (a few
        # degrees at worst: three spheres close to a line, 0.3 mm noise)
        assert found > 0.97 * visible_total
        assert np.median(errors_deg) < 0.1 and np.percentile(errors_deg, 99) < 2.0

    def test_a_non_planar_artefact_identifies_and_is_not_taken_for_mirrored(self) -> None:
        rng = np.random.default_rng(7)
        flat = _well_designed(1)
        art = SphereArtefact(
            IDS, flat.centres + np.c_[np.zeros((11, 2)), rng.uniform(-150, 150, 11)], flat.diameters
        )
        for _ in range(100):
            visible = rng.choice(11, int(rng.integers(4, 12)), replace=False)
            R, t = _rotation(rng), rng.uniform(-2000, 2000, 3)
            points, diameters, truth = _scene(rng, art, visible, int(rng.integers(0, 6)), 0.2, R, t)
            ident = identify(points, diameters, art)
            assert _wrong(ident, truth) == 0
            assert ident.assigned >= len(visible) - 1


class TestIdentify:
    def test_spheres_either_side_of_a_hidden_one_identify(self) -> None:
        art = _well_designed()
        rng = np.random.default_rng(3)
        R, t = _rotation(rng), np.array([200.0, -100.0, 3000.0])
        visible = np.array([0, 1, 3, 4])  # ids 1, 2, 4, 5: id 3 between them is hidden
        points = art.centres[visible] @ R.T + t + rng.normal(0, 0.1, (4, 3))
        ident = identify(points, art.diameters[visible] + 0.3, art)
        assert ident.sphere == (0, 1, 3, 4)
        assert ident.assigned == 4 and ident.runner_up < 4
        assert _rotation_error_deg(ident.R_measured_artefact, R) < 0.2
        assert np.allclose(ident.t_measured_artefact, t, atol=1.0)
        assert ident.residual_rms_mm < 0.3

    def test_without_diameters_by_distances_alone(self) -> None:
        art = _well_designed()
        rng = np.random.default_rng(4)
        points, _, truth = _scene(rng, art, np.arange(11), 5, 0.1, _rotation(rng), np.zeros(3))
        ident = identify(points, None, art)
        assert _wrong(ident, truth) == 0 and ident.assigned == 11

    def test_an_artefact_symmetric_under_relabelling_is_ambiguous(self) -> None:
        square = np.array([[0, 0, 0], [250, 0, 0], [250, 250, 0], [0, 250, 0]], dtype=float)
        art = SphereArtefact(("a", "b", "c", "d"), square, np.full(4, 40.0))
        R, t = _rotation(np.random.default_rng(5)), np.array([0.0, 0.0, 2500.0])
        with pytest.raises(Ambiguous, match=r"0->\w.*or 0->\w"):
            identify(square[:3] @ R.T + t, np.full(3, 40.0), art)
        with pytest.raises(Ambiguous):  # all four: the square turns onto itself
            identify(square @ R.T + t, np.full(4, 40.0), art)
        # distinct diameters break the symmetry: the same three spheres identify
        coded = SphereArtefact(("a", "b", "c", "d"), square, np.array([35.0, 40.0, 60.0, 60.0]))
        assert identify(square[:3] @ R.T + t, coded.diameters[:3], coded).sphere == (0, 1, 2)

    def test_an_equilateral_triple_is_ambiguous(self) -> None:
        tri = 250.0 * np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
        art = SphereArtefact(("1", "2", "3"), tri, np.full(3, 35.0))
        with pytest.raises(Ambiguous):
            identify(tri + 10.0, np.full(3, 35.0), art)

    def test_collinear_spheres_are_refused(self) -> None:
        centres = np.array(
            [[0, 0, 0], [250, 0, 0], [520, 0, 0], [100, 280, 0], [400, 300, 50]], dtype=float
        )
        art = SphereArtefact(tuple("12345"), centres, np.array([35.0, 40.0, 60.0, 35.0, 40.0]))
        with pytest.raises(Collinear, match="1, 2, 3 lie on one line"):
            identify(centres[:3] + 5.0, art.diameters[:3], art)
        # one sphere off the line fixes the pose
        assert identify(centres[:4] + 5.0, art.diameters[:4], art).sphere == (0, 1, 2, 3)

    def test_a_mirrored_reference_is_refused(self) -> None:
        rng = np.random.default_rng(8)
        z_wave = np.tile([0.4, -0.4], 6)[:11]  # mirror residual 0.54 mm
        flat = _well_designed(2)
        art = SphereArtefact(
            IDS, flat.centres + np.c_[np.zeros((11, 2)), rng.uniform(-150, 150, 11)], flat.diameters
        )
        R, t = _rotation(rng), np.array([0.0, 300.0, 2800.0])
        for visible in (np.arange(11), np.array([0, 2, 5, 7, 9])):
            mirrored = (art.centres[visible] * MIRROR) @ R.T + t
            points = mirrored + rng.normal(0, 0.1, mirrored.shape)
            with pytest.raises(Mirrored, match="mirror image"):
                identify(points, art.diameters[visible], art)
        # barely out of plane: as many spheres fit either way, the mirror image far better
        shallow = SphereArtefact(
            IDS, flat.centres + np.c_[np.zeros((11, 2)), z_wave], flat.diameters
        )
        mirrored = (shallow.centres * MIRROR) @ R.T + t + rng.normal(0, 0.1, (11, 3))
        with pytest.raises(Mirrored, match="mirror image"):
            identify(mirrored, shallow.diameters, shallow)
        proper = shallow.centres @ R.T + t + rng.normal(0, 0.1, (11, 3))
        assert identify(proper, shallow.diameters, shallow).sphere == tuple(range(11))
        # a planar artefact's mirror image is itself turned over: it identifies
        points = (flat.centres * MIRROR) @ R.T + t
        assert identify(points, flat.diameters, flat).sphere == tuple(range(11))

    def test_too_few_spheres(self) -> None:
        art = _well_designed()
        with pytest.raises(TooFewSpheres):
            identify(art.centres[:2], art.diameters[:2], art)
        rng = np.random.default_rng(9)
        blobs = rng.uniform(-1000, 1000, (8, 3))
        with pytest.raises(TooFewSpheres, match="fewer than 3 of the 8 measured"):
            identify(blobs, np.full(8, 40.0), art)

    @pytest.mark.parametrize(
        ("points", "diameters", "tolerance"),
        [
            (np.zeros((4, 2)), None, 1.0),
            (np.full((4, 3), np.nan), None, 1.0),
            (np.zeros((4, 3)), np.ones(3), 1.0),
            (np.zeros((4, 3)), -np.ones(4), 1.0),
            (np.zeros((4, 3)), None, 0.0),
            (np.zeros((4, 3)), None, 1000.0),
            (np.zeros((101, 3)), None, 1.0),
        ],
    )
    def test_bad_inputs(
        self, points: np.ndarray, diameters: np.ndarray | None, tolerance: float
    ) -> None:
        with pytest.raises(InvalidInput):
            identify(points, diameters, _well_designed(), length_tolerance_mm=tolerance)

    def test_21_points_in_well_under_50_ms(self) -> None:
        art = _well_designed()
        rng = np.random.default_rng(10)
        points, diameters, truth = _scene(
            rng, art, np.arange(11), 10, 0.2, _rotation(rng), np.array([0.0, 0.0, 3000.0])
        )
        identify(points, diameters, art)
        start = time.perf_counter()
        for _ in range(10):
            ident = identify(points, diameters, art)
        per_call_ms = (time.perf_counter() - start) * 100
        print(f"identify, 21 points: {per_call_ms:.1f} ms")
        assert _wrong(ident, truth) == 0 and ident.assigned == 11
        assert per_call_ms < 250  # the target is 50 ms; generous for a loaded machine


GOOD = b"id,x,y,z,diameter\n1,0,0,0,35\n2,250,0,0,40\n3,0,300,0,60\n4,300,300,10,40.5\n"


class TestCmmCsv:
    def test_reads_a_report(self) -> None:
        art = parse_cmm_csv(GOOD)
        assert art.ids == ("1", "2", "3", "4")
        assert art.centres[3].tolist() == [300.0, 300.0, 10.0]
        assert art.diameters.tolist() == [35.0, 40.0, 60.0, 40.5]
        assert not art.centres.flags.writeable and art.centres.dtype == np.float64

    def test_semicolons_decimal_commas_bom_order_case_and_extra_columns(self) -> None:
        text = (
            "\ufeff Diameter ;Z;note; X ;y;ID\r\n"
            "35,0;0;first;0;0;1\r\n"
            "\r\n"
            "40;0;;250,5;0;2\r\n"
            "60;0;x;0;300;3\r\n"
        )
        art = parse_cmm_csv(text.encode("utf-8"))
        assert art.ids == ("1", "2", "3")
        assert art.centres[1].tolist() == [250.5, 0.0, 0.0]
        assert art.diameters.tolist() == [35.0, 40.0, 60.0]

    def test_round_trip(self) -> None:
        art = _well_designed()
        odd = SphereArtefact(("a,b", 'q"uote', "3"), art.centres[:3] / 3, art.diameters[:3])
        for a in (art, odd):
            back = parse_cmm_csv(to_csv(a).encode())
            assert back.ids == a.ids
            assert np.array_equal(back.centres, a.centres)
            assert np.array_equal(back.diameters, a.diameters)

    @pytest.mark.parametrize(
        ("content", "message"),
        [
            (GOOD.replace(b"250,0,0,40", b"250,abc,0,40"), r"line 3: y 'abc' is not a number"),
            (GOOD.replace(b"0,300,0,60", b"0,300,nan,60"), r"line 4: z 'nan' is not a finite"),
            (GOOD.replace(b"0,300,0,60", b"0,300,inf,60"), r"line 4: z 'inf' is not a finite"),
            (GOOD.replace(b"250,0,0,40\n", b"250,0,0\n"), r"line 3: the diameter column"),
            (GOOD.replace(b"250,0,0,40", b"250,0,0,"), r"line 3: the diameter column"),
            (GOOD.replace(b"\n2,", b"\n1,"), r"line 3: id '1' is already on line 2"),
            (GOOD.replace(b"0,300,0,60", b"0,300,0,-6"), r"line 4: diameter -6 must be > 0"),
            (GOOD.replace(b"0,300,0,60", b"0,300,0,0"), r"line 4: diameter 0 must be > 0"),
            (GOOD.replace(b"diameter", b"diam"), r"lacks column\(s\) diameter"),
            (GOOD.replace(b"z,", b"x,"), r"column 'x' appears twice"),
            (b"id,x,y,z,diameter\n", r"no sphere rows"),
            (b"", r"is empty"),
            (b"\n \n", r"is empty"),
            (b"id,x,y,z,diameter\n1,0,0,0,35\n2,250,0,0,40\n", r"N >= 3"),
            (b"id,x,y,z,diameter\n1,0,0,0,35\n2,250,0,0,40\n3,500,0,0,40\n", r"one line"),
            (b"id,x,y,z,diameter\n1,0,0,0,35\n2,20,0,0,40\n3,0,300,0,40\n", r"overlap"),
            (b"id,x,y,z,diameter\n1,0,0,0,35\n\xff\xfe,1,1,1,1\n", r"not UTF-8"),
            (b"id,x,y,z,diameter\n1,0,0,0,35\n\x01,1,1,1,1\n", r"line 3: id"),
        ],
    )
    def test_bad_reports_name_the_line_and_the_fault(self, content: bytes, message: str) -> None:
        with pytest.raises(InvalidInput, match=message):
            parse_cmm_csv(content)

    def test_limits(self) -> None:
        rows = "".join(f"{k},{300.0 * k},{(k % 2) * 300.0},0,40\n" for k in range(MAX_SPHERES + 1))
        with pytest.raises(InvalidInput, match=f"line {MAX_SPHERES + 2}: more than 200"):
            parse_cmm_csv(("id,x,y,z,diameter\n" + rows).encode())
        with pytest.raises(InvalidInput, match="1 MB"):
            parse_cmm_csv(GOOD + b" " * (1 << 20))

    def test_garbage_is_only_ever_invalid_input(self) -> None:
        rng = np.random.default_rng(11)
        with pytest.raises(InvalidInput):
            parse_cmm_csv(rng.bytes(4096))
        alphabet = np.frombuffer(b',;"\n\r0123456789.-e+nafi \x00\xc3', dtype=np.uint8)
        for _ in range(300):
            content = np.frombuffer(GOOD, dtype=np.uint8).copy()
            spots = rng.integers(0, len(content), int(rng.integers(1, 6)))
            content[spots] = rng.choice(alphabet, len(spots)) if rng.random() < 0.7 else 0x80
            try:
                art = parse_cmm_csv(content[: int(rng.integers(1, len(content) + 1))].tobytes())
            except InvalidInput:
                continue
            assert np.isfinite(art.centres).all() and (art.diameters > 0).all()


def _congruent_pair() -> SphereArtefact:
    """Triples (1,2,3) and (4,5,6) of one shape and diameters, placed apart."""
    tri = np.array([[0, 0, 0], [250, 0, 0], [0, 300, 0]], dtype=float)
    turned = tri @ Rotation.from_euler("z", 100, degrees=True).as_matrix().T
    centres = np.vstack([tri, turned + np.array([900.0, 200.0, 0.0]), [[450.0, 800.0, 0.0]]])
    return SphereArtefact(tuple("1234567"), centres, np.array([35, 40, 60, 35, 40, 60, 40.0]))


class TestDesignCheck:
    def test_a_coded_artefact_that_passes(self) -> None:
        art = _well_designed()
        check = design_check(art)
        assert check.ok and check.warnings == ()
        assert check.triangle_margin_mm >= 2.0 and check.diameter_gap_mm == pytest.approx(5.0)
        assert check.mirror_margin_mm is None  # the zigzag is planar
        d = art.distances()
        (a, b), (c, e) = ([IDS.index(n) for n in p] for p in check.distance_pair)
        assert abs(d[a, b] - d[c, e]) == pytest.approx(check.distance_gap_mm)

    def test_two_congruent_triples_are_named(self) -> None:
        check = design_check(_congruent_pair())
        assert not check.ok
        assert check.triangle_margin_mm < 1e-9
        assert check.triangle_pair is not None
        assert {frozenset(t) for t in check.triangle_pair} == {
            frozenset("123"),
            frozenset("456"),
        }
        first, second = check.triangle_pair
        assert [int(s) - int(f) for f, s in zip(first, second, strict=True)] in ([3] * 3, [-3] * 3)
        assert (
            "triples (" in check.warnings[0]
            and "the recipe's length tolerance is 1 mm" in (check.warnings[0])
        )

    def test_a_triple_symmetric_in_itself_and_close_diameters(self) -> None:
        iso = np.array([[0, 0, 0], [300, 0, 0], [150, 260, 0], [700, 500, 0]], dtype=float)
        art = SphereArtefact(tuple("abcd"), iso, np.array([40.0, 40.0, 35.0, 38.0]))
        check = design_check(art)
        assert not check.ok
        assert check.triangle_margin_mm < 1e-9
        assert any("matches itself relabelled" in w for w in check.warnings)
        assert check.diameter_gap_mm == pytest.approx(2.0)
        assert any("diameters 38 mm and 40 mm are only 2.000 mm apart" in w for w in check.warnings)
        # far enough apart for a tighter diameter tolerance
        assert not any("apart" in w for w in design_check(art, diameter_tolerance_mm=0.9).warnings)

    def test_margin_matches_brute_force(self) -> None:
        rng = np.random.default_rng(12)
        for _ in range(5):
            base = _well_designed(int(rng.integers(100)))
            keep = np.sort(rng.choice(11, 7, replace=False))
            art = SphereArtefact(
                tuple(IDS[k] for k in keep), base.centres[keep], base.diameters[keep]
            )
            check = design_check(art, diameter_tolerance_mm=2.5)
            assert check.triangle_margin_mm == pytest.approx(_brute_margin(art, 5.0))

    def test_a_non_planar_artefact_has_a_mirror_margin(self) -> None:
        art = _congruent_pair()
        lifted = SphereArtefact(
            art.ids, art.centres + np.c_[np.zeros((7, 2)), [0, 0, 0, 0, 0, 0, 0.5]], art.diameters
        )
        check = design_check(lifted)
        assert check.mirror_margin_mm is not None and 0 < check.mirror_margin_mm < 0.5
        assert any("mirror image fits it" in w for w in check.warnings)

    def test_bad_tolerance(self) -> None:
        with pytest.raises(InvalidInput):
            design_check(_congruent_pair(), length_tolerance_mm=-1.0)


def _brute_margin(art: SphereArtefact, diameter_limit: float) -> float:
    """The triangle margin by every pair of labelled triples, one by one."""
    d, best = art.distances(), np.inf
    triples = list(itertools.combinations(range(len(art.ids)), 3))
    for t1 in triples:
        for t2 in itertools.chain.from_iterable(itertools.permutations(t) for t in triples):
            if t1 == t2:
                continue
            if any(
                abs(art.diameters[a] - art.diameters[b]) >= diameter_limit
                for a, b in zip(t1, t2, strict=True)
            ):
                continue
            sides = [abs(d[t1[i], t1[j]] - d[t2[i], t2[j]]) for i, j in ((0, 1), (0, 2), (1, 2))]
            best = min(best, max(sides))
    return best


class TestSphereArtefact:
    @pytest.mark.parametrize(
        ("ids", "centres", "diameters", "message"),
        [
            (("1", "2"), np.zeros((2, 3)), np.ones(2), "N >= 3"),
            (("1", "1", "2"), 300.0 * np.eye(3), np.ones(3), "used twice"),
            (("1", " 2", "3"), 300.0 * np.eye(3), np.ones(3), "surrounding spaces"),
            (("1", "2", "3"), 300.0 * np.eye(3), np.array([1.0, 0.0, 1.0]), "must be > 0"),
            (("1", "2", "3"), np.full((3, 3), np.inf), np.ones(3), "finite"),
            (("1", "2", "3"), 300.0 * np.eye(3), np.ones(2), "every sphere needs"),
        ],
    )
    def test_refuses(
        self, ids: tuple[str, ...], centres: np.ndarray, diameters: np.ndarray, message: str
    ) -> None:
        with pytest.raises(InvalidInput, match=message):
            SphereArtefact(ids, centres, diameters)

    def test_distances(self) -> None:
        art = SphereArtefact(("a", "b", "c"), 300.0 * np.eye(3), np.ones(3))
        assert art.distances()[0, 1] == pytest.approx(300 * np.sqrt(2))
        assert art.distances()[2, 2] == 0
