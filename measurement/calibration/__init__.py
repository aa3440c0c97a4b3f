"""Camera calibration: target detection, mono/stereo/multi-camera solvers, reference planes,
and the quality report that says whether a calibration can be trusted."""
