"""Color constants shared by data loading and losses."""

LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)
"""Rec. 709 luminance weights of (R, G, B), as the paper (its eq. 5)."""
