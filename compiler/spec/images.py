"""Target images: PNG/JPEG -> ``ViewTarget`` on each view's sample grid.

An image is read as sRGB (embedded ICC profiles are not applied), centre-cropped to the
footprint's aspect ratio and area-resampled by exact box averaging: every output pixel is
the alpha-weighted mean of the source area it covers, fractional source pixels included,
so a pixel half covered by transparent pixels keeps the colour of its opaque half and gets
alpha 0.5 (premultiplied-safe).  Unreadable files are SpecErrors naming ``views[i].image``.

Memory is bounded by what decoding and resampling really cost: the size is read from the
file's header and checked before any pixel is decoded (each side at most MAX_IMAGE_SIDE, the
product at most ``limits.image_pixels``), the file is opened through ``safe_open`` (a FIFO
or device is refused, never waited on), 8-bit images stay 8-bit until box_resample converts
them a block of rows and columns at a time (about 10 bytes per source pixel at the peak, and
the resampling weights are made per block, not as dense (H, h) and (W, w) matrices, which for
a 1 x 40,000,000 image were 5.5 GB).  A decoder that runs out of memory anyway (a raised
limit on a small machine) is a SpecError naming ``limits.image_pixels``.
"""

from __future__ import annotations

import warnings

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from ..errors import SpecError
from ..model.color import hex_to_rgb
from ..model.problem import ViewTarget
from ..model.resample import overlap_matrix
from ..model.safe_open import FileRefused, open_regular
from .records import Spec, ViewSpec

FORMATS = ("PNG", "JPEG")
#: source pixels converted to float at a time (whole rows; bounds memory for large photos)
_CHUNK_PIXELS = 1 << 20
#: the longest side an image may have, pixels (JPEG's own maximum is 65535); bounds a
#: decoder's per-row buffers and the resampling weights whatever limits.image_pixels allows
MAX_IMAGE_SIDE = 65536
#: source pixels x output pixels of the dense resampling weights (ay, ax) above which
#: box_resample works in blocks (64 MB of float64); below it the arithmetic is one product
_DENSE_WEIGHTS = 1 << 23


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
        # Pillow's own bomb check (an error at twice its limit, at open) gives way to ours,
        # which reads the same header, is tighter, and says which limit to raise
        Image.MAX_IMAGE_PIXELS = None
        with warnings.catch_warnings():
            # the size is checked against limits.image_pixels below, before decoding; Pillow's
            # other warnings (corrupt EXIF, truncated metadata) are no message of ours
            warnings.simplefilter("ignore")
            with open_regular(path) as fh, Image.open(fh, formats=FORMATS) as im:
                w, h = im.size
                _check_size(spec, key, view.image_text, w, h, cap)
                im.load()
                im = ImageOps.exif_transpose(im)
                return _to_rgba(im)
    except SpecError:
        raise
    except FileRefused as e:
        raise spec.error(key, f"{view.image_text!r}: {e.message}", "name a PNG or JPEG file") from None
    except MemoryError:
        raise spec.error(key, f"not enough memory to decode {view.image_text!r}, which "
                         f"limits.image_pixels = {cap} allowed",
                         "scale the image down, or keep limits.image_pixels at what this "
                         "machine can decode (about 10 bytes of memory per pixel)") from None
    except UnidentifiedImageError:
        other = _other_format(path)
        if other:
            raise spec.error(key, f"{view.image_text!r} is a {other} image; expected PNG or JPEG",
                             "convert it to PNG") from None
        raise spec.error(key, f"{view.image_text!r} is not a readable PNG or JPEG image",
                         "save it as PNG or JPEG") from None
    except Image.DecompressionBombError as e:
        raise spec.error(key, f"{view.image_text!r} is too large to decode: {e}",
                         f"scale the image down; limits.image_pixels = {cap}") from None
    except (OSError, ValueError, SyntaxError, EOFError) as e:
        raise spec.error(key, f"cannot read image {view.image_text!r}: {e}",
                         "the file may be truncated or damaged; export it again as PNG") from None
    finally:
        Image.MAX_IMAGE_PIXELS = bomb


def _check_size(spec: Spec, key: str, text: str | None, w: int, h: int, cap: int) -> None:
    """Refuse an image whose header promises more than its sides or pixels may have."""
    if max(w, h) > MAX_IMAGE_SIDE:
        raise spec.error(key, f"{text!r} is {w} x {h} pixels: a side longer than "
                         f"{MAX_IMAGE_SIDE} pixels, the most either side may have (a fixed bound; "
                         "limits.image_pixels bounds width x height)",
                         "crop or scale the image down (it is resampled to the view's grid anyway)")
    if w * h > cap:
        raise spec.error(key, f"{text!r} has {w} x {h} = {w * h} pixels, "
                         f"more than limits.image_pixels = {cap}",
                         "scale the image down (it is resampled to the view's "
                         "grid anyway), or raise limits.image_pixels (about 10 "
                         "bytes of memory per pixel)")


