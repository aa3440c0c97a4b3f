"""Calibration results as OpenCV FileStorage YAML, both ways (an I/O edge of the service).

One camera: OpenCV's sample names (camera_matrix, distortion_coefficients, image_width,
image_height). Several: the same names prefixed with the camera role (left_camera_matrix...),
stereo pairs as <a>_<b>_R, _T, _R1, _R2, _P1, _P2, _Q, reference planes as
<role>_R_cam_plane, <role>_t_cam_plane.
"""

import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np


def to_yaml(result: dict[str, Any], provenance: dict[str, Any] | None = None) -> str:
    """The result as OpenCV FileStorage YAML; provenance (calibration_id, name, verdict, and
    per camera rms_px) is written too, with each camera's covariance where it has one."""
    provenance = provenance or {}
    with tempfile.TemporaryDirectory() as d:
        path = str(Path(d) / "calibration.yml")
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
        for key in ("calibration_id", "calibration_name", "verdict", "rule"):
            if provenance.get(key) is not None:
                value = provenance[key]
                fs.write(key, value if isinstance(value, int) else str(value))
        single = len(result["cameras"]) == 1
        for role, cam in result["cameras"].items():
            prefix = "" if single else f"{role}_"
            rms = provenance.get("rms_px", {}).get(role)
            if rms is not None:
                fs.write(prefix + "rms_px", float(rms))
            if cam.get("covariance") is not None:
                fs.write(prefix + "covariance_params", " ".join(cam["covariance_params"]))
                fs.write(prefix + "covariance", np.array(cam["covariance"]))
            fs.write(prefix + "camera_matrix", np.array(cam["camera_matrix"]))
            fs.write(
                prefix + "distortion_coefficients", np.array(cam["dist_coeffs"]).reshape(1, -1)
            )
            fs.write(prefix + "image_width", int(cam["width"]))
            fs.write(prefix + "image_height", int(cam["height"]))
            fs.write(prefix + "camera_model", cam["model"])
        for role, plane in result.get("reference_planes", {}).items():
            fs.write(f"{role}_R_cam_plane", np.array(plane["R_cam_plane"]))
            fs.write(f"{role}_t_cam_plane", np.array(plane["t_cam_plane"]).reshape(3, 1))
        for pair, s in result.get("stereo", {}).items():
            key = pair.replace("-", "_")
            for name in ("R", "R1", "R2", "P1", "P2", "Q"):
                fs.write(f"{key}_{name}", np.array(s[name]))
            fs.write(f"{key}_T", np.array(s["t"]).reshape(3, 1))
        fs.release()
        return Path(path).read_text()


def from_yaml(text: str, roles: list[str]) -> dict[str, Any]:
    """Cameras (and reference planes) from a FileStorage YAML; ``roles``: the rig's cameras,
    for files without role prefixes (one camera) or with them. Raises ValueError."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "calibration.yml"
        path.write_text(text)
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except cv2.error as exc:
            raise ValueError(f"not an OpenCV FileStorage file: {exc.err}") from exc
        cameras, planes = {}, {}
        candidates = [("", roles[0])] if len(roles) == 1 else []
        candidates += [(f"{r}_", r) for r in roles]
        for prefix, role in candidates:
            K = fs.getNode(prefix + "camera_matrix").mat()
            if K is None:
                continue
            d = fs.getNode(prefix + "distortion_coefficients").mat()
            model_node = fs.getNode(prefix + "camera_model")
            cameras[role] = {
                "camera_matrix": K.tolist(),
                "dist_coeffs": [] if d is None else d.ravel().tolist(),
                "width": int(fs.getNode(prefix + "image_width").real()),
                "height": int(fs.getNode(prefix + "image_height").real()),
                "model": model_node.string() if not model_node.empty() else "pinhole",
            }
            if cameras[role]["width"] <= 0 or cameras[role]["height"] <= 0:
                raise ValueError(f"{prefix}image_width and {prefix}image_height are missing")
            R = fs.getNode(f"{role}_R_cam_plane").mat()
            if R is not None:
                t = fs.getNode(f"{role}_t_cam_plane").mat()
                if t is None:
                    raise ValueError(f"{role}_R_cam_plane is given without {role}_t_cam_plane")
                planes[role] = {"R_cam_plane": R.tolist(), "t_cam_plane": t.ravel().tolist()}
        fs.release()
    if not cameras:
        raise ValueError(f"no camera_matrix found (looked for roles {roles})")
    return {"cameras": cameras, "reference_planes": planes}
