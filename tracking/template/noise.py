"""How noisy a grey image is, for a loss test that follows a camera's gain and noise."""

import math

import cv2
import numpy as np

# Immerkaer's mask: the difference of two Laplacians, which cancels smooth image structure
# (up to second order) and leaves the pixel noise
_MASK = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def noise_share(gray: np.ndarray) -> float:
    """The share of an image's grey-level variance that is pixel noise, in [0, 1], for
    an image of at least 3 x 3. The noise's variance is J. Immerkaer's estimate ("Fast
    noise variance estimation", 1996): the mean absolute response to _MASK, scaled by
    sqrt(pi / 2) / 6 for Gaussian noise. A normalised match's residual follows this share
    (noise over signal), not the noise alone: a gain that falls under constant noise
    raises it too. Fine texture adds to the estimate, so it compares the same scene
    frame to frame; it is no absolute measure. A flat image is all noise (1)."""
    if gray.ndim != 2 or gray.shape[0] < 3 or gray.shape[1] < 3:
        raise ValueError(f"a grey image of at least 3 x 3 pixels, not {gray.shape}")
    g = gray.astype(np.float32, copy=False)
    response = cv2.filter2D(g, -1, _MASK)[1:-1, 1:-1]
    sigma = cv2.norm(response, cv2.NORM_L1) / response.size * math.sqrt(math.pi / 2.0) / 6.0
    _, std = cv2.meanStdDev(g)
    total = float(std[0, 0]) ** 2
    if total <= sigma * sigma:
        return 1.0
    return sigma * sigma / total
