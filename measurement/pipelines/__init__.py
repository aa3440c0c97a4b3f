"""Measurement pipelines; importing this package registers every one of them."""

from measurement.pipelines import circle_gauge, planar_gauge
from measurement.pipelines.base import all_pipelines, get_pipeline

__all__ = ["all_pipelines", "circle_gauge", "get_pipeline", "planar_gauge"]
