"""Continuous perception on a live stream: one frame in, an updated belief out.

``StreamingPredictor.push`` takes one frame at a time, either a raw RGB-D pair (segmented on
the fly with step 2's code) or an already-masked depth/RGB frame at the model's input size,
and returns the current window's shape and weight probabilities, the running moving average,
the current decision and whether the early-stop rule has fired.

One backbone pass per new frame, and one LSTM input projection per new frame and task: the
last ``window`` projections ``W_ih x_t + b`` are kept in a ring, so a window only adds its
recurrent steps (``lstm_kernel.lstm_recurrence``, the same code as training's window kernel). The
pooling and the Linear-only head are one Linear (``frozen_head.FrozenClassifier``). The arithmetic is
step 5's (``cpdyn.continuous``): fed a whole sequence, the per-window probabilities and the final
decision equal the continuous-evaluation stage's for that sequence.
"""

from __future__ import annotations

import collections
import contextlib
import copy
import importlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from cpdyn import config
from cpdyn import stage_files as files
from cpdyn.config import ContinuousConfig, ImportConfig, SegmentConfig
from cpdyn.continuous import EarlyStopRule
from cpdyn.dynamics.frozen_head import frozen_classifier
from cpdyn.dynamics.lstm_kernel import lstm_recurrence
from cpdyn.dynamics.motion import frame_features, load_trained_models
from cpdyn.dynamics.paper_lstm import FeatureLSTM
from cpdyn.errors import CpdynError
from cpdyn.frames import TASK_CLASSES, video_input
from cpdyn.models import GarmentNet
from cpdyn.segmentation.masks import crop_boxes, frame_mask, mask_crop_resize


