"""Step 2, segmentation: remove the green background and the green sleeve, keep the garment.

As in the paper, RGB is converted to HSV and green pixels (floor, wall, the
operator's sleeve) are thresholded away; morphological opening/closing cleans the
mask and only connected components of a useful size are kept. Depth and RGB are
masked, cropped to the garment and resized to the model's input size, and stored
per video as one ``.npz`` of uint16/uint8 arrays (fast to load for training).

Release-layout frames are already masked: their mask is ``depth > 0``, checked for
being non-empty, and the frames pass through the same crop and resize.
"""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd

from cpdyn.config import SegmentConfig
from cpdyn.errors import CpdynError


def green_mask(bgr: np.ndarray, p: SegmentConfig) -> np.ndarray:
    """uint8 0/255: pixels whose HSV colour is the green of the background and the sleeve."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    return cv2.inRange(hsv, (p.hue_min, p.sat_min, p.val_min), (p.hue_max, 255, 255))


_KERNELS: dict[int, np.ndarray] = {}


def _kernel(px: int) -> np.ndarray:
    if px not in _KERNELS:
        _KERNELS[px] = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (px, px))
    return _KERNELS[px]


def drop_small_components(fg: np.ndarray, min_area_px: float) -> np.ndarray:
    """Zero the connected blobs of a uint8 mask whose outline encloses less than ``min_area_px``.

    Uses outer contours rather than connectedComponentsWithStats, at about a twentieth of
    the cost. The measure differs slightly: ``cv2.contourArea`` is the area inside the
    outline, a little less than the pixel count (most for thin blobs), and a speck inside
    a hole of the garment is kept.
    """
    contours, _ = cv2.findContours(fg, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    small = [c for c in contours if cv2.contourArea(c) < min_area_px]
    if small:
        cv2.drawContours(fg, small, -1, 0, thickness=cv2.FILLED)
    return fg


def segment_frame(bgr: np.ndarray, p: SegmentConfig) -> np.ndarray:
    """Garment mask (bool) of one BGR frame: not green, cleaned, small components dropped."""
    fg = cv2.bitwise_not(green_mask(bgr, p))
    if p.open_px > 1:
        fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, _kernel(p.open_px))
    if p.close_px > 1:
        fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, _kernel(p.close_px))
    return drop_small_components(fg, p.min_component_frac * fg.shape[0] * fg.shape[1]) > 0


def mask_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    union = np.logical_or(pred, truth).sum()
    return 1.0 if union == 0 else float(np.logical_and(pred, truth).sum() / union)


def square_box(mask: np.ndarray, pad_frac: float) -> tuple[int, int, int]:
    """(y0, x0, side) of a square around the mask's pixels, padded; may extend past the frame."""
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        h, w = mask.shape
        side = max(h, w)
        return (h - side) // 2, (w - side) // 2, side
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    side = int(np.ceil(max(y1 - y0, x1 - x0) * (1 + 2 * pad_frac)))
    cy, cx = (y0 + y1) / 2, (x0 + x1) / 2
    return int(round(cy - side / 2)), int(round(cx - side / 2)), max(side, 2)


def crop_square(img: np.ndarray, box: tuple[int, int, int]) -> np.ndarray:
    """Cut a square out of ``img``; parts outside the frame are zero."""
    y0, x0, side = box
    out = np.zeros((side, side) + img.shape[2:], img.dtype)
    h, w = img.shape[:2]
    sy0, sx0, sy1, sx1 = max(y0, 0), max(x0, 0), min(y0 + side, h), min(x0 + side, w)
    if sy1 > sy0 and sx1 > sx0:
        out[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = img[sy0:sy1, sx0:sx1]
    return out


def read_image(path: str, flags: int) -> np.ndarray:
    """An imported frame (``cv2.imread`` flags), with an error naming the file if it can no longer be read."""
    img = cv2.imread(path, flags)
    if img is None:
        raise CpdynError(f"{path}: cannot be read any more (it passed the import check); re-run the import stage")
    return img


def frame_mask(bgr: np.ndarray, depth: np.ndarray, p: SegmentConfig, layout: str) -> np.ndarray:
    """The garment mask of one frame: HSV segmentation for raw captures; release frames are
    already masked, so their mask is wherever depth or RGB is non-zero."""
    if layout == "release":
        return (depth.reshape(depth.shape[0], depth.shape[1], -1).max(-1) > 0) | (bgr.max(-1) > 0)
    return segment_frame(bgr, p)


def mask_crop_resize(bgr: np.ndarray, depth: np.ndarray, mask: np.ndarray, box: tuple[int, int, int], size: int):
    """Masked depth (uint16), RGB (uint8) and mask (0/255) of one frame, cropped to ``box`` and resized."""
    if depth.ndim == 3:
        depth = depth[..., 0]
    m8 = mask.astype(np.uint8)
    d = cv2.resize(
        crop_square(np.where(mask, depth, 0).astype(np.uint16), box), (size, size), interpolation=cv2.INTER_NEAREST
    )
    rgb = cv2.resize(
        crop_square(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) * m8[..., None], box),
        (size, size),
        interpolation=cv2.INTER_AREA,
    )
    m = cv2.resize(crop_square(m8 * 255, box), (size, size), interpolation=cv2.INTER_NEAREST)
    return d, rgb, m


def crop_boxes(masks: np.ndarray, p: SegmentConfig) -> list[tuple[int, int, int]]:
    """One square box per frame: ``video`` (the union of the video's masks), ``frame`` or ``none``."""
    if p.crop == "video":
        return [square_box(masks.any(0), p.pad_frac)] * len(masks)
    if p.crop == "frame":
        return [square_box(m, p.pad_frac) for m in masks]
    if p.crop == "none":
        return [square_box(np.ones_like(masks[0]), 0.0)] * len(masks)
    raise CpdynError(f"segment.crop must be video, frame or none, got {p.crop!r} (params.yaml)")


def segment_video(rows: pd.DataFrame, p: SegmentConfig, layout: str) -> dict:
    """Segment, mask, crop and resize one video (rows of the manifest, in frame order)."""
    bgr = [read_image(r, cv2.IMREAD_COLOR) for r in rows["rgb_path"]]
    depth = [read_image(r, cv2.IMREAD_UNCHANGED) for r in rows["depth_path"]]
    masks = np.stack([frame_mask(b, d, p, layout) for b, d in zip(bgr, depth, strict=True)])
    truth = None
    if "mask_path" in rows and rows["mask_path"].fillna("").astype(bool).all():
        truth = np.stack([read_image(m, cv2.IMREAD_GRAYSCALE) > 127 for m in rows["mask_path"]])
    ious = (
        np.array([mask_iou(m, t) for m, t in zip(masks, truth, strict=True)])
        if truth is not None
        else np.full(len(masks), np.nan)
    )
    boxes = crop_boxes(masks, p)
    S = p.input_px
    out_depth = np.empty((len(masks), S, S), np.uint16)
    out_rgb = np.empty((len(masks), S, S, 3), np.uint8)
    out_mask = np.empty((len(masks), S, S), np.uint8)
    for i, (b, d, m, box) in enumerate(zip(bgr, depth, masks, boxes, strict=True)):
        out_depth[i], out_rgb[i], out_mask[i] = mask_crop_resize(b, d, m, box, S)
    return {
        "depth": out_depth,
        "rgb": out_rgb,
        "mask": out_mask,
        "frame": rows["frame"].to_numpy(np.int32),
        "iou": ious.astype(np.float32),
        "garment_pixels": masks.reshape(len(masks), -1).sum(1).astype(np.int64),
        "box": np.array(boxes, np.int32),
    }
