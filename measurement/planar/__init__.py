"""Monocular planar gauging (paper 001): backlit part edges on a calibrated plane.

recipe: the regions and measurements a recipe names; edges: subpixel edges in each region and
their fits; dimensions: values and fit uncertainties of the measurements; repeat: the stack's
split-half check; side_walls: where a non-telecentric lens sees a part's wall; report: the
features; scene and overlay: what the 3D view and the annotated image show. The pipeline that
runs these stages is measurement.pipelines.planar_gauge.
"""
