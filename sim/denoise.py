"""Denoising of the rendered radiance, before the camera's own noise is added.

A path tracer at a few samples per pixel leaves Monte Carlo noise that no camera has: at
brick-well's 4 spp it is about 7 levels of 255 RMS against a 256-spp render, five times
the sensor's shot noise, and it halves the SIFT keypoints found again in the next frame
(docs/simulator.md). Intel Open Image Denoise (`pyoidn`), guided by the first hit's
albedo and shading normal, takes it out at a fraction of the samples' cost; the camera
model then adds the noise a real sensor has. OIDN's CPU filter gives the same result at
any thread count, so a dataset stays reproducible.
"""

from __future__ import annotations

import numpy as np

from formats.errors import BoreBenchError
from formats.threads import held_to


class DenoiserMissingError(BoreBenchError):
    """The spec asks for a denoiser that is not installed."""


def check_denoiser(option: str) -> None:
    """Refuse, in one line naming the option, a denoiser that cannot be loaded."""
    if option == "none":
        return
    try:
        import pyoidn  # noqa: F401
    except (ImportError, OSError) as exc:
        raise DenoiserMissingError(
            f"render.denoise = {option!r}: Intel Open Image Denoise is not installed "
            f"(pip install pyoidn) or does not load ({exc})"
        ) from None


_devices: dict[int, object] = {}


def _device(threads: int):
    """One committed CPU device per thread count: making one takes a good part of a
    small frame's filtering time."""
    import pyoidn

    if threads not in _devices:
        device = pyoidn.Device(pyoidn.OIDN_DEVICE_TYPE_CPU)
        if threads > 0:
            device.set_int("numThreads", threads)
        device.commit()
        _devices[threads] = device
    return _devices[threads]


def denoise_radiance(colour: np.ndarray, albedo: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """OIDN's RT filter on HDR radiance (H, W, 3) with its albedo and normal guides."""
    import pyoidn

    images = {
        "color": np.ascontiguousarray(colour, np.float32),
        "albedo": np.ascontiguousarray(np.clip(albedo, 0.0, 1.0), np.float32),
        "normal": np.ascontiguousarray(np.clip(normal, -1.0, 1.0), np.float32),
    }
    out = np.empty_like(images["color"])
    device = _device(held_to(-1))
    flt = pyoidn.Filter(device, pyoidn.OIDN_FILTER_TYPE_RT)
    try:
        for name, image in images.items():
            flt.set_image(name, image, pyoidn.OIDN_FORMAT_FLOAT3)
        flt.set_image(pyoidn.OIDN_IMAGE_OUTPUT, out, pyoidn.OIDN_FORMAT_FLOAT3)
        flt.set_bool("hdr", True)
        # "balanced" took 1.1-1.7× as long for 1-3 % less error on brick-well at 960 × 480.
        flt.set_int("quality", pyoidn.OIDN_QUALITY_FAST)
        flt.commit()
        flt.execute()
        error = device.get_error()
    finally:
        flt.release()
    if error is not None:
        raise RuntimeError(f"Open Image Denoise failed: {error}")
    return out
