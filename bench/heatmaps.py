"""Colour maps of error grids for the report: OpenCV's inferno, with a colour for empty cells."""

from __future__ import annotations

import numpy as np


def heat_rgb(grid: np.ndarray, full: float, empty: tuple[int, int, int] = (0, 0, 0)) -> np.ndarray:
    """RGB image of a grid of values (NaN = empty): 0 dark, `full` and more brightest."""
    import cv2

    level = np.clip(np.nan_to_num(grid / full, nan=0.0), 0, 1)
    bgr = cv2.applyColorMap(np.round(level * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    rgb[np.isnan(grid)] = empty
    return rgb
