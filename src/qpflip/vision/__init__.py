"""Marker detection, Bezier fit and shape features of the page edge (paper sec. IV, eq. 7)."""
