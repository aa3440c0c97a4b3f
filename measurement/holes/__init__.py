"""Stereo measurement of hole arrays (paper 000), the stages of the hole_array pipeline.

recipe: the layout, station priors and datum a recipe names. station: one station's holes,
from the edge-enhancement feature algorithm (``extract``; its baselines in ``baselines``)
through matching and triangulation in the calibrated pair (``stereo``) to the top-rim refit
(``top_rim``) and identification. stitch: the stations joined in the part frame. checks: the
job's own redundancy against its stated u. report and features: the recipe's tolerance
features, with ``sensitivity`` for the calibration's share. scene and overlay: the 3D view
and the annotated images.
"""
