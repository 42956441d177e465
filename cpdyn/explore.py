"""Interactive exploration of captures and predictions (``notebooks/explore.ipynb``).

The widget logic is plain functions (tests call them directly); ``Explorer`` only wires them to
ipywidgets: pick a garment and a drop, scrub or play through the frames (RGB, depth, mask and
the masked depth the model sees), see the model's per-window shape and weight probabilities
and their moving average with a cursor at the current frame, and list the sequences of a
confusion-matrix cell to jump to one.
"""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from cpdyn import stage_files as files
from cpdyn.continuous import moving_average
from cpdyn.dynamics import registry
from cpdyn.errors import CpdynError
from cpdyn.figures import depth_to_colour
from cpdyn.labels import TASK_CLASSES
from cpdyn.segmented import load_segmented


def load_tables(build_dir: str | Path = "build") -> dict[str, pd.DataFrame]:
    """The pipeline tables the explorer reads: manifest, videos, and (when steps 3-5 ran)
    split, per-window probabilities and per-sequence decisions."""
    build_dir = Path(build_dir)
    manifest = build_dir / "import" / files.MANIFEST
    if not manifest.is_file():
        raise CpdynError(
            f"{manifest} is missing: run the pipeline first (dvc repro), or point build_dir at a pipeline's build "
            "folder"
        )
    frames = pd.read_csv(manifest)
    root = build_dir.resolve().parent  # the manifest's paths are relative to the pipeline's folder
    for col in ("rgb_path", "depth_path", "mask_path"):
        if col in frames:
            frames[col] = [p if not isinstance(p, str) or Path(p).is_absolute() else str(root / p) for p in frames[col]]
    tables = {"manifest": frames, "videos": pd.read_csv(build_dir / "import" / files.VIDEOS)}
    ablation = build_dir / "ablation"
    if (ablation / files.FOLDS).is_file():  # each fold's split: a garment is unseen in the fold that holds it out
        splits = [
            pd.read_csv(files.fold_dir(ablation, k) / files.SPLIT).assign(fold=k) for k in files.read_folds(ablation)
        ]
        tables["split"] = pd.concat(splits, ignore_index=True)
    for name, file in (
        ("windows", files.WINDOWS),
        ("sequences", files.SEQUENCES),
        ("dynamics_frames", files.DYNAMICS_FRAMES),
    ):
        path = build_dir / "continuous" / file
        if path.is_file():
            tables[name] = pd.read_csv(path)
    return tables


def drops_of(videos: pd.DataFrame, garment: str) -> list[tuple[str, str]]:
    """(label, video_id) of every drop of ``garment``."""
    rows = videos[videos["garment"] == garment].sort_values("drop")
    return [(f"drop {r.drop}", r.video_id) for r in rows.itertuples()]


def garment_options(videos: pd.DataFrame, split: pd.DataFrame | None = None) -> list[tuple[str, str]]:
    """(label, garment) for the dropdown; test garments are marked as unseen, with the fold that holds them out."""
    test = split[split["split"] == "test"] if split is not None else pd.DataFrame(columns=["garment"])
    folds = test.groupby("garment")["fold"].apply(sorted).to_dict() if "fold" in test else {}
    unseen = set(test["garment"])
    out = []
    for g, rows in videos.groupby("garment", sort=True):
        r = rows.iloc[0]
        mark = ""
        if g in unseen:
            mark = f" · unseen in fold {', '.join(map(str, folds[g]))}" if g in folds else " · unseen"
        out.append((f"{g} ({r.weight_class}, {r.grams:.0f} g){mark}", g))
    return out


def frame_panels(manifest: pd.DataFrame, segment_dir: str | Path, video_id: str, index: int) -> dict[str, np.ndarray]:
    """The four views of frame ``index`` (0-based) of a video, as RGB uint8 images: the camera's
    RGB and depth, the segmentation mask and the masked depth the model sees."""
    rows = manifest[manifest["video_id"] == video_id].sort_values("frame")
    if rows.empty:
        raise CpdynError(f"video {video_id!r} is not in the manifest")
    index = int(np.clip(index, 0, len(rows) - 1))
    row = rows.iloc[index]
    bgr = cv2.imread(row["rgb_path"], cv2.IMREAD_COLOR)
    depth = cv2.imread(row["depth_path"], cv2.IMREAD_UNCHANGED)
    if bgr is None or depth is None:
        raise CpdynError(f"cannot read frame {index + 1} of {video_id} ({row['rgb_path']}, {row['depth_path']})")
    if depth.ndim == 3:
        depth = depth[..., 0]
    seg = load_segmented(files.segmented_video(segment_dir, video_id))
    mask = seg["mask"][index]
    return {
        "RGB": cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
        "depth": depth_to_colour(depth),
        "mask": np.repeat(mask[..., None], 3, axis=2),
        "masked depth (model input)": depth_to_colour(seg["depth"][index]),
    }


