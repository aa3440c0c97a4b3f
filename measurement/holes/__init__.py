"""Stereo measurement of hole arrays (paper 000): the edge-enhancement feature algorithm and
its baselines (``extract``, ``baselines``), matching and triangulation of hole centres in a
calibrated pair (``stereo``), stitching of several stations into the part frame
(``stitch``) and the recipe's tolerance features (``report``)."""
