# SPDX-License-Identifier: GPL-3.0-or-later
"""Writing rendered images through OpenImageIO.

Inside Blender the add-on uses Blender's bundled OpenImageIO module; outside it
the OpenImageIO wheel. The native core links no image library.
"""
from __future__ import annotations

from pathlib import Path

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


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The inverse of linear_to_srgb: display (sRGB-encoded) colour to linear radiance."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4))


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


def png_bytes(rgba) -> bytes:
    """An (H, W, 4) premultiplied linear RGBA image as the bytes of a PNG file (8-bit sRGB, straight
    alpha: what write_image writes), for notebooks and web pages."""
    import tempfile
    with tempfile.TemporaryDirectory(prefix="tetvol-png-") as folder:
        path = Path(folder) / "image.png"
        write_image(path, rgba)
        return path.read_bytes()


def _number_label(value: float) -> str:
    return f"{value:.4g}"


def legend(tf, height: int = 256, *, title: str = "", ticks: int = 5, font_size: int = 13,
           text_color=(1.0, 1.0, 1.0)) -> np.ndarray:
    """A colour legend of a transfer function: a vertical bar of its colour (what an opaque region
    of each value shows) from its lowest control value at the bottom to its highest at the top, with
    ``ticks`` labelled values and a ``title`` above, on a transparent background: an (H, W, 4)
    premultiplied linear RGBA image (write it with write_image, or draw it into a frame with
    draw_legend). Text is drawn by OpenImageIO with its bundled font."""
    from ._checks import integer
    height = integer(height, "legend height")
    ticks = integer(ticks, "legend ticks")
    if not 64 <= height <= 8192:
        raise InvalidArgumentError(f"legend: height must be in [64, 8192], got {height}")
    if not 2 <= ticks <= 20:
        raise InvalidArgumentError(f"legend: ticks must be in [2, 20], got {ticks}")
    values = tf.values
    low, high = float(values[0]), float(values[-1])
    if not high > low:
        low, high = low - 0.5, high + 0.5
    labels = [_number_label(v) for v in np.linspace(low, high, ticks)]
    bar_width, margin = max(8, font_size), max(4, font_size // 2)
    top = margin + (font_size + margin if title else 0) + font_size // 2
    bottom = height - margin - font_size // 2
    if bottom - top < 8:
        raise InvalidArgumentError(f"legend: height {height} leaves no room for the bar at font size {font_size}")
    width = margin + bar_width + margin + int(0.62 * font_size * max(len(s) for s in labels)) + margin
    if title:
        width = max(width, 2 * margin + int(0.62 * font_size * len(title)))
    image = np.zeros((height, width, 4), dtype=np.float32)
    rows = np.arange(top, bottom)
    along = high - (rows - top) / max(bottom - 1 - top, 1) * (high - low)   # top row: high
    colour = np.clip(tf.evaluate(along)[:, :3], 0.0, 1.0)
    image[top:bottom, margin:margin + bar_width, :3] = colour[:, None, :]
    image[top:bottom, margin:margin + bar_width, 3] = 1.0
    oiio = _oiio()
    buf = oiio.ImageBuf(oiio.ImageSpec(width, height, 4, "float"))
    ink = tuple(float(c) for c in text_color) + (1.0,)
    for label, y in zip(labels, np.linspace(bottom - 1, top, ticks)):
        image[int(round(y)), margin:margin + bar_width + margin // 2, :] = (*ink[:3], 1.0)   # the tick
        oiio.ImageBufAlgo.render_text(buf, margin + bar_width + margin, int(round(y + 0.35 * font_size)), label,
                                      font_size, "", ink)
    if title:
        oiio.ImageBufAlgo.render_text(buf, margin, margin + font_size, title, font_size, "", ink)
    text = np.asarray(buf.get_pixels(oiio.FLOAT), dtype=np.float32).reshape(height, width, 4)
    return text + image * (1.0 - text[..., 3:4])   # text over the bar (premultiplied "over")


def draw_legend(rgba, tf, *, title: str = "", corner: str = "right", **options) -> np.ndarray:
    """``rgba`` with the colour legend of ``tf`` (see legend) composited over it, against its right
    or left edge and centred vertically, over a translucent dark panel so that it reads on any
    image; returns a new (H, W, 4) premultiplied linear RGBA array."""
    rgba = real_array(rgba, "rgba", "an (H, W, 4) array of numbers").astype(np.float32)
    if rgba.ndim != 3 or rgba.shape[2] != 4:
        raise InvalidArgumentError(f"rgba: expected an array of shape (H, W, 4), got {rgba.shape}")
    if corner not in ("right", "left"):
        raise InvalidArgumentError(f"draw_legend: corner must be 'right' or 'left', got {corner!r}")
    height, width = rgba.shape[:2]
    options.setdefault("height", max(64, min(height - 8, int(0.6 * height))))
    options.setdefault("font_size", max(9, min(24, height // 30)))
    if height < 72 or width < 64:
        raise InvalidArgumentError(f"draw_legend: a {width}x{height} image is too small for a legend")
    key = legend(tf, title=title, **options)
    kh, kw = key.shape[:2]
    kw = min(kw, width)
    y0 = (height - kh) // 2
    x0 = width - kw - 4 if corner == "right" else 4
    out = rgba.copy()
    panel = out[y0:y0 + kh, x0:x0 + kw]
    panel[:] = panel * 0.45 + np.array([0.0, 0.0, 0.0, 0.55], dtype=np.float32)   # a dark panel over the image
    panel[:] = key[:, :kw] + panel * (1.0 - key[:, :kw, 3:4])
    return out
