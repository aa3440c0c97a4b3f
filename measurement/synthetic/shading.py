"""Light on surfaces: point lights and a sky, and a physically based metal BRDF.

The BRDF is Cook-Torrance's microfacet model with the GGX (Trowbridge-Reitz) distribution,
Smith's shadowing-masking (Schlick-GGX form) and Schlick's Fresnel approximation, plus a
Lambertian part for the diffuse scattering of a machined or blasted surface. Radiance is
relative (1 is white); a light's ``intensity`` is the irradiance it gives at 100 mm, square to
it. The sky is uniform over the upper hemisphere; a surface sees the fraction of it that its
surroundings leave open (``sky``, cosine-weighted), reflected by its diffuse albedo plus its
specular reflectance at normal incidence.
"""

from dataclasses import dataclass

import numpy as np

REFERENCE_DISTANCE_MM = 100.0


@dataclass(frozen=True)
class PointLight:
    position: tuple[float, float, float]  # world mm
    intensity: float


@dataclass(frozen=True)
class Lighting:
    lights: tuple[PointLight, ...]
    sky: float = 0.0  # radiance of the uniform sky

    def towards_lights(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit directions (L, N, 3) from world points (N, 3) to each light and the
        irradiance (L, N) each light gives square to that direction."""
        pos = np.array([light.position for light in self.lights], dtype=np.float64)
        d = pos[:, None, :] - points[None, :, :]
        dist = np.linalg.norm(d, axis=2)
        power = np.array([light.intensity for light in self.lights])[:, None]
        return d / dist[..., None], power * (REFERENCE_DISTANCE_MM / dist) ** 2


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


@dataclass(frozen=True)
class Metal:
    """diffuse: albedo of the Lambertian part; f0: the specular reflectance at normal
    incidence (Fresnel); roughness: GGX alpha (0.05 polished .. 0.5 blasted)."""

    diffuse: float
    f0: float
    roughness: float

    def brdf(self, n: np.ndarray, to_light: np.ndarray, to_eye: np.ndarray) -> np.ndarray:
        """BRDF values (...) for unit normals, light and view directions (..., 3)."""
        nl = np.clip(_dot(n, to_light), 1e-6, None)
        nv = np.clip(_dot(n, to_eye), 1e-6, None)
        h = to_light + to_eye
        h /= np.linalg.norm(h, axis=-1, keepdims=True)
        nh = np.clip(_dot(n, h), 0.0, 1.0)
        a2 = self.roughness**2
        distribution = a2 / (np.pi * (nh**2 * (a2 - 1.0) + 1.0) ** 2)
        k = self.roughness / 2
        masking = (nl / (nl * (1 - k) + k)) * (nv / (nv * (1 - k) + k))
        fresnel = self.f0 + (1 - self.f0) * (1 - np.clip(_dot(to_eye, h), 0, 1)) ** 5
        return self.diffuse / np.pi + distribution * masking * fresnel / (4 * nl * nv)

    def radiance(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        to_eye: np.ndarray,
        lighting: Lighting,
        lit: np.ndarray | None = None,
        sky: np.ndarray | float = 1.0,
        albedo: np.ndarray | float = 1.0,
    ) -> np.ndarray:
        """Radiance (N,) towards the eye of world points (N, 3) with unit normals (N, 3),
        ``to_eye`` (N, 3) unit directions to the camera.

        lit: (L, N) which lights each point sees (None: all that face it); sky: the open
        fraction of the sky per point; albedo: a factor per point (stains, texture).
        """
        out = np.zeros(len(points))
        if lighting.lights:
            to_light, irradiance = lighting.towards_lights(points)
            cos = _dot(normals[None], to_light)
            facing = (cos > 0) & (_dot(normals, to_eye) > 0)[None]
            if lit is not None:
                facing &= lit
            f = self.brdf(normals[None], to_light, to_eye[None])
            out = np.sum(np.where(facing, f * irradiance * cos, 0.0), axis=0)
        out = out + lighting.sky * np.asarray(sky) * (self.diffuse + self.f0)
        return np.asarray(albedo) * out
