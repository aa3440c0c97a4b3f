"""CellGauge measurement library: pure computation, numpy in, frozen dataclasses out.

Conventions, followed by every module here (in full: docs/conventions.md):

- Pixel coordinates are (x, y) with (0, 0) at the centre of the top-left pixel (OpenCV's
  convention); arrays are indexed ``[row, col]``, so pixel (x, y) is ``image[y, x]``.
- Units are millimetres and radians; degrees appear only at the API edge, labelled.
- Transforms are named by their frames: ``R_cam_plane``, ``t_cam_plane`` map plane points into
  the camera frame, ``x_cam = R_cam_plane @ x_plane + t_cam_plane``.
- Failure is explicit: a :class:`measurement.errors.MeasurementError` subclass with a message a
  person can act on, never a sentinel value.

Nothing here imports web, database or validation frameworks (lint-imports checks it).
"""
