"""Measurement pipelines; importing this package registers the built-in ones and those that
installed packages offer under the ``cellgauge.pipelines`` entry-point group."""

from measurement.pipelines import circle_gauge, hole_array, planar_gauge
from measurement.pipelines.base import all_pipelines, discover, get_pipeline

discover()

__all__ = [
    "all_pipelines",
    "circle_gauge",
    "discover",
    "get_pipeline",
    "hole_array",
    "planar_gauge",
]
