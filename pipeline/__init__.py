"""Reconstruct-and-unwrap pipelines. They read only what a real camera gives (observed/)."""

import formats  # noqa: F401  (loads OpenCV before pycolmap; see formats/__init__.py)
