"""Continuous perception on a live stream: one frame in, an updated belief out.

``StreamingPredictor.push`` takes one frame at a time, either a raw RGB-D pair (segmented on
the fly with step 2's code) or an already-masked depth/RGB frame at the model's input size,
and returns the current window's shape and weight probabilities, the running moving average,
the current decision and whether the early-stop rule has fired.

One backbone pass per new frame: the last ``window`` feature maps are kept in a ring, so a
window is never recomputed. The arithmetic is step 5's (``cpdyn.continuous``): fed a whole
sequence, the per-window probabilities and the final decision equal the continuous-evaluation
stage's for that sequence.
"""
from __future__ import annotations

import collections
import copy
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from cpdyn.continuous import EarlyStopRule
from cpdyn.errors import CpdynError
from cpdyn.frames import TASK_CLASSES, video_input
from cpdyn.models import FeatureLSTM, GarmentNet, fold_linear_head
from cpdyn.segmentation import SegmentParams, crop_boxes, frame_mask, mask_crop_resize


@dataclass
class TaskBelief:
    """The belief about one task after a frame."""

    classes: tuple[str, ...]
    window_probs: np.ndarray | None  # this window's softmax; None until ``window`` frames were seen
    moving_average: np.ndarray | None  # MA_i = mean of the window probabilities so far
    scores: np.ndarray | None  # mean of MA_1..MA_i: the decision's scores
    decision: str | None
    early_stopped: bool  # the early-stop rule has fired (at this frame or before)
    early_decision: str | None  # the decision when it fired
    windows: int


@dataclass
class StreamUpdate:
    frame: int  # 1-based count of frames pushed
    beliefs: dict[str, TaskBelief] = field(default_factory=dict)

    def as_json(self) -> dict:
        out = {"frame": self.frame}
        for t, b in self.beliefs.items():
            out[t] = {"decision": b.decision, "early_stopped": b.early_stopped, "early_decision": b.early_decision, "windows": b.windows,
                      "window_probs": None if b.window_probs is None else dict(zip(b.classes, np.round(b.window_probs, 5).tolist())),
                      "moving_average": None if b.moving_average is None else dict(zip(b.classes, np.round(b.moving_average, 5).tolist()))}
        return out


class _TaskState:
    def __init__(self, classes, margin: float, patience: int):
        self.classes = tuple(classes)
        self.n = 0
        self.prob_sum = np.zeros(len(classes))
        self.ma_sum = np.zeros(len(classes))
        self.rule = EarlyStopRule(margin, patience)
        self.early_decision: str | None = None

    def update(self, probs: np.ndarray) -> TaskBelief:
        """Incremental form of ``moving_average``/``sequence_decision``; the early stop is step 5's rule."""
        self.n += 1
        self.prob_sum += probs
        ma = self.prob_sum / self.n
        self.ma_sum += ma
        scores = self.ma_sum / self.n
        decision = self.classes[int(np.argmax(scores))]
        if self.rule.update(ma) and self.early_decision is None:
            self.early_decision = decision
        return TaskBelief(self.classes, probs, ma, scores, decision, self.early_decision is not None, self.early_decision, self.n)

    def empty(self) -> TaskBelief:
        return TaskBelief(self.classes, None, None, None, None, False, None, 0)


