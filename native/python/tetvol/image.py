# SPDX-License-Identifier: GPL-3.0-or-later
"""Writing rendered images through OpenImageIO.

Inside Blender the add-on uses Blender's bundled OpenImageIO module; outside it
the OpenImageIO wheel. The native core links no image library.
"""
from __future__ import annotations


import numpy as np

from ._checks import path_argument, real_array
from .errors import InvalidArgumentError


def _oiio():
    try:
        import OpenImageIO
    except ImportError:
        raise InvalidArgumentError("writing images needs OpenImageIO: pip install OpenImageIO") from None
    return OpenImageIO


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def to_srgb8(rgba: np.ndarray) -> np.ndarray:
    """Premultiplied linear RGBA -> 8-bit sRGB-encoded colour with straight (unassociated) alpha."""
    rgba = np.asarray(rgba, dtype=np.float64)
    alpha = np.clip(rgba[..., 3:4], 0.0, 1.0)
    straight = np.divide(rgba[..., :3], alpha, out=np.zeros_like(rgba[..., :3]), where=alpha > 0)
    out = np.concatenate([linear_to_srgb(straight), alpha], axis=-1)
    return np.round(out * 255.0).astype(np.uint8)


def write_image(path, rgba, *, depth=None, exr_type: str = "half") -> None:
    """Write an (H, W, 4) premultiplied linear RGBA image.

    ``.exr``: linear premultiplied, ``exr_type`` "half" or "float", with an
    optional depth channel Z. ``.png``: 8-bit, sRGB-encoded, straight alpha.
    """
    path = path_argument(path, "path")
    rgba = real_array(rgba, "rgba", "an (H, W, 4) array of numbers")
    if rgba.ndim != 3 or rgba.shape[2] != 4:
        raise InvalidArgumentError(f"rgba: expected an array of shape (H, W, 4), got {rgba.shape}")
    if not np.all(np.isfinite(rgba)):
        raise InvalidArgumentError("rgba contains NaN or infinite values")
    ext = path.suffix.lower()
    if ext not in (".exr", ".png"):
        raise InvalidArgumentError(f"{path}: unsupported image format '{ext}' (use .exr or .png)")
    if exr_type not in ("half", "float"):
        raise InvalidArgumentError(f"exr_type must be 'half' or 'float', got {exr_type!r}")
    if path.parent and not path.parent.exists():
        raise InvalidArgumentError(f"{path}: folder {path.parent} does not exist")
    oiio = _oiio()
    height, width = rgba.shape[:2]
    if ext == ".exr":
        channels = ["R", "G", "B", "A"]
        data = np.asarray(rgba, dtype=np.float32)
        if depth is not None:
            z = real_array(depth, "depth", "an (H, W) array of numbers").astype(np.float32)
            if z.shape != (height, width):
                raise InvalidArgumentError(f"depth: expected shape {(height, width)}, got {z.shape}")
            data = np.concatenate([data, z[..., None]], axis=-1)
            channels.append("Z")
        spec = oiio.ImageSpec(width, height, len(channels), exr_type)
        spec.attribute("compression", "zip")
    else:
        data = to_srgb8(rgba)
        channels = ["R", "G", "B", "A"]
        spec = oiio.ImageSpec(width, height, 4, "uint8")
        spec.attribute("oiio:UnassociatedAlpha", 1)  # the data is already straight alpha
        spec.attribute("oiio:ColorSpace", "sRGB")
    spec.channelnames = tuple(channels)
    spec.alpha_channel = 3
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise InvalidArgumentError(f"{path}: OpenImageIO cannot write this file ({oiio.geterror()})")
    try:
        if not out.open(str(path), spec) or not out.write_image(np.ascontiguousarray(data)):
            raise InvalidArgumentError(f"{path}: writing failed ({out.geterror()})")
    finally:
        out.close()
