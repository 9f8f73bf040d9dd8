"""``predict.py``: one checkpoint on one video → depth maps, camera trajectory, novel views.

Steps: load the checkpoint and its working resolution; read and subsample the input; choose the
intrinsics; optionally fine-tune on the clip's 3-frame clips; write depth maps and a sheet of
them, the TUM trajectory and its plot, a novel-view video of one frame and, with
``viewer=true``, its multiplane image.
Everything written is listed in ``summary.json`` and printed at the end.
"""

import json
import logging
import math
import shutil
from collections.abc import Callable
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.progress import track as rich_track
from rich.table import Table
from rich.text import Text

from mononerf.config import ConfigError
from mononerf.evaluation.io import write_tum
from mononerf.evaluation.runner import resolve_device
from mononerf.predict import inference, outputs
from mononerf.predict.camera_path import PATHS, camera_path
from mononerf.predict.checkpoint import load_checkpoint
from mononerf.predict.errors import PredictError
from mononerf.predict.finetune import finetune
from mononerf.predict.inputs import read_frames
from mononerf.predict.intrinsics import FOV_RANGE_DEG, choose_intrinsics, working_K
from mononerf.predict.viewer import export_viewer

MIN_POSE_FRAMES = 3
MAX_ENLARGEMENT = 4.0  # inputs enlarged more than this to the working size are flagged
DEPTH_SOURCES = ("rendered", "monocular")
OUTPUTS = (
    "depth", "depth_preview", "depth_sheet.png", "trajectory.txt", "trajectory.png", "novel_views", "viewer", "summary.json"
)

console = Console(soft_wrap=True)
report = logging.getLogger("mononerf.predict.report")  # to predict.log only (conf/predict.yaml)


def track(iterable, description: str, total: int | None):
    """A transient progress bar on a terminal; nothing in logs and pipes."""
    if not console.is_terminal:
        return iterable
    return rich_track(iterable, description=description, total=total, console=console, transient=True)


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


OPTION_RULES = {  # key: (test of the value, what it must be)
    "fps": (lambda v: v is None or (_number(v) and v > 0), "a positive frame rate or null"),
    "input_fps": (lambda v: v is None or (_number(v) and v > 0), "a positive frame rate or null"),
    "max_frames": (lambda v: v is None or (_integer(v) and v >= 1), "a positive integer or null"),
    "frame": (lambda v: v is None or (_integer(v) and v >= 0), "a kept-frame index (an integer >= 0) or null"),
    "fov_deg": (lambda v: _number(v) and FOV_RANGE_DEG[0] <= v <= FOV_RANGE_DEG[1], "in {:g}..{:g} degrees".format(*FOV_RANGE_DEG)),
    "path": (lambda v: v in PATHS, f"one of {', '.join(PATHS)}"),
    "path_frames": (lambda v: _integer(v) and v >= 2, "an integer >= 2"),
    "path_scale": (lambda v: _number(v) and v > 0, "a positive number"),
    "video_fps": (lambda v: _number(v) and v > 0, "a positive frame rate"),
    "depth_source": (lambda v: v in DEPTH_SOURCES, f"one of {', '.join(DEPTH_SOURCES)}"),
    "viewer": (lambda v: isinstance(v, bool), "true or false"),
    "overwrite": (lambda v: isinstance(v, bool), "true or false"),
    "static_threshold": (lambda v: _number(v) and v >= 0, "a number >= 0"),
    "batch_size": (lambda v: _integer(v) and v >= 1, "an integer >= 1"),
    "finetune_steps": (lambda v: _integer(v) and v >= 0, "an integer >= 0"),
    "lr": (lambda v: _number(v) and v > 0, "a positive number"),
    "clip_gap": (lambda v: _integer(v) and v >= 1, "an integer >= 1"),
    "finetune_batch_size": (lambda v: _integer(v) and v >= 1, "an integer >= 1"),
    "seed": (lambda v: _integer(v), "an integer"),
}


def check_options(cfg: DictConfig) -> torch.device:
    """One-line errors for missing or impossible option values, before anything is loaded; returns
    the device."""
    for key in ("input", "ckpt_path"):
        if OmegaConf.is_missing(cfg, key) or cfg[key] in (None, ""):
            usage = "python predict.py input=<video | image folder | image> ckpt_path=<ckpt>"
            raise PredictError(f"{key}: required ({usage})")
    for key, (ok, allowed) in OPTION_RULES.items():
        if not ok(cfg[key]):
            raise PredictError(f"{key}={cfg[key]}: must be {allowed}")
    if not Path(cfg.input).exists():
        raise PredictError(f"input={cfg.input}: no such file or folder")
    try:
        return resolve_device(cfg.device)
    except ConfigError as err:
        raise PredictError(str(err)) from None


