"""The file contract that sim, pipeline and bench share (DESIGN.md), written once.

Atomic writes (`files`), frame names (`names`), the (s, θ) grid JSON (`grid`), centreline
JSON (`centreline`), camera and inspection files (`observed`), TUM trajectories (`tum`),
PNG images (`images`), PLY meshes and clouds (`ply`), H.264 video (`video`), the folder
layouts of datasets and runs (`layout`), versions and the code's identity (`versions`) and
the one error base class (`errors`). This package imports none of sim, pipeline and bench;
all three import it.
"""

# Load order matters: with pycolmap 4.2.1 imported before OpenCV in a fresh interpreter,
# cv2.imencode(".png") aborts with "free(): invalid pointer". OpenCV first avoids it, and
# every part of BoreBench imports this package before pycolmap.
import cv2  # noqa: F401
