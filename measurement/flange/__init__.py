"""Paper 002: the pose of a pipe flange's coloured docking interface from a stereo pair."""
