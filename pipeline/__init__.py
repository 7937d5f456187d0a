"""Reconstruct-and-unwrap pipelines. They read only what a real camera gives (observed/)."""

# Load order matters: with pycolmap 4.2.1 imported before OpenCV in a fresh interpreter,
# cv2.imencode(".png") aborts with "free(): invalid pointer". OpenCV first avoids it.
import cv2  # noqa: F401
