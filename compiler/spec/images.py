"""Target images: PNG/JPEG -> ``ViewTarget`` on each view's sample grid.

An image is read as sRGB (embedded ICC profiles are not applied), centre-cropped to the
footprint's aspect ratio and area-resampled by exact box averaging: every output pixel is
the alpha-weighted mean of the source area it covers, fractional source pixels included,
so a pixel half covered by transparent pixels keeps the colour of its opaque half and gets
alpha 0.5 (premultiplied-safe).  Unreadable files are SpecErrors naming ``views[i].image``.

Memory is bounded by ``limits.image_pixels``: the size is read from the file's header and
checked before any pixel is decoded, and 8-bit images stay 8-bit until box_resample converts
them a block of rows at a time (about 10 bytes per source pixel at the peak).
"""

from __future__ import annotations

import warnings

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from ..errors import SpecError
from ..model.color import hex_to_rgb
from ..model.problem import ViewTarget
from .language import Spec, ViewSpec

FORMATS = ("PNG", "JPEG")
#: source pixels converted to float at a time (whole rows; bounds memory for large photos)
_CHUNK_PIXELS = 1 << 20


def load_targets(spec: Spec) -> tuple[ViewTarget, ...]:
    """One ViewTarget per view of the spec, in order."""
    return tuple(load_target(spec, i, v) for i, v in enumerate(spec.views))


def load_target(spec: Spec, index: int, view: ViewSpec) -> ViewTarget:
    """The ViewTarget of ``spec.views[index]``: rgb (H, W, 3) and alpha (H, W), float64."""
    shape = spec.view_shape(view)
    if view.image is None:
        assert view.color is not None, "a view has an image or a colour"
        rgb = np.broadcast_to(np.array(hex_to_rgb(view.color)), (*shape, 3)).copy()
        alpha = np.ones(shape)
    else:
        key = f"views[{index}].image"
        src = read_rgba(spec, key)
        rgb, alpha = box_resample(src, shape, spec.grid.size_x / spec.grid.size_y)
        if not np.any(alpha > 0):
            raise spec.error(key, f"image {view.image_text!r} is fully transparent",
                             "alpha 0 pixels do not count; give the view an opaque image or a color:")
    return ViewTarget.of(name=view.name, azimuth=view.azimuth, elevation=view.elevation,
                      rgb=rgb, alpha=alpha, weight=view.weight)


def read_rgba(spec: Spec, key: str) -> np.ndarray:
    """The image at ``key`` as (h, w, 4) straight (not premultiplied) RGBA: uint8 (0..255)
    for 8-bit images, uint16 (0..65535) for 16-bit ones, float32 in [0, 1] for float ones."""
    index = int(key.split("[")[1].split("]")[0])
    view = spec.views[index]
    path = view.image
    assert path is not None
    cap = spec.limits.image_pixels
    bomb = Image.MAX_IMAGE_PIXELS
    try:
        # Pillow's own bomb check (an error at twice its limit) gives way to limits.image_pixels
        Image.MAX_IMAGE_PIXELS = max(cap, bomb or 0)
        with warnings.catch_warnings():
            # the size is checked against limits.image_pixels below, before decoding; Pillow's
            # other warnings (corrupt EXIF, truncated metadata) are no message of ours
            warnings.simplefilter("ignore")
            with Image.open(path, formats=FORMATS) as im:
                w, h = im.size
                if w * h > cap:
                    raise spec.error(key, f"{view.image_text!r} has {w} x {h} = {w * h} pixels, "
                                     f"more than limits.image_pixels = {cap}",
                                     "scale the image down (it is resampled to the view's "
                                     "grid anyway), or raise limits.image_pixels (about 10 "
                                     "bytes of memory per pixel)")
                im.load()
                im = ImageOps.exif_transpose(im)
                return _to_rgba(im)
    except SpecError:
        raise
    except UnidentifiedImageError:
        other = _other_format(path)
        if other:
            raise spec.error(key, f"{view.image_text!r} is a {other} image; expected PNG or JPEG",
                             "convert it to PNG") from None
        raise spec.error(key, f"{view.image_text!r} is not a readable PNG or JPEG image",
                         "save it as PNG or JPEG") from None
    except Image.DecompressionBombError as e:
        raise spec.error(key, f"{view.image_text!r} is too large to decode: {e}",
                         "scale the image down") from None
    except (OSError, ValueError, SyntaxError, EOFError, MemoryError) as e:
        raise spec.error(key, f"cannot read image {view.image_text!r}: {e}",
                         "the file may be truncated or damaged; export it again as PNG") from None
    finally:
        Image.MAX_IMAGE_PIXELS = bomb