def _other_format(path: object) -> str | None:
    """The format Pillow sees in a file that is not PNG or JPEG (only its header is read)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with open_regular(path) as fh, Image.open(fh) as im:  # type: ignore[arg-type]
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
    if H * h + W * w > _DENSE_WEIGHTS:
        return _box_resample_blocks(rgba, shape, (y0, y1, x0, x1))
    ay = overlap_matrix(H, y0, y1, h)
    ax = overlap_matrix(W, x0, x1, w)
    # columns first, a block of rows at a time: memory is (H, W) plus one block, whatever
    # the source's width (an (H, w) accumulator of a 50000-pixel-wide panorama took GBs)
    scale = _scale(rgba)
    used = np.flatnonzero(ax.any(axis=0))
    c0, c1 = (int(used[0]), int(used[-1]) + 1) if used.size else (0, 0)
    out = np.zeros((H, W, 4))
    step = max(1, _CHUNK_PIXELS // max(1, c1 - c0))
    for r in range(0, h, step):
        rows = ay[:, r:r + step]
        if not rows.any():
            continue
        out += _block_sum(rgba[r:r + step, c0:c1], scale, rows, ax[:, c0:c1])
    return _finish(out, ay.sum(axis=1)[:, None] * ax.sum(axis=1)[None, :])


def _scale(rgba: np.ndarray) -> float:
    return {np.dtype(np.uint8): 1.0 / 255.0, np.dtype(np.uint16): 1.0 / 65535.0}.get(rgba.dtype, 1.0)


def _block_sum(block: np.ndarray, scale: float, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(H, W, 4) premultiplied sums of one source block (k, l) under weights rows (H, k) and
    cols (W, l)."""
    block = block.astype(np.float64) * scale
    premult = np.concatenate([block[..., :3] * block[..., 3:], block[..., 3:]], axis=-1)
    return np.einsum("ik,klc->ilc", rows, np.einsum("kjc,lj->klc", premult, cols))


def _finish(out: np.ndarray, area: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    alpha = out[..., 3] / area
    with np.errstate(invalid="ignore", divide="ignore"):
        rgb = np.where(out[..., 3:] > 0, out[..., :3] / out[..., 3:], 0.0)
    return np.clip(rgb, 0.0, 1.0), np.clip(alpha, 0.0, 1.0)


def _overlap_block(n_out: int, lo: float, hi: float, k0: int, k1: int) -> np.ndarray:
    """``overlap_matrix(n_out, lo, hi, n)[:, k0:k1]`` without the other columns."""
    edges = lo + (hi - lo) * np.arange(n_out + 1) / n_out
    a0, a1 = edges[:-1, None], edges[1:, None]
    k = np.arange(k0, k1)[None, :]
    return np.clip(np.minimum(a1, k + 1.0) - np.maximum(a0, k), 0.0, None)


#: source rows and columns of one block of `_box_resample_blocks`
_BLOCK = 512


def _box_resample_blocks(rgba: np.ndarray, shape: tuple[int, int],
                         crop: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """`box_resample` for sources whose dense weights would be large: weights made per block
    of _BLOCK x _BLOCK source pixels, blocks outside the crop skipped; memory is (H, W) plus
    one block and its weights whatever the source's size (same sums, other rounding)."""
    h, w = rgba.shape[:2]
    H, W = shape
    y0, y1, x0, x1 = crop
    scale = _scale(rgba)
    out = np.zeros((H, W, 4))
    area_y, area_x = np.zeros(H), np.zeros(W)
    for c in range(int(x0) // _BLOCK * _BLOCK, min(w, int(np.ceil(x1))), _BLOCK):
        area_x += _overlap_block(W, x0, x1, c, min(w, c + _BLOCK)).sum(axis=1)
    for r in range(int(y0) // _BLOCK * _BLOCK, min(h, int(np.ceil(y1))), _BLOCK):
        rows = _overlap_block(H, y0, y1, r, min(h, r + _BLOCK))
        area_y += rows.sum(axis=1)
        i0, i1 = _span(rows)
        for c in range(int(x0) // _BLOCK * _BLOCK, min(w, int(np.ceil(x1))), _BLOCK):
            cols = _overlap_block(W, x0, x1, c, min(w, c + _BLOCK))
            j0, j1 = _span(cols)
            if i1 > i0 and j1 > j0:  # only the output cells this block covers
                out[i0:i1, j0:j1] += _block_sum(rgba[r:r + _BLOCK, c:c + _BLOCK], scale,
                                                rows[i0:i1], cols[j0:j1])
    return _finish(out, area_y[:, None] * area_x[None, :])


def _span(weights: np.ndarray) -> tuple[int, int]:
    """[first, last + 1) of the output cells (rows of ``weights``) with any weight."""
    hit = np.flatnonzero(weights.any(axis=1))
    return (int(hit[0]), int(hit[-1]) + 1) if hit.size else (0, 0)
