"""Measurement pipelines; importing this package registers every one of them."""

from measurement.pipelines import circle_gauge, hole_array, planar_gauge
from measurement.pipelines.base import all_pipelines, get_pipeline

__all__ = ["all_pipelines", "circle_gauge", "get_pipeline", "hole_array", "planar_gauge"]