def window_traces(windows: pd.DataFrame, video_id: str, task: str) -> pd.DataFrame:
    """Per-window probabilities of ``task`` for one video with their moving average (``ma_<class>``),
    indexed by the window's last frame (1-based)."""
    classes = TASK_CLASSES[task]
    rows = windows[(windows["video_id"] == video_id) & (windows["task"] == task)].sort_values("window")
    if rows.empty:
        return pd.DataFrame()
    probs = rows[[f"p_{c}" for c in classes]].to_numpy()
    ma = moving_average(probs)
    out = rows[["window", "last_frame"] + [f"p_{c}" for c in classes]].reset_index(drop=True)
    for j, c in enumerate(classes):
        out[f"ma_{c}"] = ma[:, j]
    return out


def model_traces(frames: pd.DataFrame, video_id: str, task: str, kind: str) -> pd.DataFrame:
    """A step-4 dynamics model's belief at every frame (``dynamics_frames.csv``: the sequence classifier's
    output at frame t has seen frames 1..t) with its moving average, in ``window_traces``' columns."""
    classes = TASK_CLASSES[task]
    rows = frames[(frames["model"] == kind) & (frames["video_id"] == video_id) & (frames["task"] == task)]
    if rows.empty:
        return pd.DataFrame()
    rows = rows.sort_values("frame_index")
    probs = rows[[f"p_{c}" for c in classes]].to_numpy()
    ma = moving_average(probs)
    out = pd.DataFrame({"window": rows["frame_index"].to_numpy() + 1, "last_frame": rows["frame_index"].to_numpy() + 1})
    for j, c in enumerate(classes):
        out[f"p_{c}"] = probs[:, j]
    for j, c in enumerate(classes):
        out[f"ma_{c}"] = ma[:, j]
    return out


def sequences_in_cell(sequences: pd.DataFrame, task: str, actual: str, predicted: str) -> list[str]:
    """The test sequences whose actual class is ``actual`` and whose MA decision is ``predicted``."""
    s = sequences[(sequences["task"] == task) & (sequences["actual"] == actual) & (sequences["predicted"] == predicted)]
    return sorted(s["video_id"])


def confusion_table(sequences: pd.DataFrame, task: str) -> pd.DataFrame:
    classes = list(TASK_CLASSES[task])
    s = sequences[sequences["task"] == task]
    return pd.crosstab(
        pd.Categorical(s["actual"], classes), pd.Categorical(s["predicted"], classes), dropna=False
    ).rename_axis(index="actual", columns="predicted")


def panels_png(panels: dict[str, np.ndarray], title: str = "") -> bytes:
    fig = Figure(figsize=(3.0 * len(panels), 2.6))  # never registered with pyplot: no stray copy in the notebook
    axes = fig.subplots(1, len(panels))
    for ax, (name, img) in zip(np.atleast_1d(axes), panels.items(), strict=True):
        ax.imshow(img)
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _png(fig)