class StreamingPredictor:
    """Frame-by-frame shape and weight belief from trained step-3 extractors and step-4 LSTMs.

    ``extractors``: task -> frozen ``GarmentNet`` (a network with both heads may serve both tasks;
    it then runs once per frame); ``lstms``: task -> ``FeatureLSTM``.
    """

    def __init__(self, extractors: dict[str, GarmentNet], lstms: dict[str, FeatureLSTM], window: int = 3, margin: float = 0.2,
                 patience: int = 3, precision: str = "bf16", segment: SegmentParams | None = None, depth_bits: int = 16):
        self.extractors, self.lstms = extractors, lstms
        self.window, self.margin, self.patience, self.precision = window, margin, patience, precision
        self.segment = segment or SegmentParams()
        self.depth_bits = depth_bits
        self.nets: list[GarmentNet] = list({id(n): n for n in extractors.values()}.values())
        for net in self.nets:
            net.eval()
        for lstm in lstms.values():
            lstm.eval()
        # inference copies: the trunk in channels_last (and with bf16 weights for bf16: AMX without
        # casting fp32 weights at every frame), the paper's Linear-only heads folded into one Linear
        self.trunks = {}
        for net in self.nets:
            trunk = copy.deepcopy(net.features).to(memory_format=torch.channels_last)
            self.trunks[id(net)] = trunk.to(torch.bfloat16) if precision == "bf16" else trunk
        self.heads = {t: fold_linear_head(net.heads[t]) for t, net in extractors.items()}
        self.reset()

    def reset(self) -> None:
        """Start a new sequence (a new grasp)."""
        self.frames = 0
        self.rings = {id(n): collections.deque(maxlen=self.window) for n in self.nets}
        self.states = {t: _TaskState(TASK_CLASSES[t], self.margin, self.patience) for t in self.extractors}

    # -- inputs ---------------------------------------------------------------------------------
    def masked_input(self, depth: np.ndarray | None = None, rgb: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        """Model inputs ``[1, C, S, S]`` per modality from already-masked, cropped and resized frames
        (uint16 mm or 8-bit depth ``[S, S]``, uint8 RGB ``[S, S, 3]``), scaled by ``frames.video_input``."""
        out = {}
        if depth is not None:
            out["depth"] = video_input({"depth": depth[None]}, "depth", self.depth_bits)
        if rgb is not None:
            out["rgb"] = video_input({"rgb": rgb[None]}, "rgb")
        return out

    def raw_input(self, bgr: np.ndarray, depth: np.ndarray, layout: str = "raw", box: tuple[int, int, int] | None = None) -> dict[str, torch.Tensor]:
        """Segment one camera frame with step 2's code (``frame_mask``, ``mask_crop_resize``) and
        scale it for the model. The crop box: ``box`` if given (a fixed workspace box, or the
        recording's box to reproduce ``crop: video``), else this frame's garment box (``crop: frame``)
        or the whole frame (``crop: none``)."""
        mask = frame_mask(bgr, depth, self.segment, layout)
        if box is None:
            box = crop_boxes(mask[None], self.segment if self.segment.crop != "video" else replace(self.segment, crop="frame"))[0]
        d, rgb, _ = mask_crop_resize(bgr, depth, mask, box, self.segment.size)
        return self.masked_input(d, rgb)

    # -- the update -----------------------------------------------------------------------------
    @torch.no_grad()
    def push(self, inputs: dict[str, torch.Tensor]) -> StreamUpdate:
        """Add one frame (``masked_input`` or ``raw_input`` output); one backbone pass per network."""
        self.frames += 1
        dtype = torch.bfloat16 if self.precision == "bf16" else torch.float32
        for net in self.nets:
            x = inputs.get(net.modality)
            if x is None:
                raise CpdynError(f"the {net.backbone} extractor needs a {net.modality} frame; pass it to masked_input/raw_input")
            fmap = self.trunks[id(net)](x.to(dtype).contiguous(memory_format=torch.channels_last)).float()
            self.rings[id(net)].append(fmap[0])
        update = StreamUpdate(self.frames)
        for task, net in self.extractors.items():
            ring = self.rings[id(net)]
            if len(ring) < self.window:
                update.beliefs[task] = self.states[task].empty()
                continue
            pred = self.lstms[task](torch.stack(list(ring))[None])
            logits = self.heads[task](torch.flatten(net.pool(pred), 1))
            probs = torch.softmax(logits.float(), 1)[0].numpy().astype(np.float64)
            update.beliefs[task] = self.states[task].update(probs)
        return update


def load_predictor(model_dir: str | Path = "build", params_path: str | Path = "params.yaml", precision: str | None = None) -> StreamingPredictor:
    """A predictor from a pipeline run: ``{model_dir}/ablation`` (step 3), ``{model_dir}/lstm``
    (step 4), and the window/early-stop/segmentation params of ``params_path``."""
    import yaml

    from cpdyn.dynamics import load_extractors, load_lstm

    model_dir = Path(model_dir)
    params = yaml.safe_load(Path(params_path).read_text()) if Path(params_path).is_file() else {}
    cont = params.get("continuous", {})
    seg = params.get("segment", {})
    extractors = {t: net for t, (net, _) in load_extractors(model_dir / "ablation").items()}
    lstms = {}
    for task in extractors:
        path = model_dir / "lstm" / f"lstm_{task}.pt"
        if not path.is_file():
            raise CpdynError(f"{path} is missing: run the pipeline first (dvc repro lstm)")
        lstms[task] = load_lstm(path)[0]
    fields = SegmentParams.__dataclass_fields__
    segment = SegmentParams(**{k: v for k, v in seg.items() if k in fields})
    return StreamingPredictor(extractors, lstms, window=int(cont.get("window", 3)), margin=float(cont.get("margin", 0.2)),
                              patience=int(cont.get("patience", 3)), precision=precision or str(cont.get("precision", "bf16")),
                              segment=segment)


def describe(update: StreamUpdate) -> str:
    """One human-readable line per frame."""
    parts = [f"frame {update.frame:4d}"]
    for t, b in update.beliefs.items():
        if b.window_probs is None:
            parts.append(f"{t}: (waiting for a full window)")
            continue
        top = b.classes[int(np.argmax(b.window_probs))]
        parts.append(f"{t}: window {top} {b.window_probs.max():.2f} | decision {b.decision}" + (" [early stop: " + b.early_decision + "]" if b.early_stopped else ""))
    return "  ".join(parts)


def summary_json(updates: list[StreamUpdate]) -> dict:
    last = updates[-1] if updates else StreamUpdate(0)
    return {"frames": last.frame, **{t: {"decision": b.decision, "windows": b.windows, "early_stopped": b.early_stopped,
                                         "early_decision": b.early_decision,
                                         "early_frames": next((u.frame for u in updates if u.beliefs[t].early_stopped), None)}
                                     for t, b in last.beliefs.items()}}


def dumps(obj) -> str:
    return json.dumps(obj, sort_keys=True)


def play_captures(predictor: StreamingPredictor, source, video: str | None = None, progress: bool = False):
    """Play a capture folder (either layout) through ``predictor``, one video after another.

    Yields ``(video_id, row, update)`` per frame. The folder is validated by step 1's importer (into
    a temporary folder; the captures are only read). With ``crop: video`` the crop box is the
    whole recording's garment box, as the pipeline computes it; a live robot would fix it from its
    workspace instead.
    """
    import tempfile

    import pandas as pd

    from cpdyn.capture_import import import_captures
    from cpdyn.segmentation import _read

    with tempfile.TemporaryDirectory() as tmp:
        import_captures(source, tmp, progress=progress)
        manifest = pd.read_csv(f"{tmp}/manifest.csv")
    if video is not None:
        if video not in set(manifest.video_id):
            raise CpdynError(f"video {video!r} is not in {source}; it has {', '.join(sorted(manifest.video_id.unique())[:8])} ...")
        manifest = manifest[manifest.video_id == video]
    for video_id, rows in manifest.groupby("video_id", sort=True):
        rows = rows.sort_values("frame")
        layout = rows["layout"].iloc[0]
        predictor.depth_bits = int(rows["depth_bits"].iloc[0])
        box = None
        if predictor.segment.crop == "video":
            masks = np.stack([frame_mask(_read(r.rgb_path, 1), _read(r.depth_path, -1), predictor.segment, layout) for r in rows.itertuples()])
            box = crop_boxes(masks, predictor.segment)[0]
        predictor.reset()
        for r in rows.itertuples():
            bgr, depth = _read(r.rgb_path, 1), _read(r.depth_path, -1)
            yield video_id, r, predictor.push(predictor.raw_input(bgr, depth, layout, box))
