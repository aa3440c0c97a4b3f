"""A drawn flange ring (a red-orange annulus on a textured grey wall, 640 x 480) for the
colour-threshold tests, and a point on it."""

import cv2
import numpy as np

CENTRE, OUTER, INNER, TURN = (330, 240), (130, 110), (100, 84), 20  # the ring's ellipses, px
RING_AREA = np.pi * (OUTER[0] * OUTER[1] - INNER[0] * INNER[1])
ON_RING = (CENTRE[0] + 115, CENTRE[1])  # between the two ellipses (turned 20 degrees)


def ring_frame(solid: bool = False) -> np.ndarray:
    """A red-orange ring (or a solid disk: no annulus) on a textured grey wall, 640 x 480."""
    rng = np.random.default_rng(5)
    wall = cv2.GaussianBlur(rng.normal(110, 40, (480, 640)).astype(np.float32), (0, 0), 2)
    img = cv2.cvtColor(np.clip(wall, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    cv2.ellipse(img, CENTRE, OUTER, TURN, 0, 360, (30, 70, 215), -1, cv2.LINE_AA)
    if not solid:
        cv2.ellipse(img, CENTRE, INNER, TURN, 0, 360, (40, 40, 40), -1, cv2.LINE_AA)
    return np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
