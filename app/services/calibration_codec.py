"""The stored calibration result: one pydantic model for the JSON kept on a calibration
session and the body of its REST import, and its conversion to and from the library's
Calibration (millimetres and radians; docs/conventions.md for the covariance orders)."""

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, Field

from measurement.camera import Calibration, CameraIntrinsics, CameraPose, PlanePose, RigSolution

Row3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class CameraCalibration(BaseModel):
    camera_matrix: list[Row3] = Field(min_length=3, max_length=3)
    dist_coeffs: list[float]
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    model: Literal["pinhole", "fisheye"] = "pinhole"
    covariance: list[list[float]] | None = Field(
        None, description="covariance of the estimated parameters named by covariance_params"
    )
    covariance_params: list[str] = Field(
        [], description="fx, fy, cx, cy and the distortion coefficients the covariance covers"
    )


REFERENCE_PLANE_FRAME = (
    "The reference-plane frame, in which planar_gauge recipes place their regions (mm): "
    "Z = 0 is the surface the target lay on in the ref* views (the target's thickness taken "
    "off); the origin and the X and Y axes are the target's own (OpenCV's first inner corner; "
    "X along the first row of corners, Y along the first column; a ChArUco board fixes which "
    "corner is first, a plain chessboard may be found turned by 180 degrees); Z = X x Y points "
    "away from the camera, so the camera sits at negative Z; a recipe's part_height_mm is the "
    "height of the measured edges above Z = 0, towards the camera. x_cam = R_cam_plane @ "
    "x_plane + t_cam_plane."
)


class PlaneCalibration(BaseModel):
    __doc__ = REFERENCE_PLANE_FRAME

    R_cam_plane: list[Row3] = Field(min_length=3, max_length=3)
    t_cam_plane: list[float] = Field(min_length=3, max_length=3, description="mm")
    covariance: list[list[float]] | None = Field(
        None,
        description="joint covariance of the camera's parameters, then rotation vector (rad) "
        "and translation (mm) of the plane pose",
    )


class CameraPoseCalibration(BaseModel):
    reference: str = Field(description="role of the camera whose frame the pose is given in")
    R_cam_ref: list[Row3] = Field(min_length=3, max_length=3)
    t_cam_ref: list[float] = Field(
        min_length=3, max_length=3, description="mm; x_cam = R_cam_ref @ x_ref + t_cam_ref"
    )
    covariance: list[list[float]] | None = Field(
        None,
        description="joint covariance of the pose (rotation vector, rad; translation, mm), "
        "then the reference camera's and this camera's parameters in their covariance_params "
        "order",
    )


class RigSolutionCalibration(BaseModel):
    method: Literal["bundle", "pairwise"] = Field(
        description="bundle: one adjustment of all cameras; pairwise: each further camera "
        "from its pair with the reference camera"
    )
    loop_closure_deg: float | None = Field(None, description="the pairwise loop closure")
    loop_closure_mm: float | None = None
    parameters: list[str] = Field(
        [], description="what the joint covariance covers: 'c1.fx', ..., 'c2.rx', 'c2.tz'"
    )
    covariance: list[list[float]] | None = Field(
        None, description="the bundle's joint covariance of all cameras' parameters and poses"
    )


class CalibrationResult(BaseModel):
    cameras: dict[str, CameraCalibration] = Field(min_length=1)
    reference_planes: dict[str, PlaneCalibration] = {}
    extrinsics: dict[str, CameraPoseCalibration] = Field(
        {}, description="pose of each further camera of a stereo or multi-camera rig"
    )
    rig: RigSolutionCalibration | None = Field(
        None, description="how a rig of three or more cameras was solved, and its check"
    )


def _matrix(value: list[list[float]] | None) -> np.ndarray | None:
    return None if value is None else np.array(value, dtype=np.float64)


def to_measurement(result: dict[str, Any]) -> Calibration:
    """Stored result JSON -> the library's Calibration; ValueError (a pydantic
    ValidationError, or InvalidInput from the library) for what is not a calibration."""
    r = CalibrationResult.model_validate(result)
    cameras = {
        role: CameraIntrinsics(
            camera_matrix=np.array(c.camera_matrix),
            dist_coeffs=np.array(c.dist_coeffs),
            width=c.width,
            height=c.height,
            model=c.model,
            covariance=_matrix(c.covariance),
            covariance_params=tuple(c.covariance_params),
        )
        for role, c in r.cameras.items()
    }
    planes = {
        role: PlanePose(np.array(p.R_cam_plane), np.array(p.t_cam_plane), _matrix(p.covariance))
        for role, p in r.reference_planes.items()
    }
    poses = {
        role: CameraPose(
            p.reference, np.array(p.R_cam_ref), np.array(p.t_cam_ref), _matrix(p.covariance)
        )
        for role, p in r.extrinsics.items()
    }
    rig = (
        None
        if r.rig is None
        else RigSolution(
            r.rig.method,
            r.rig.loop_closure_deg,
            r.rig.loop_closure_mm,
            tuple(r.rig.parameters),
            _matrix(r.rig.covariance),
        )
    )
    return Calibration(cameras=cameras, reference_planes=planes, poses=poses, rig=rig)


def _rows(a: np.ndarray | None) -> Any:
    return None if a is None else a.tolist()


def from_measurement(calibration: Calibration) -> dict[str, Any]:
    """The library's Calibration -> result JSON (the inverse of :func:`to_measurement`)."""
    result = CalibrationResult(
        cameras={
            role: CameraCalibration(
                camera_matrix=c.camera_matrix.tolist(),
                dist_coeffs=c.dist_coeffs.tolist(),
                width=c.width,
                height=c.height,
                model=c.model,
                covariance=_rows(c.covariance),
                covariance_params=list(c.covariance_params) if c.covariance is not None else [],
            )
            for role, c in calibration.cameras.items()
        },
        reference_planes={
            role: PlaneCalibration(
                R_cam_plane=p.R_cam_plane.tolist(),
                t_cam_plane=p.t_cam_plane.tolist(),
                covariance=_rows(p.covariance),
            )
            for role, p in calibration.reference_planes.items()
        },
        extrinsics={
            role: CameraPoseCalibration(
                reference=p.reference,
                R_cam_ref=p.R_cam_ref.tolist(),
                t_cam_ref=p.t_cam_ref.tolist(),
                covariance=_rows(p.covariance),
            )
            for role, p in calibration.poses.items()
        },
        rig=None
        if (g := calibration.rig) is None
        else RigSolutionCalibration(
            method=g.method,
            loop_closure_deg=g.loop_deg,
            loop_closure_mm=g.loop_mm,
            parameters=list(g.parameters),
            covariance=_rows(g.covariance),
        ),
    )
    out = result.model_dump(mode="json", exclude_none=True)
    for camera in out["cameras"].values():  # the shape stored before this model existed
        if "covariance" not in camera:
            del camera["covariance_params"]
    if not out["extrinsics"]:
        del out["extrinsics"]
    return out