def clear_outputs(out: Path, overwrite: bool) -> None:
    """Refuses an ``out`` folder holding an earlier prediction's outputs (``OUTPUTS``), which this
    run would mix with its own, unless ``overwrite`` (then removes them first)."""
    earlier = [out / name for name in OUTPUTS if (out / name).exists()]
    if not earlier:
        return
    if not overwrite:
        raise PredictError(f"out={out}: holds an earlier prediction ({', '.join(p.name for p in earlier)}); "
                           f"choose another out= or pass overwrite=true to replace it")
    for path in earlier:
        shutil.rmtree(path) if path.is_dir() else path.unlink()


def say(message: str) -> None:
    """A message on the console and, without rich markup, in the run's ``predict.log``."""
    console.print(message)
    report.info(Text.from_markup(message).plain)


def check_frames(cfg: DictConfig, count: int, kind: str) -> int:
    """The chosen frame; raises when the clip is too short for what was asked."""
    if kind != "image" and count < MIN_POSE_FRAMES:
        limits = {"fps": cfg.fps} if kind == "video" or cfg.input_fps is not None else {}  # a folder's rate is input_fps
        if cfg.max_frames is not None:
            limits["max_frames"] = cfg.max_frames
        kept = f"({', '.join(f'{key}={value}' for key, value in limits.items())})" if limits else "(every image of the folder)"
        more = f"raise {' or '.join(limits)}" if limits else "add frames"
        raise PredictError(
            f"input={cfg.input}: {count} frame(s) kept {kept}, the camera trajectory needs at least "
            f"{MIN_POSE_FRAMES}; {more}, or pass a single image for depth and novel views only"
        )
    if kind == "image" and (cfg.finetune_steps > 0 or cfg.path == "trajectory"):
        what = "finetune_steps" if cfg.finetune_steps > 0 else "path=trajectory"
        raise PredictError(
            f"input={cfg.input}: {what} needs a video of at least {MIN_POSE_FRAMES} frames, got one image"
        )
    frame = count // 2 if cfg.frame is None else int(cfg.frame)
    if not 0 <= frame < count:
        raise PredictError(f"frame={cfg.frame}: must be in 0..{count - 1} (the kept frames)")
    return frame


