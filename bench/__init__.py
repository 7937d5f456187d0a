"""Scoring, sweeps and the command line."""

import pipeline  # noqa: F401  (loads OpenCV before pycolmap; see pipeline/__init__.py)
