"""Run one evaluation task from a composed config (``eval.py``, or after training)."""

import logging
from contextlib import nullcontext
from pathlib import Path
from typing import Optional

import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate
from lightning.fabric.utilities.apply_func import move_data_to_device
from omegaconf import DictConfig, OmegaConf

from mononerf.config import IMAGE_SIZE_RULE, ConfigError, check_integer, valid_image_size, validate_loader_options
from mononerf.evaluation import io
from mononerf.files import write_atomic
from mononerf.lit.checkpoint_io import load_module
from mononerf.evaluation.base import Evaluation
from mononerf.evaluation.depth import DepthEvaluation
from mononerf.evaluation.nvs import NVSEvaluation
from mononerf.evaluation.pose import PoseEvaluation

log = logging.getLogger(__name__)

PROTOCOLS = {"depth": DepthEvaluation, "pose": PoseEvaluation, "nvs": NVSEvaluation}
CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
RECORDED_DATA_KEYS = ("kind", "root", "test_split", "split_files", "image_size", "resize")  # results.json "dataset"


def resolve_device(name: str) -> torch.device:
    """``auto`` → the first CUDA device if there is one, else the CPU; ``cpu``, ``cuda`` and
    ``cuda:N`` as given, checked against the devices present (``ConfigError`` otherwise)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        device = None
    if device is None or device.type not in ("cpu", "cuda"):
        raise ConfigError(f"device={name}: must be auto, cpu, cuda or cuda:N")
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ConfigError(f"device={name}: no CUDA device is available here; use device=cpu or device=auto")
        if device.index is not None and device.index >= count:
            raise ConfigError(f"device={name}: there are {count} CUDA device(s), cuda:0..cuda:{count - 1}")
    return device


def data_at_working_size(cfg: DictConfig, checkpoint: Optional[dict]) -> DictConfig:
    """``cfg.data`` at the resolution to evaluate at: ``cfg.image_size`` when set, else the working
    resolution the checkpoint was trained at (stored by its data module), else ``data.image_size``.
    A ``data.image_size`` that differs from the checkpoint's is logged, not used; the resize mode is
    ``data.resize``."""
    data = cfg.data.copy()
    trained = (checkpoint or {}).get("datamodule_hyper_parameters") or {}
    if cfg.get("image_size") is not None:
        size = list(cfg.image_size)
        if len(size) != 2 or not valid_image_size(*map(int, size)):
            raise ConfigError(f"image_size must be [H, W] with {IMAGE_SIZE_RULE}, got {size}")
        data.image_size = size
    elif trained.get("image_size") is not None:
        size = [int(v) for v in trained["image_size"]]
        if list(data.image_size) != size:
            log.info(
                "evaluating at the checkpoint's working resolution %dx%d, not data.image_size=%s "
                "(image_size=[H,W] evaluates at another)", *size, list(data.image_size),
            )
        data.image_size = size
    return data


def task_options(task: DictConfig) -> tuple[str, dict]:
    """The protocol name of a ``task`` config and its options (without the data module's ``data``)."""
    options = OmegaConf.to_container(task, resolve=True)
    options.pop("data", None)
    return options.pop("name"), options


def check_task(task: DictConfig) -> None:
    """``ConfigError`` naming the first option of ``task`` its protocol does not take."""
    name, options = task_options(task)
    PROTOCOLS[name].check_options(**options)


def compose_eval(task: str) -> DictConfig:
    """``conf/eval.yaml`` with ``task=<task>``, composed by the running Hydra application (training)
    or, outside one, from the project's ``conf/``."""
    running = GlobalHydra.instance().is_initialized()
    with nullcontext() if running else initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("eval", overrides=[f"task={task}"])


def load_task(name: str) -> DictConfig:
    """The defaults of task ``name`` (``conf/task/<name>.yaml``), checked; ``ConfigError`` for an
    unknown task."""
    if name not in PROTOCOLS:
        raise ConfigError(f"eval_tasks: no task {name!r}; the tasks are {', '.join(PROTOCOLS)}")
    task = compose_eval(name).task
    check_task(task)
    return task


def build_evaluation(cfg: DictConfig, model: Optional[torch.nn.Module], out_dir: Path) -> Evaluation:
    """The protocol of ``cfg.task`` with its options; plots and grids go to ``out_dir``."""
    name, task = task_options(cfg.task)
    placed = {
        "depth": {"dataset_kind": cfg.data.get("kind")},
        "pose": {"plots_dir": str(out_dir / "plots")},
        "nvs": {"grid_path": str(out_dir / "nvs_grid.png")},
    }[name]
    export = cfg.export_dir if cfg.export else None
    return PROTOCOLS[name](model=model, predictions=cfg.predictions, export=export, **task, **placed)


def evaluate(cfg: DictConfig, datamodule=None) -> dict:
    """Evaluate ``cfg.ckpt_path`` (or the saved ``cfg.predictions``) on the test loader of ``cfg.data``.

    Writes ``results.json`` / ``results.md`` to ``cfg.paths.output_dir``; returns ``metrics``,
    ``baseline`` and ``meta`` (task, checkpoint, dataset, sample count, config) as plain dicts.
    ``datamodule`` replaces the one ``cfg.data`` describes (anything with ``setup`` and
    ``test_dataloader``).
    """
    if (cfg.get("ckpt_path") is None) == (cfg.get("predictions") is None):
        raise ConfigError("give exactly one of ckpt_path=<checkpoint> or predictions=<folder>")
    if cfg.predictions is not None and not Path(cfg.predictions).is_dir():
        raise ConfigError(f"predictions: no such folder: {cfg.predictions}")
    check_task(cfg.task)
    if cfg.get("limit_batches") is not None:
        check_integer(cfg.limit_batches, "limit_batches", 1)
    task_data = OmegaConf.to_container(cfg.task.get("data") or {}, resolve=True)
    validate_loader_options({**OmegaConf.to_container(cfg.data, resolve=True), **task_data})  # the task's data arguments win
    device = resolve_device(cfg.device)
    module, checkpoint = load_module(cfg.ckpt_path, device) if cfg.ckpt_path is not None else (None, None)
    model = None if module is None else module.model
    data = data_at_working_size(cfg, checkpoint)
    if datamodule is None:
        datamodule = instantiate(data, **OmegaConf.to_container(cfg.task.data, resolve=True))
    datamodule.setup("test")
    out_dir = Path(cfg.paths.output_dir)
    evaluation = build_evaluation(cfg, model, out_dir)
    evaluation.to(device)
    with torch.no_grad():
        for i, batch in enumerate(datamodule.test_dataloader()):
            if cfg.get("limit_batches") is not None and i >= cfg.limit_batches:
                break
            evaluation.update(move_data_to_device(batch, device))
    metrics, baseline = evaluation.finish()
    meta = {
        "task": cfg.task.name,
        "checkpoint": cfg.ckpt_path,
        "predictions": cfg.predictions,
        "dataset": OmegaConf.to_container(OmegaConf.create({key: data.get(key) for key in RECORDED_DATA_KEYS})),
        "n_samples": evaluation.n_samples,
        **evaluation.meta(),
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    table = io.write_results(out_dir, metrics, baseline, meta)
    log.info("%s evaluation of %d samples (results in %s):\n%s", cfg.task.name, evaluation.n_samples, out_dir, table)
    return io.plain({"metrics": metrics, "baseline": baseline, "meta": meta})


HEADLINES = {
    "depth": [("abs_rel", "abs_rel", "constant depth"), ("a1", "a1", "constant depth")],
    "pose": [
        ("ate_rmse", "ate_rmse", "zero motion"),
        ("ate_rmse", "constant_velocity_ate_rmse", "constant velocity"),
        ("rpe_trans_dir_deg", "constant_velocity_rpe_trans_dir_deg", "constant velocity"),  # step direction, no alignment
        ("rpe_rot_deg", "rpe_rot_deg", "zero motion"),  # rotation error per step, against not rotating at all
    ],
    "nvs": [("psnr", "psnr", "copy source"), ("ssim", "ssim", "copy source"), ("lpips", "lpips", "copy source")],
}


def summary_table(results: dict) -> str:
    """One markdown table of the headline metrics of several tasks, each next to its trivial baseline.

    ``results`` maps a task name to the dict returned by ``evaluate``.
    """
    lines = ["| task | metric | model | baseline | baseline value |", "|---|---|---|---|---|"]
    for task, result in results.items():
        for metric, baseline_key, baseline_name in HEADLINES.get(task, []):
            model_value, base_value = result["metrics"].get(metric), result["baseline"].get(baseline_key)
            lines.append(
                f"| {task} | {metric} | {io.cell(model_value)} | {baseline_name} | {io.cell(base_value)} |"
            )
    return "\n".join(lines)


def evaluate_after_training(cfg: DictConfig, ckpt_path: str) -> dict:
    """Run every task of ``cfg.eval_tasks`` on the training config's data with the task defaults of
    ``conf/task/``; results go to ``<output_dir>/eval/<task>/`` and a combined table to
    ``<output_dir>/eval/summary.md``. Returns ``test/<task>/<metric>``."""
    flat, results = {}, {}
    for name in cfg.eval_tasks:
        eval_cfg = compose_eval(name)
        check_task(eval_cfg.task)
        eval_cfg.data = OmegaConf.to_container(cfg.data, resolve=True)
        eval_cfg.paths.output_dir = str(Path(cfg.paths.output_dir) / "eval" / name)
        eval_cfg.ckpt_path = ckpt_path
        results[name] = evaluate(eval_cfg)
        flat.update({f"test/{name}/{k}": v for k, v in results[name]["metrics"].items() if isinstance(v, (int, float))})
    table = summary_table(results)
    summary = Path(cfg.paths.output_dir) / "eval" / "summary.md"
    write_atomic(summary, f"Held-out test split of {cfg.data.root}, checkpoint {ckpt_path}\n\n{table}\n")
    log.info("results on the test split (%s):\n%s", summary, table)
    return flat