def predict(cfg: DictConfig, on_accepted: Callable[[], object] | None = None) -> dict:
    """Run the steps of the module docstring; returns the summary (also ``<out>/summary.json``).
    ``on_accepted`` is called once the options are checked and ``out`` is accepted (predict.py
    records the run's config there)."""
    device = check_options(cfg)
    out = Path(cfg.out)
    clear_outputs(out, cfg.overwrite)
    if on_accepted is not None:
        on_accepted()
    loaded = load_checkpoint(cfg.ckpt_path, device, cfg.size)
    module, model = loaded.module, loaded.module.model
    height, width = loaded.size
    origin = "the checkpoint" if loaded.size_from_checkpoint else "size="
    say(f"model: {cfg.ckpt_path} ({model.num_planes} planes), working resolution {height}x{width} from {origin}")

    frames = read_frames(cfg.input, loaded.size, loaded.resize, cfg.fps, cfg.max_frames, cfg.input_fps, track)
    count, images = len(frames.images), frames.images
    source_h, source_w = frames.source_hw
    say(f"input: {cfg.input} ({frames.kind}, {source_h}x{source_w}), {count} frame(s) kept")
    enlarged = max(height / source_h, width / source_w)
    input_warning = None
    if enlarged > MAX_ENLARGEMENT:
        input_warning = (f"the {source_h}x{source_w} input is enlarged {enlarged:.0f}x to the working {height}x{width}: "
                         "depth and views are those of a blurred image")
        say(f"[bold yellow]small input:[/] {input_warning}")
    frame = check_frames(cfg, count, frames.kind)
    norm, intrinsics_origin = choose_intrinsics(cfg.intrinsics, cfg.camera_file, cfg.fov_deg, frames.source_hw)
    say(f"intrinsics: {intrinsics_origin}")
    K = working_K(norm, frames.source_hw, frames.box, loaded.size)

    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "input": str(cfg.input),
        "checkpoint": str(cfg.ckpt_path),
        "kind": frames.kind,
        "frames": count,
        "working_size": [height, width],
        "intrinsics": intrinsics_origin,
        "K": K.tolist(),
        "frame": frame,
        "frame_name": frames.names[frame],
        "files": {},
    }
    if input_warning is not None:
        summary["input_warning"] = input_warning
    files = summary["files"]

    gap = min(cfg.clip_gap, (count - 1) // 2)
    if count >= MIN_POSE_FRAMES and gap < cfg.clip_gap:
        say(f"clip_gap={cfg.clip_gap} needs {2 * cfg.clip_gap + 1} kept frames, there are {count}: clips use clip_gap={gap}")
    clips = inference.clip_indices(count, gap) if count >= MIN_POSE_FRAMES else []
    if clips:
        adapt(cfg, module, images, K, clips, summary)
    depths = inference.depth_maps(model, images, K, cfg.batch_size, cfg.depth_source, track)
    limits = outputs.disparity_range(depths)  # one colour range for the clip's previews and its sheet
    files["depth"], files["depth_preview"] = [
        [str(p) for p in paths] for paths in outputs.write_depths(out, frames.names, depths, limits)
    ]
    outputs.write_depth_sheet(out / "depth_sheet.png", images, depths, limits)
    files["depth_sheet"] = str(out / "depth_sheet.png")
    c2w = write_trajectory(cfg, model, frames, out, summary) if frames.kind != "image" else None
    mpi, amplitude = write_novel_views(cfg, model, images[frame], K, depths[frame], c2w, frame, out, summary)
    if cfg.viewer:
        files["viewer"] = [str(p) for p in export_viewer(out / "viewer", mpi, K, amplitude)]

    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    files["summary"] = str(out / "summary.json")
    print_summary(summary, out)
    return summary


def adapt(cfg: DictConfig, module, images: torch.Tensor, K: torch.Tensor, clips: list, summary: dict) -> None:
    """The photometric error on the clips, fine-tuning (``finetune_steps`` > 0) and the error after it."""
    model = module.model
    before = inference.photometric_error(model, images, K, clips, cfg.batch_size)
    if cfg.finetune_steps == 0:
        summary["photometric_error"] = before
        say(f"photometric error (mean L1 of rendered targets): {before:.4f}")
        return
    losses = finetune(module, images, K, clips, int(cfg.finetune_steps), float(cfg.lr),
                      int(cfg.finetune_batch_size), int(cfg.seed), track)
    after = inference.photometric_error(model, images, K, clips, cfg.batch_size)
    summary["finetune"] = {
        "steps": len(losses),
        "loss_first": losses[0] if losses else None,
        "loss_last": losses[-1] if losses else None,
        "photometric_error_before": before,
        "photometric_error_after": after,
    }
    say(f"fine-tuning: {len(losses)} steps; photometric error (mean L1 of rendered targets) "
        f"{before:.4f} before, {after:.4f} after")


def write_trajectory(cfg: DictConfig, model, frames, out: Path, summary: dict) -> torch.Tensor:
    """The chained trajectory as TUM file and plot; flags it when the frames barely change."""
    c2w = inference.trajectory(model, frames.images, cfg.batch_size, track)
    write_tum(out / "trajectory.txt", frames.timestamps, c2w)
    outputs.plot_cameras(out / "trajectory.png", c2w, f"{Path(cfg.input).name}: {len(c2w)} frames, model units")
    summary["files"].update(trajectory=str(out / "trajectory.txt"), trajectory_plot=str(out / "trajectory.png"))
    motion = inference.frame_difference(frames.images)
    summary["frame_difference"] = motion
    summary["pose_reliable"] = motion >= cfg.static_threshold
    if not summary["pose_reliable"]:
        summary["pose_warning"] = (
            f"the frames barely change (median frame difference {motion:.4f} < static_threshold "
            f"{cfg.static_threshold}): a still camera gives no parallax, the trajectory is unreliable"
        )
    return c2w


def write_novel_views(cfg: DictConfig, model, image, K, depth, c2w, frame: int, out: Path, summary: dict):
    """Video and contact sheet of the frame's MPI along ``cfg.path``; returns the MPI and the motion amplitude."""
    mpi = inference.mpi_of(model, image)
    focus = depth.median().item()
    amplitude = float(cfg.path_scale) * focus
    T_s2t = camera_path(cfg.path, int(cfg.path_frames), amplitude, focus, c2w, frame)
    views = inference.render_views(model, mpi, K, T_s2t, cfg.batch_size, track)
    (out / "novel_views").mkdir(exist_ok=True)
    video, sheet = out / "novel_views" / f"{cfg.path}.mp4", out / "novel_views" / f"{cfg.path}_sheet.png"
    outputs.write_video(video, views, cfg.video_fps)
    outputs.write_contact_sheet(sheet, views)
    summary["files"].update(novel_view_video=str(video), novel_view_sheet=str(sheet))
    summary["novel_views"] = {"path": cfg.path, "frames": len(views), "amplitude": amplitude, "median_depth": focus}
    return mpi, amplitude


def print_summary(summary: dict, out: Path) -> None:
    """The files written (folders with their file counts) and the warnings."""
    table = Table(title=f"written to {out}", show_lines=False)
    table.add_column("output")
    table.add_column("path")
    for key, value in summary["files"].items():
        if isinstance(value, list):
            folders = sorted({str(Path(v).parent.relative_to(out)) for v in value})
            table.add_row(key, f"{', '.join(folder + '/' for folder in folders)} ({len(value)} files)")
        else:
            table.add_row(key, str(Path(value).relative_to(out)))
    console.print(table)
    report.info("written to %s: %s", out, ", ".join(summary["files"]))
    if "pose_warning" in summary:
        say(f"[bold yellow]pose unreliable:[/] {summary['pose_warning']}")