def traces_png(traces: dict[str, pd.DataFrame], frame: int) -> bytes | None:
    """Per-window probabilities (thin) and moving average (thick) for each task, cursor at ``frame``."""
    traces = {t: d for t, d in traces.items() if not d.empty}
    if not traces:
        return None
    fig = Figure(figsize=(5.2 * len(traces), 2.6))
    axes = fig.subplots(1, len(traces), squeeze=False)
    for ax, (task, d) in zip(axes[0], traces.items(), strict=True):
        for j, c in enumerate(TASK_CLASSES[task]):
            colour = f"C{j}"
            ax.plot(d["last_frame"], d[f"p_{c}"], color=colour, lw=0.8, alpha=0.5)
            ax.plot(d["last_frame"], d[f"ma_{c}"], color=colour, lw=2.2, label=c)
        ax.axvline(frame, color="k", lw=1, ls="--")
        ax.set_ylim(0, 1)
        ax.set_xlabel("frame")
        ax.set_title(f"{task}: window probability (thin), moving average (thick)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return _png(fig)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    return buf.getvalue()


class Explorer:
    """The ipywidgets front end; ``.widget`` is the box to display."""

    def __init__(self, build_dir: str | Path = "build", fps: float | None = None):
        """``fps``: the playback rate; by default the captures' own (``import_summary.json``)."""
        import json

        import ipywidgets as w

        self.build_dir = Path(build_dir)
        self.tables = load_tables(build_dir)
        if fps is None:
            summary = self.build_dir / "import" / files.IMPORT_SUMMARY
            fps = float(json.loads(summary.read_text()).get("fps", 10.0)) if summary.is_file() else 10.0
        videos = self.tables["videos"]
        self.garment = w.Dropdown(options=garment_options(videos, self.tables.get("split")), description="garment")
        self.drop = w.Dropdown(description="drop")
        self.frame = w.IntSlider(min=1, max=1, value=1, description="frame", continuous_update=True)
        self.play = w.Play(min=1, max=1, interval=int(1000 / fps), description="play")
        w.jslink((self.play, "value"), (self.frame, "value"))
        self.images = w.Image(format="png")
        self.traces = w.Image(format="png")
        self.info = w.HTML()
        kinds = list(dict.fromkeys(self.tables["dynamics_frames"]["model"])) if "dynamics_frames" in self.tables else []
        self.model = w.Dropdown(
            options=[(registry.title(k), k) for k in (registry.reference().name, *kinds)],
            description="model",
        )
        self.model.observe(lambda _: self._render(), "value")
        self.task = w.ToggleButtons(
            options=[t for t in TASK_CLASSES if "sequences" in self.tables], description="cell of"
        )
        self.actual = w.Dropdown(description="actual")
        self.predicted = w.Dropdown(description="predicted")
        self.cell = w.Select(description="sequences", rows=4)
        self.jump = w.Button(description="show this sequence", icon="play")
        self.garment.observe(lambda _: self._garment_changed(), "value")
        self.drop.observe(lambda _: self._video_changed(), "value")
        self.frame.observe(lambda _: self._render(), "value")
        for widget in (self.task, self.actual, self.predicted):
            widget.observe(lambda _: self._cell_changed(), "value")
        self.task.observe(lambda _: self._task_changed(), "value")
        self.jump.on_click(lambda _: self.show_sequence(self.cell.value))
        self._task_changed()
        self._garment_changed()
        cell_box = (
            [
                w.HTML("<b>From a confusion-matrix cell</b> (continuous decisions on the unseen garments)"),
                w.HBox([self.task]),
                w.HBox([self.actual, self.predicted]),
                w.HBox([self.cell, self.jump]),
            ]
            if "sequences" in self.tables
            else []
        )
        self.widget = w.VBox(
            [
                w.HBox([self.garment, self.drop]),
                w.HBox([self.play, self.frame, self.model]),
                self.info,
                self.images,
                self.traces,
                *cell_box,
            ]
        )

    @property
    def video_id(self) -> str | None:
        return self.drop.value

    def _garment_changed(self) -> None:
        options = drops_of(self.tables["videos"], self.garment.value)
        self.drop.options = options
        self.drop.value = options[0][1] if options else None  # renders through the drop's observer

    def _video_changed(self) -> None:
        if self.video_id is None:
            return
        n = int((self.tables["manifest"]["video_id"] == self.video_id).sum())
        self.frame.max = self.play.max = max(n, 1)
        self.frame.value = 1
        self._render()

    def trace_tables(self) -> dict[str, pd.DataFrame]:
        """The chosen model's beliefs about this video: the paper's LSTM windows, or a step-4 model's frames."""
        if not registry.get_model(self.model.value).reference:
            return {
                t: model_traces(self.tables["dynamics_frames"], self.video_id, t, self.model.value)
                for t in TASK_CLASSES
            }
        windows = self.tables.get("windows")
        if windows is None:
            return {}
        return {t: window_traces(windows, self.video_id, t) for t in TASK_CLASSES}

    def _render(self) -> None:
        if self.video_id is None:
            return
        panels = frame_panels(self.tables["manifest"], self.build_dir / "segment", self.video_id, self.frame.value - 1)
        self.images.value = panels_png(panels, f"{self.video_id} · frame {self.frame.value}/{self.frame.max}")
        traces = self.trace_tables()
        png = traces_png(traces, self.frame.value)
        self.traces.value = png or b""
        self.traces.layout.display = None if png else "none"
        seq = self.tables.get("sequences")
        text = ""
        if seq is not None:
            rows = seq[seq["video_id"] == self.video_id]
            text = " · ".join(
                f"{r.task}: actual <b>{r.actual}</b>, continuous decision <b>{r.predicted}</b>"
                for r in rows.itertuples()
            )
        self.info.value = (
            text or "<i>not a test sequence: the model's windows are computed for the unseen garments only</i>"
        )

    def _task_changed(self) -> None:
        if self.task.value is None:
            return
        classes = list(TASK_CLASSES[self.task.value])
        self.actual.options, self.predicted.options = classes, classes
        self.actual.value = self.actual.value if self.actual.value in classes else classes[0]
        self.predicted.value = self.predicted.value if self.predicted.value in classes else classes[0]
        self._cell_changed()

    def _cell_changed(self) -> None:
        seq = self.tables.get("sequences")
        if seq is None or self.task.value is None or self.actual.value is None:
            return
        self.cell.options = sequences_in_cell(seq, self.task.value, self.actual.value, self.predicted.value)

    def show_sequence(self, video_id: str | None) -> None:
        """Jump to a sequence: select its garment and drop, back to frame 1."""
        if not video_id:
            return
        garment = self.tables["videos"].set_index("video_id").loc[video_id, "garment"]
        self.garment.value = garment
        self.drop.value = video_id
