"""Scoring, sweeps and the command line."""

import formats  # noqa: F401  (loads OpenCV before pycolmap; see formats/__init__.py)