def _other_format(path: object) -> str | None:
    """The format Pillow sees in a file that is not PNG or JPEG (only its header is read)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with Image.open(path) as im:  # type: ignore[arg-type]
                return str(im.format)
        except Exception:
            return None


def _to_rgba(im: Image.Image) -> np.ndarray:
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        grey = np.clip(np.asarray(im), 0, 65535).astype(np.uint16)
        return np.stack([grey, grey, grey, np.full_like(grey, 65535)], axis=-1)
    if im.mode == "F":
        grey = np.clip(np.asarray(im, dtype=np.float32), 0.0, 1.0)
        return np.stack([grey, grey, grey, np.ones_like(grey)], axis=-1)
    if im.mode != "RGBA":
        im = im.convert("RGBA")
    return np.asarray(im, dtype=np.uint8)


def crop_box(h: int, w: int, aspect: float) -> tuple[float, float, float, float]:
    """Centre crop (y0, y1, x0, x1) in fractional source pixels, (x1-x0)/(y1-y0) = aspect."""
    if w / h > aspect:
        cw = h * aspect
        return 0.0, float(h), (w - cw) / 2.0, (w + cw) / 2.0
    ch = w / aspect
    return (h - ch) / 2.0, (h + ch) / 2.0, 0.0, float(w)


def overlap_matrix(n_out: int, lo: float, hi: float, n_src: int) -> np.ndarray:
    """(n_out, n_src): length of source pixel k inside output cell i; cells tile [lo, hi]."""
    edges = lo + (hi - lo) * np.arange(n_out + 1) / n_out
    a0, a1 = edges[:-1, None], edges[1:, None]
    k = np.arange(n_src)[None, :]
    return np.clip(np.minimum(a1, k + 1.0) - np.maximum(a0, k), 0.0, None)


def box_resample(rgba: np.ndarray, shape: tuple[int, int],
                 aspect: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre-crop to ``aspect`` (width / height) and box-average to ``shape`` = (H, W).

    Parameters
    ----------
    rgba : ndarray of shape (h, w, 4), straight RGBA: float in [0, 1], uint8 (0..255) or
        uint16 (0..65535).
    shape : (H, W) of the sample grid.
    aspect : float, size_x / size_y of the footprint.

    Returns
    -------
    rgb : ndarray of shape (H, W, 3), float64, alpha-weighted mean colour (0 where alpha is 0).
    alpha : ndarray of shape (H, W), float64, mean alpha.
    """
    h, w = rgba.shape[:2]
    H, W = shape
    y0, y1, x0, x1 = crop_box(h, w, aspect)
    ay = overlap_matrix(H, y0, y1, h)
    ax = overlap_matrix(W, x0, x1, w)
    # columns first, a block of rows at a time: memory is (H, W) plus one block, whatever
    # the source's width (an (H, w) accumulator of a 50000-pixel-wide panorama took GBs)
    scale = {np.dtype(np.uint8): 1.0 / 255.0, np.dtype(np.uint16): 1.0 / 65535.0}.get(rgba.dtype, 1.0)
    used = np.flatnonzero(ax.any(axis=0))
    c0, c1 = (int(used[0]), int(used[-1]) + 1) if used.size else (0, 0)
    out = np.zeros((H, W, 4))
    step = max(1, _CHUNK_PIXELS // max(1, c1 - c0))
    for r in range(0, h, step):
        rows = ay[:, r:r + step]
        if not rows.any():
            continue
        block = rgba[r:r + step, c0:c1].astype(np.float64) * scale
        premult = np.concatenate([block[..., :3] * block[..., 3:], block[..., 3:]], axis=-1)
        out += np.einsum("ik,klc->ilc", rows, np.einsum("kjc,lj->klc", premult, ax[:, c0:c1]))
    area = ay.sum(axis=1)[:, None] * ax.sum(axis=1)[None, :]
    alpha = out[..., 3] / area
    with np.errstate(invalid="ignore", divide="ignore"):
        rgb = np.where(out[..., 3:] > 0, out[..., :3] / out[..., 3:], 0.0)
    return np.clip(rgb, 0.0, 1.0), np.clip(alpha, 0.0, 1.0)
