"""Angle units. Inside the numerical core every angle is in radians.

At the user's edge: arcsec for calibration parameters and detector
offsets, arcmin for beams, degrees for sky positions (as the paper does).
"""

from __future__ import annotations

import math

__all__ = ["DEG", "ARCMIN", "ARCSEC", "FWHM_TO_SIGMA"]

DEG = math.pi / 180.0
"""One degree in radians."""
ARCMIN = DEG / 60.0
"""One arcminute in radians."""
ARCSEC = DEG / 3600.0
"""One arcsecond in radians."""
FWHM_TO_SIGMA = 1.0 / math.sqrt(8.0 * math.log(2.0))
"""Gaussian sigma per unit FWHM."""