def retain_freed_memory() -> bool:
    """Keep this process's freed heap memory for reuse instead of returning it to the system.

    glibc hands every block above a size threshold back to the kernel when it is freed, so each
    frame's feature maps land on fresh pages: page faults at every frame and, now and then, stalls
    of 30-40 ms (``benchmarks/bench_stream.py`` measured p99 of 19 ms with them, 8-9 ms without).
    This raises that threshold (``M_MMAP_THRESHOLD``) and the heap-trim threshold
    (``M_TRIM_THRESHOLD``) with ``mallopt``. Process-wide; the price is that the process keeps
    its peak memory. Returns False where the C library has no ``mallopt`` (not glibc)."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # malloc.h
    return bool(mallopt(m_mmap_threshold, 1 << 30)) and bool(mallopt(m_trim_threshold, 2**31 - 1))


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


def _belief_json(b: TaskBelief) -> dict:
    return {
        "decision": b.decision,
        "early_stopped": b.early_stopped,
        "early_decision": b.early_decision,
        "windows": b.windows,
        "window_probs": None if b.window_probs is None else dict(zip(b.classes, np.round(b.window_probs, 5).tolist())),
        "moving_average": None
        if b.moving_average is None
        else dict(zip(b.classes, np.round(b.moving_average, 5).tolist())),
    }


@dataclass
class StreamUpdate:
    frame: int  # 1-based count of frames pushed
    beliefs: dict[str, TaskBelief] = field(default_factory=dict)  # the paper's LSTM, per task
    models: dict[str, dict[str, TaskBelief]] = field(default_factory=dict)  # step 4's other models: kind -> task

    def as_json(self) -> dict:
        out = {"frame": self.frame, **{t: _belief_json(b) for t, b in self.beliefs.items()}}
        if self.models:
            out["models"] = {k: {t: _belief_json(b) for t, b in by_task.items()} for k, by_task in self.models.items()}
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
        return TaskBelief(
            self.classes, probs, ma, scores, decision, self.early_decision is not None, self.early_decision, self.n
        )

    def empty(self) -> TaskBelief:
        return TaskBelief(self.classes, None, None, None, None, False, None, 0)


class _LSTMGroup:
    """The LSTMs of the tasks whose feature maps have one size, run as one stacked LSTM: per
    frame one input projection ``W_ih x_t + b`` for all of them (kept in a ring of the last
    ``window``), per window the recurrence from those projections."""

    def __init__(
        self,
        tasks: list[str],
        lstms: dict[str, FeatureLSTM],
        extractors: dict[str, GarmentNet],
        map_shape,
        dtype,
        window: int,
    ):
        self.tasks, self.map_shape, self.dtype = tasks, map_shape, dtype
        weights = [lstms[t].step_weights(dtype) for t in tasks]
        self.w_ih, self.w_hh, self.bias = (
            torch.stack(w) for w in zip(*weights, strict=True)
        )  # [G, 4H, H], [G, 4H, H], [G, 4H, 1]
        self.classifiers = [frozen_classifier(extractors[t], t, map_shape) for t in tasks]
        self.ring: collections.deque = collections.deque(maxlen=window)

    @classmethod
    def of(cls, predictor: StreamingPredictor, shapes: dict[str, tuple[int, int, int]]) -> list[_LSTMGroup]:
        by_shape: dict[tuple, list[str]] = {}
        for task, shape in shapes.items():
            by_shape.setdefault(shape, []).append(task)
        return [
            cls(tasks, predictor.lstms, predictor.extractors, shape, predictor.dtype, predictor.window)
            for shape, tasks in by_shape.items()
        ]

    def push(self, maps: list[torch.Tensor]) -> list[np.ndarray | None]:
        """Add this frame's feature maps (one per task, ``[C, h, w]``); per task the window's
        softmax once a full window of frames was seen, else None."""
        c, h, w = self.map_shape
        # feature-major, one sequence per channel: channels_last maps are [h, w, C] in memory
        features = torch.stack([m.permute(1, 2, 0).reshape(h * w, c) for m in maps]).to(self.dtype)
        self.ring.append(torch.matmul(self.w_ih, features).float().add_(self.bias))  # [G, 4H, C]
        if len(self.ring) < self.ring.maxlen:
            return [None] * len(self.tasks)
        last, _ = lstm_recurrence(list(self.ring), self.w_hh)  # [G, H, C]
        out = []
        for k, classify in enumerate(self.classifiers):
            pred = torch.relu(last[k]).T.reshape(1, c, h, w)
            out.append(torch.softmax(classify(pred).float(), 1)[0].numpy().astype(np.float64))
        return out


class StreamingPredictor:
    """Frame-by-frame shape and weight belief from trained step-3 extractors and step-4 LSTMs.

    ``extractors``: task -> frozen ``GarmentNet`` (a network with both heads may serve both tasks;
    it then runs once per frame); ``lstms``: task -> ``FeatureLSTM``. Tasks whose feature maps have
    the same size run their LSTMs together, stacked on a leading dimension.

    ``compile``: compile each trunk with TorchInductor, weights frozen into the graph (about 1.4x
    faster per frame on a Sapphire Rapids CPU in bf16, measured in ``benchmarks/bench_stream.py``;
    it needs a C++ compiler and takes a few seconds at the first frame). The eager and compiled
    trunks agree (tested). ``steady_memory`` (off by default; ``cpdyn stream`` turns it on): call
    ``retain_freed_memory``, which changes how the whole host process allocates memory and
    removes the page-fault stalls that otherwise set the p99 latency. ``decision`` (window, margin,
    patience), ``precision`` and ``segment`` have no defaults: params.yaml's ``continuous:`` and ``segment:``
    (``load_predictor`` reads them).
    """

    def __init__(
        self,
        extractors: dict[str, GarmentNet],
        lstms: dict[str, FeatureLSTM],
        *,
        decision: ContinuousConfig,
        precision: str,
        segment: SegmentConfig,
        depth_bits: int = 16,
        compile: bool = False,
        steady_memory: bool = False,
        import_config: ImportConfig | None = None,
        motion_models: dict[str, dict[str, torch.nn.Module]] | None = None,
    ):
        self.extractors, self.lstms = extractors, lstms
        self.import_config = import_config  # how play_captures validates a folder (params.yaml import:)
        self.motion_models = motion_models or {}  # kind -> task -> step 4's sequence or motion model
        for by_task in self.motion_models.values():
            for model in by_task.values():
                model.eval()
        self.window, self.margin, self.patience = decision.window, decision.margin, decision.patience
        if precision not in config.PRECISIONS:
            raise CpdynError(f"precision {precision!r}: {config.REMOVED_VALUES.get(precision, 'use fp32 or bf16')}")
        self.precision = precision
        self.segment = segment  # step 2's thresholds, for raw camera frames (params.yaml segment:)
        self.depth_bits = depth_bits
        self.nets: list[GarmentNet] = list({id(n): n for n in extractors.values()}.values())
        for net in self.nets:
            net.eval()
        for lstm in lstms.values():
            lstm.eval()
        # inference copies: the trunk in channels_last (and with bf16 weights for bf16: AMX without
        # casting fp32 weights at every frame); the LSTM weights in the products' dtype
        self.dtype = torch.bfloat16 if self.precision == "bf16" else torch.float32
        self.compiled = compile
        if compile:
            importlib.import_module("torch._inductor.config")  # push() patches its freezing flag
        if steady_memory:
            retain_freed_memory()
        self.trunks = {}
        for net in self.nets:
            trunk = copy.deepcopy(net.features).to(memory_format=torch.channels_last).to(self.dtype)
            # static shapes: a graph per input size
            # (the dynamic-shape graph fails on channels_last convolutions, torch 2.14)
            self.trunks[id(net)] = torch.compile(trunk, dynamic=False) if compile else trunk
        self.groups: list[_LSTMGroup] | None = None  # made at the first frame: they need the map sizes
        self.reset()

    def reset(self) -> None:
        """Start a new sequence (a new grasp)."""
        self.frames = 0
        for group in self.groups or []:
            group.ring.clear()
        self.states = {t: _TaskState(TASK_CLASSES[t], self.margin, self.patience) for t in self.extractors}
        self.motion_states = {
            k: {t: _TaskState(TASK_CLASSES[t], self.margin, self.patience) for t in by_task}
            for k, by_task in self.motion_models.items()
        }
        self.motion_carry = {k: dict.fromkeys(by_task) for k, by_task in self.motion_models.items()}

    # -- inputs ---------------------------------------------------------------------------------
    def masked_input(self, depth: np.ndarray | None = None, rgb: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        """Model inputs ``[1, C, S, S]`` per modality from already-masked, cropped and resized frames
        (uint16 mm or 8-bit depth ``[S, S]``, uint8 RGB ``[S, S, 3]``), scaled by ``frames.video_input``."""
        out = {}
        depth_nets = [n for n in self.nets if n.modality == "depth"]
        if depth is not None and depth_nets:  # scaled as its network was trained (ablation.depth_input)
            out["depth"] = video_input({"depth": depth[None]}, "depth", self.depth_bits, depth_nets[0].depth_input)
        if rgb is not None:
            out["rgb"] = video_input({"rgb": rgb[None]}, "rgb", self.depth_bits, "paper")  # depth_input: unused by RGB
        return out

    def raw_input(
        self, bgr: np.ndarray, depth: np.ndarray, layout: str = "raw", box: tuple[int, int, int] | None = None
    ) -> dict[str, torch.Tensor]:
        """Segment one camera frame with step 2's code (``frame_mask``, ``mask_crop_resize``) and
        scale it for the model. The crop box: ``box`` if given (a fixed workspace box, or the
        recording's box to reproduce ``crop: video``), else this frame's garment box (``crop: frame``)
        or the whole frame (``crop: none``)."""
        mask = frame_mask(bgr, depth, self.segment, layout)
        if box is None:
            box = crop_boxes(
                mask[None], self.segment if self.segment.crop != "video" else replace(self.segment, crop="frame")
            )[0]
        d, rgb, _ = mask_crop_resize(bgr, depth, mask, box, self.segment.input_px)
        return self.masked_input(d, rgb)

    # -- the update -----------------------------------------------------------------------------
    @torch.inference_mode()
    def push(self, inputs: dict[str, torch.Tensor]) -> StreamUpdate:
        """Add one frame (``masked_input`` or ``raw_input`` output); one backbone pass per network."""
        self.frames += 1
        maps = {}
        with torch._inductor.config.patch(freezing=True) if self.compiled else contextlib.nullcontext():
            for net in self.nets:
                x = inputs.get(net.modality)
                if x is None:
                    raise CpdynError(
                        f"the {net.backbone} extractor needs a {net.modality} frame; pass it to masked_input/raw_input"
                    )
                maps[id(net)] = self.trunks[id(net)](x.to(self.dtype).contiguous(memory_format=torch.channels_last))[0]
        if self.groups is None:
            self.groups = _LSTMGroup.of(self, {t: tuple(maps[id(net)].shape) for t, net in self.extractors.items()})
        update = StreamUpdate(self.frames)
        for group in self.groups:
            probs = group.push([maps[id(self.extractors[t])] for t in group.tasks])
            for task, p in zip(group.tasks, probs, strict=True):
                update.beliefs[task] = self.states[task].empty() if p is None else self.states[task].update(p)
        for kind, by_task in self.motion_models.items():
            update.models[kind] = {}
            for task, model in by_task.items():
                x = frame_features(maps[id(self.extractors[task])][None].float())[None]  # [1, 1, D]
                logits, self.motion_carry[kind][task] = model(x, self.motion_carry[kind][task])
                p = torch.softmax(logits[0, -1].float(), 0).numpy().astype(np.float64)
                update.models[kind][task] = self.motion_states[kind][task].update(p)
        return update


def load_predictor(
    model_dir: str | Path = "build",
    params_path: str | Path | None = None,
    precision: str | None = None,
    compile: bool = False,
    steady_memory: bool = False,
    fold: int | None = None,
) -> StreamingPredictor:
    """A predictor from a pipeline run: the models of one leave-one-garment-out ``fold`` (default: the first
    the run trained) of ``{model_dir}/ablation`` (step 3) and ``{model_dir}/lstm`` (step 4), and the
    window/early-stop/segmentation params of ``params_path``."""
    from cpdyn.dynamics.feature_cache import load_extractors
    from cpdyn.dynamics.train import load_lstm

    model_dir = Path(model_dir)
    cont = config.load("continuous", params_path)
    segment = config.load("segment", params_path)
    imported = config.load("import", params_path)
    folds = files.read_folds(model_dir / "ablation")
    fold = folds[0] if fold is None else fold
    if fold not in folds:
        raise CpdynError(
            f"fold {fold}: the run in {model_dir} trained folds {', '.join(map(str, folds))}; pick one of them "
            "(or train it: ablation.folds in params.yaml)"
        )
    ablation_dir, lstm_dir = files.fold_dir(model_dir / "ablation", fold), files.fold_dir(model_dir / "lstm", fold)
    selected = load_extractors(ablation_dir, tasks=None)  # every task step 3 selected a model for
    extractors = {t: net for t, (net, _) in selected.items()}
    lstms = {}
    for task in extractors:
        path = files.lstm_model(lstm_dir, task)
        if not path.is_file():
            raise CpdynError(f"{path} is missing: run the pipeline first (dvc repro lstm)")
        lstms[task] = load_lstm(path)[0]
    motion: dict[str, dict] = {}  # kind -> task -> model
    for task in extractors:
        for kind, model in load_trained_models(lstm_dir, task).items():
            motion.setdefault(kind, {})[task] = model
    return StreamingPredictor(
        extractors,
        lstms,
        decision=cont,
        precision=precision or cont.precision,
        segment=segment,
        compile=compile,
        steady_memory=steady_memory,
        import_config=imported,
        motion_models=motion,
    )


def describe(update: StreamUpdate) -> str:
    """One human-readable line per frame."""
    parts = [f"frame {update.frame:4d}"]
    for t, b in update.beliefs.items():
        if b.window_probs is None:
            parts.append(f"{t}: (waiting for a full window)")
            continue
        top = b.classes[int(np.argmax(b.window_probs))]
        parts.append(
            f"{t}: window {top} {b.window_probs.max():.2f} | decision {b.decision}"
            + (" [early stop: " + b.early_decision + "]" if b.early_stopped else "")
        )
    return "  ".join(parts)


def summary_json(updates: list[StreamUpdate]) -> dict:
    """A video's decisions after its last frame: the paper's LSTM per task, and step 4's other models under
    ``models`` (kind -> task), each with step 5's early stop."""
    last = updates[-1] if updates else StreamUpdate(0)

    def summary(b: TaskBelief, belief_at) -> dict:
        return {
            "decision": b.decision,
            "windows": b.windows,
            "early_stopped": b.early_stopped,
            "early_decision": b.early_decision,
            "early_frames": next((u.frame for u in updates if belief_at(u).early_stopped), None),
        }

    out = {"frames": last.frame, **{t: summary(b, lambda u, t=t: u.beliefs[t]) for t, b in last.beliefs.items()}}
    if last.models:
        out["models"] = {
            k: {t: summary(b, lambda u, k=k, t=t: u.models[k][t]) for t, b in by_task.items()}
            for k, by_task in last.models.items()
        }
    return out


def dumps(obj) -> str:
    return json.dumps(obj, sort_keys=True)


def play_captures(predictor: StreamingPredictor, source, video: str | None = None, progress: bool = False):
    """Play a capture folder (either layout) through ``predictor``, one video after another.

    Yields ``(video_id, row, update)`` per frame. The folder is validated by step 1's importer with the
    params' ``import:`` section (``predictor.import_config``), into a temporary folder; the captures are
    only read. With ``crop: video`` the crop box is the whole recording's garment box, as the pipeline
    computes it; a live robot would fix it from its workspace instead.
    """
    import dataclasses
    import tempfile

    import pandas as pd

    from cpdyn.capture_import import import_captures
    from cpdyn.segmentation.masks import read_image

    cfg = predictor.import_config
    if cfg is None:
        raise CpdynError("the predictor has no import_config (params.yaml import:): build it with load_predictor")
    with tempfile.TemporaryDirectory() as tmp:  # one video: only its images are read and checked
        videos = None if video is None else {video}
        import_captures(dataclasses.replace(cfg, source=str(source)), tmp, progress=progress, videos=videos)
        manifest = pd.read_csv(Path(tmp) / files.MANIFEST)
    for video_id, rows in manifest.groupby("video_id", sort=True):
        rows = rows.sort_values("frame")
        layout = rows["layout"].iloc[0]
        predictor.depth_bits = int(rows["depth_bits"].iloc[0])
        box = None
        if predictor.segment.crop == "video":
            masks = np.stack(
                [
                    frame_mask(read_image(r.rgb_path, 1), read_image(r.depth_path, -1), predictor.segment, layout)
                    for r in rows.itertuples()
                ]
            )
            box = crop_boxes(masks, predictor.segment)[0]
        predictor.reset()
        yield from _played(predictor, video_id, list(rows.itertuples()), layout, box)


def _played(predictor: StreamingPredictor, video_id: str, rows: list, layout: str, box):
    """``(video_id, row, update)`` of each frame of one video, in order: the next frame is read and segmented in
    a second thread while the networks take this one (OpenCV and torch release the GIL), the same inputs as one
    after another."""
    from concurrent.futures import ThreadPoolExecutor

    from cpdyn.segmentation.masks import read_image

    def prepare(r):
        return predictor.raw_input(read_image(r.rgb_path, 1), read_image(r.depth_path, -1), layout, box)

    with ThreadPoolExecutor(max_workers=1) as reader:
        pending = reader.submit(prepare, rows[0]) if rows else None
        for i, r in enumerate(rows):
            x = pending.result()
            pending = reader.submit(prepare, rows[i + 1]) if i + 1 < len(rows) else None
            yield video_id, r, predictor.push(x)
