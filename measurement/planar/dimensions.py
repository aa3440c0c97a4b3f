"""The recipe's dimensions, and their fit uncertainties, from the regions' fitted edges."""

from collections.abc import Mapping

import numpy as np

from measurement.gauging import Edge, dimension, fit_uncertainty
from measurement.planar.recipe import PlanarGaugeParams


def dimensions(params: PlanarGaugeParams, edges: Mapping[str, Edge]) -> np.ndarray:
    """(M,) values of the recipe's measurements (mm, or degrees for angles)."""
    return np.array([dimension(m.kind, [edges[r] for r in m.regions]) for m in params.measurements])


def fit_uncertainties(params: PlanarGaugeParams, edges: Mapping[str, Edge]) -> np.ndarray:
    """(M,) standard uncertainties of those values from the edges' fit covariances."""
    return np.array(
        [fit_uncertainty(m.kind, [edges[r] for r in m.regions]) for m in params.measurements]
    )
