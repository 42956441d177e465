"""The ``cpdyn`` command line: one sub-command per pipeline step that has a CLI."""

from __future__ import annotations

import argparse
import sys
import time

from cpdyn.config import PRECISIONS
from cpdyn.errors import CpdynError, run_command
from cpdyn.labels import SHAPES


def _positive(kind, minimum=None):
    """An argparse type: a number > 0 (or >= ``minimum``), with a message that says which."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {'whole ' if kind is int else ''}number") from None
        if minimum is not None and not value >= minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {text}")
        if minimum is None and not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


def _synth(args: argparse.Namespace) -> int:
    from cpdyn.synth.generate import command_line, generate

    try:
        cfg = _synth_config(args)
        cfg.garments()
    except ValueError as exc:
        raise CpdynError(f"synth: {exc}") from None
    out = generate(cfg, args.out, workers=args.workers, progress=not args.quiet, command=command_line())
    print(f"wrote {cfg.drops * len(cfg.garments())} drops of {cfg.frames} frames to {out}")
    return 0


def _synth_config(args: argparse.Namespace):
    from cpdyn.synth.garments import read_catalogue
    from cpdyn.synth.generate import SynthConfig
    from cpdyn.synth.simulate import DropConfig

    return SynthConfig(
        seed=args.seed,
        shapes=tuple(args.shapes),
        garments_per_shape=args.garments_per_shape,
        catalogue=tuple(read_catalogue(args.catalogue)) if args.catalogue else None,
        drops=args.drops,
        frames=args.frames,
        fps=args.fps,
        width=args.width,
        height=args.height,
        rgb_format=args.rgb_format,
        png_compression=args.png_compression,
        drop=DropConfig(mesh_spacing_m=args.mesh_spacing),
    )


def _import(args: argparse.Namespace) -> int:
    from cpdyn import config
    from cpdyn.capture_import import import_captures

    options = ("on_error", "min_frames", "catalogue", "release_depth_bits", "light_max_g", "heavy_min_g")
    given = {k: getattr(args, k) for k in (*options, "max_image_pixels") if getattr(args, k) is not None}
    cfg = config.load("import", args.params, {"source": args.source, **given})  # the rest from params.yaml import:
    result = import_captures(cfg, args.out, workers=args.workers, progress=not args.quiet)
    print(result.describe())
    return 0


def _stream(args: argparse.Namespace) -> int:
    started = time.perf_counter()  # the start-up the last line states: imports, models, the capture check
    import torch

    from cpdyn.stream import describe, dumps, load_predictor, play_captures, summary_json

    # the networks on one core, the next frame's decoding and segmentation on the other (play_captures): a
    # frame's networks are bound by per-operation overhead and take as long on one thread as on two
    torch.set_num_threads(1)

    predictor = load_predictor(
        args.model, args.params, args.precision, compile=args.compile, steady_memory=True, fold=args.fold
    )
    current, updates, summaries = None, [], []
    clock = {"first": None, "video": None, "frames": 0}  # when the first belief came, when this video's did

    def finish():
        if updates:
            seconds = time.perf_counter() - clock["video"]
            fps = (len(updates) - 1) / seconds if len(updates) > 1 and seconds > 0 else float("nan")
            summary = {"video_id": current, "summary": summary_json(updates), "fps": round(fps, 1)}
            summaries.append(summary)
            if args.json:
                print(dumps(summary))
            else:
                s = summary["summary"]
                parts = [
                    f"{t} {v['decision']}"
                    + (
                        f" (early stop at frame {v['early_frames']}: {v['early_decision']})"
                        if v["early_stopped"]
                        else " (early stop did not fire)"
                    )
                    for t, v in s.items()
                    if t != "models" and isinstance(v, dict)
                ]
                others = [
                    f"{kind}: " + ", ".join(f"{t} {v['decision']}" for t, v in by_task.items())
                    for kind, by_task in s.get("models", {}).items()
                ]
                print(f"== {current}: {s['frames']} frames at {fps:.0f} fps; decision: " + "; ".join(parts + others))

    for video_id, _, update in play_captures(predictor, args.source, args.video):
        now = time.perf_counter()
        if video_id != current:
            finish()
            current, updates, clock["video"] = video_id, [], now
        clock["first"] = clock["first"] or now
        clock["frames"] += 1
        updates.append(update)
        if args.summary_only:
            continue
        if args.json:
            print(dumps({"video_id": video_id, **update.as_json()}))
        else:
            print(f"{video_id}  {describe(update)}")
    finish()
    if clock["first"] is not None and not args.json:
        seconds = time.perf_counter() - clock["first"]
        print(
            f"streamed {clock['frames']} frames of {len(summaries)} video(s) in {seconds:.1f} s: "
            f"{clock['frames'] / max(seconds, 1e-9):.0f} fps after a start-up of {clock['first'] - started:.1f} s "
            "(models loaded, captures checked, the first frame's belief)"
        )
    return 0


def _verify_data(args: argparse.Namespace) -> int:
    from cpdyn.data_check import report, verify

    check = verify(args.dvc_file, progress="console")
    for line in report(check, args.dvc_file):
        print(line, file=sys.stdout if check.ok else sys.stderr)
    return 0 if check.ok else 2


def _check_params(args: argparse.Namespace) -> int:
    from cpdyn.params_check import check

    check(args.params, args.out)
    print(f"{args.params}: every section and key is valid")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cpdyn", description="Continuous perception of garments: captures, segmentation, study."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_synth(sub.add_parser("synth", help="simulate RGB-D captures of garment drops (cloth in air)"))
    _add_import(sub.add_parser("import", help="validate captures (raw or release layout) and write manifest.csv"))
    _add_stream(
        sub.add_parser("stream", help="play captures frame by frame through the trained model (continuous perception)")
    )
    check = sub.add_parser("check-params", help="check every section and key of params.yaml (dvc repro's first stage)")
    check.add_argument("params", nargs="?", default="params.yaml")
    check.add_argument("--out", help="write a constant marker file here when the params are valid")
    check.set_defaults(func=_check_params)
    verify = sub.add_parser(
        "verify-data", help="hash every file of the data a .dvc file tracks against DVC's record of it"
    )
    verify.add_argument("dvc_file", nargs="?", default="data.dvc")
    verify.set_defaults(func=_verify_data)
    return parser


def _add_synth(s: argparse.ArgumentParser) -> None:
    s.add_argument("--out", required=True, help="output folder (raw capture layout)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--shapes", nargs="+", default=list(SHAPES), choices=SHAPES)
    s.add_argument(
        "--catalogue",
        default=None,
        help="garment catalogue CSV (the columns of the catalogue.csv synth writes; "
        "columns left out take the default garment's values)",
    )
    s.add_argument(
        "--garments-per-shape",
        type=_positive(int),
        default=None,
        help="the first N garments of each shape (default: all)",
    )
    s.add_argument("--drops", type=_positive(int), default=10, help="drops per garment")
    s.add_argument("--frames", type=_positive(int), default=200, help="frames per drop")
    s.add_argument("--fps", type=_positive(float), default=30.0)
    s.add_argument("--width", type=_positive(int, 16), default=640)
    s.add_argument("--height", type=_positive(int, 16), default=480)
    s.add_argument("--rgb-format", choices=("jpg", "png"), default="jpg")
    s.add_argument(
        "--png-compression",
        type=int,
        default=3,
        choices=range(10),
        metavar="0-9",
        help="zlib level of the PNGs (the bundled sample uses 9)",
    )
    s.add_argument("--mesh-spacing", type=_positive(float), default=0.02, help="cloth mesh spacing in metres")
    s.add_argument("--workers", type=_positive(int), default=None, help="parallel processes (default: all cores)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_synth)


def _add_import(i: argparse.ArgumentParser) -> None:
    i.add_argument("source", help="capture folder: cpdyn raw sessions, or the published dataset's release layout")
    i.add_argument("--out", required=True, help="folder for manifest.csv, videos.csv and import_summary.json")
    i.add_argument(
        "--params",
        default=None,
        help="params.yaml whose import: section gives every option not passed here (default: ./params.yaml, "
        "else the cpdyn checkout's)",
    )
    i.add_argument("--on-error", choices=("fail", "skip"), default=None, help="default: import.on_error")
    i.add_argument(
        "--min-frames", type=_positive(int), default=None, help="shortest usable video (default: import.min_frames)"
    )
    i.add_argument(
        "--catalogue",
        default=None,
        help="garment catalogue CSV (garment, grams or weight_class) for release data without CSVs",
    )
    i.add_argument(
        "--release-depth-bits",
        choices=("auto", "8", "16"),
        default=None,
        help="release layout: expected depth bit depth (default: import.release_depth_bits)",
    )
    i.add_argument("--light-max-g", type=_positive(float), default=None, help="lighter is light (import.light_max_g)")
    i.add_argument("--heavy-min-g", type=_positive(float), default=None, help="heavier is heavy (import.heavy_min_g)")
    i.add_argument(
        "--max-image-pixels",
        type=_positive(int),
        default=None,
        help="refuse images whose header declares more pixels, before decoding them (import.max_image_pixels)",
    )
    i.add_argument(
        "--workers",
        type=_positive(int),
        default=None,
        help="parallel processes for the image checks (default: all cores)",
    )
    i.add_argument("--quiet", action="store_true", help="no progress bar")
    i.set_defaults(func=_import)


def _add_stream(st: argparse.ArgumentParser) -> None:
    st.add_argument("source", help="capture folder, raw or release layout")
    st.add_argument(
        "--model", default="build", help="pipeline output folder holding ablation/ and lstm/ (default: build)"
    )
    st.add_argument(
        "--params",
        default=None,
        help="params.yaml giving segment and continuous settings (default: ./params.yaml, else the checkout's)",
    )
    st.add_argument("--video", default=None, help="only this video_id (e.g. pant_1_move1)")
    st.add_argument(
        "--fold",
        type=_positive(int),
        default=None,
        help="the models of this leave-one-garment-out fold (it holds garment k of every shape out; default: the "
        "run's first)",
    )
    st.add_argument(
        "--precision",
        choices=PRECISIONS,
        default=None,
        help="default: continuous.precision of the params",
    )
    st.add_argument(
        "--compile",
        action="store_true",
        help="compile the backbone with TorchInductor (about 1.4x faster per frame; "
        "needs a C++ compiler, a few seconds at start)",
    )
    st.add_argument("--json", action="store_true", help="JSON lines: one per frame, then one summary per video")
    st.add_argument("--summary-only", action="store_true", help="print only the per-video summary lines")
    st.set_defaults(func=_stream)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(f"cpdyn {args.command}", args.func, args)


if __name__ == "__main__":
    sys.exit(main())
