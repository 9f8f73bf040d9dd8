"""Start-up validation of a composed config and construction of the training objects.

Every check raises ``ConfigError`` with one line naming the key, the value and what is allowed,
before any data is read or any network is built.
"""

import dataclasses
import logging
import math
from pathlib import Path

import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf

from mononerf.lit.checkpoint_io import read_checkpoint
from mononerf.lit.module import MonoNeRFModule
from mononerf.losses.objective import LossWeights
from mononerf.models.depth_encoder import MNASNET_WIDTHS
from mononerf.models.pose_encoder import RESNETS
from mononerf.precision import warn_if_bf16_is_emulated

BACKBONE_STRIDE = 32
log = logging.getLogger(__name__)
IMAGE_SIZE_RULE = f"positive multiples of {BACKBONE_STRIDE} (the backbone stride), at least {2 * BACKBONE_STRIDE}"


def valid_image_size(height: int, width: int) -> bool:
    """Whether the networks take H x W images: multiples of the backbone stride, and at least two
    stride-32 cells a side, since the decoder reflection-pads the deepest features by one."""
    return all(side % BACKBONE_STRIDE == 0 and side >= 2 * BACKBONE_STRIDE for side in (height, width))


class ConfigError(ValueError):
    """An impossible or inconsistent configuration value."""


def _require(ok: bool, message: str):
    if not ok:
        raise ConfigError(message)


def check_integer(value, key: str, minimum: int, maximum: int | None = None) -> int:
    """``value`` as an integer in ``minimum..maximum``, else ``ConfigError`` naming ``key``."""
    allowed = f"an integer >= {minimum}" if maximum is None else f"in {minimum}..{maximum}"
    try:
        number = int(value)
        ok = number == float(value) and number >= minimum and (maximum is None or number <= maximum)
    except (TypeError, ValueError):
        ok = False
    _require(ok, f"{key} must be {allowed}, got {value}")
    return number


def check_number(value, key: str, allowed: str, ok) -> float:
    """``value`` as a finite float for which ``ok(value)`` holds, else ``ConfigError`` naming ``key``
    and what is ``allowed``."""
    try:
        number = float(value)
        good = not isinstance(value, bool) and math.isfinite(number) and ok(number)
    except (TypeError, ValueError):
        good = False
    _require(good, f"{key} must be {allowed}, got {value}")
    return number


def validate_model(model: DictConfig):
    """Check the ``model`` group."""
    planes = check_integer(model.num_planes, "model.num_planes", 2)
    check_integer(model.get("max_bad_steps", 20), "model.max_bad_steps", 1)
    lo = check_number(model.min_depth, "model.min_depth", "a number", lambda v: True)
    hi = check_number(model.max_depth, "model.max_depth", "a number", lambda v: True)
    _require(0 < lo < hi, f"model.min_depth/max_depth must satisfy 0 < min_depth < max_depth, got {lo}/{hi}")
    for key, value, allowed in (
        ("depth_encoder.width", model.get("depth_encoder", {}).get("width", 1.0), MNASNET_WIDTHS),
        ("pose_encoder.depth", model.get("pose_encoder", {}).get("depth", 18), RESNETS),
    ):
        _require(value in allowed, f"model.{key} must be one of {', '.join(map(str, sorted(allowed)))}, got {value}")
    check_integer(model.num_scales, "model.num_scales", 1, 4)
    check_integer(model.get("min_valid_planes", 2), "model.min_valid_planes", 1, planes)
    chunk = model.get("mpi_decoder", {}).get("plane_chunk")
    if chunk is not None:
        check_integer(chunk, "model.mpi_decoder.plane_chunk", 1)


def validate_loss(loss: DictConfig):
    """Check the ``loss`` group: weights are numbers >= 0, ``scale_decay`` > 0, switches are
    booleans, the SSIM window is odd (a centred Gaussian), ``consist_grad`` one of its choices."""
    window = loss.get("ssim_window", 7)
    _require(
        isinstance(window, int) and window >= 3 and window % 2 == 1,
        f"loss.ssim_window must be an odd integer >= 3, got {window}",
    )
    fields = dataclasses.fields(LossWeights)
    for field in fields:
        if field.name not in loss or field.name == "ssim_window":
            continue
        value, key = loss[field.name], f"loss.{field.name}"
        if field.type is bool:
            _require(isinstance(value, bool), f"{key} must be true or false, got {value}")
        elif field.name == "scale_decay":
            check_number(value, key, "a positive number", lambda v: v > 0)
        elif field.type is float:
            check_number(value, key, "a number >= 0", lambda v: v >= 0)
    try:
        LossWeights(**{field.name: loss[field.name] for field in fields if field.name in loss})
    except ValueError as error:
        raise ConfigError(str(error)) from None


def validate_optim(optim: DictConfig, max_epochs) -> None:
    """Build the ``optim`` group's optimizer on one dummy parameter, and step its scheduler through
    the run's epochs (``trainer.max_epochs``, 100 when unbounded): a bad learning rate or milestone
    list, or a γ that is no number, stops here instead of at the first step or the first milestone."""
    param = torch.nn.Parameter(torch.zeros(1))
    epochs = int(max_epochs) if max_epochs is not None and int(max_epochs) > 0 else 100
    group = "optim.optimizer"
    try:
        optimizer = instantiate(optim.optimizer)([param])
        if optim.get("scheduler"):
            group = "optim.scheduler"
            scheduler = instantiate(optim.scheduler)(optimizer)
            for _ in range(epochs):
                optimizer.step()
                scheduler.step()
    except (InstantiationException, TypeError, ValueError) as error:
        cause = error.__cause__ or error
        raise ConfigError(f"{group}: {type(cause).__name__}: {cause}") from None


# Integer options of the data modules and their least values, checked where a config sets them.
DATA_COUNTS = (
    ("batch_size", 1), ("eval_batch_size", 1), ("num_workers", 0), ("clip_length", 2), ("interval", 1),
    ("pose_clip_length", 2), ("nvs_gap", 1), ("nvs_stride", 1), ("depth_stride", 1),
)


def validate_loader_options(data: DictConfig | dict):
    """Check the integer options of the ``data`` group (``DATA_COUNTS``)."""
    for key, minimum in DATA_COUNTS:
        if data.get(key) is not None:
            check_integer(data[key], f"data.{key}", minimum)


def validate_data(data: DictConfig):
    """Check the ``data`` group (image size, ratio, root, integer options)."""
    validate_loader_options(data)
    size = data.image_size
    _require(
        isinstance(size, (list, tuple, ListConfig)) and len(size) == 2 and all(isinstance(v, int) for v in size)
        and valid_image_size(*size),
        f"data.image_size must be [H, W] with {IMAGE_SIZE_RULE}, got {size}",
    )
    check_number(data.get("ratio", 1.0), "data.ratio", "in (0, 1]", lambda v: 0.0 < v <= 1.0)
    fractions = [check_number(data[key], f"data.{key}", "in [0, 1)", lambda v: 0.0 <= v < 1.0)
                 for key in ("val_fraction", "test_fraction") if data.get(key) is not None]
    _require(sum(fractions) < 1.0, f"data.val_fraction + data.test_fraction must be below 1, got {sum(fractions)}")
    root = Path(str(data.root))
    _require(root.is_dir(), f"data.root does not exist or is not a folder: {root}")


def validate_precision(cfg: DictConfig):
    """fp16 autocast (``16-mixed``) scales the loss, and a fused optimizer unscales the gradients
    inside its step, after Lightning would clip them: refuse that combination up front (bf16 scales
    nothing: ``MonoNeRFModule.configure_gradient_clipping``)."""
    fp16 = str(cfg.trainer.get("precision", "32")) in ("16-mixed", "16")
    fused = bool((cfg.get("optim") or {}).get("optimizer", {}).get("fused", False))
    clipped = float(cfg.trainer.get("gradient_clip_val") or 0.0) > 0.0
    _require(
        not (fp16 and fused and clipped),
        "trainer.precision=16-mixed with gradient clipping (trainer.gradient_clip_val) needs an optimizer "
        "that leaves unscaling to the gradient scaler: set optim.optimizer.fused=false, or use bf16-mixed",
    )


def validate(cfg: DictConfig):
    """Validate the parts of a train/eval config that would otherwise fail late or silently (and warn
    when bf16 would be emulated on this CPU)."""
    validate_model(cfg.model)
    validate_data(cfg.data)
    if cfg.get("loss") is not None:
        validate_loss(cfg.loss)
    if cfg.get("optim") is not None:
        validate_optim(cfg.optim, (cfg.get("trainer") or {}).get("max_epochs"))
    for name, callback in (cfg.get("callbacks") or {}).items():
        for key, minimum in (("every_n_steps", 1), ("every_n_train_steps", 0)):  # 0: Lightning's "off"
            if callback is not None and callback.get(key) is not None:
                check_integer(callback[key], f"callbacks.{name}.{key}", minimum)
    if cfg.get("eval_tasks") and str(cfg.data.get("_target_", "")).endswith("ShardDataModule"):
        raise ConfigError(
            "eval_tasks needs a dataset folder to evaluate on, and data=shards holds training clips only: "
            "set eval_tasks=[] and evaluate with eval.py data=<re10k|scannet|nyu> data.root=<folder>"
        )
    if cfg.get("trainer") is not None:
        validate_precision(cfg)
        accelerator = str(cfg.trainer.get("accelerator", "auto"))
        _require(
            accelerator not in ("gpu", "cuda") or torch.cuda.is_available(),
            f"trainer.accelerator={accelerator} (trainer=gpu or ddp, and the paper experiments), but torch sees no "
            "CUDA GPU here: add trainer=cpu to train on the CPU",
        )
        on_cpu = accelerator == "cpu" or (accelerator == "auto" and not torch.cuda.is_available())
        warn_if_bf16_is_emulated(cfg.trainer.get("precision", "32"), on_cpu)


def module_kwargs(cfg: DictConfig) -> dict:
    """Arguments of ``MonoNeRFModule`` from a composed training config."""
    net = OmegaConf.to_container(cfg.model, resolve=True)
    calibration = bool(net.pop("calibration"))
    max_bad_steps = int(net.pop("max_bad_steps", 20))
    return dict(
        net=net,
        loss=OmegaConf.to_container(cfg.loss, resolve=True),
        optimizer=OmegaConf.to_container(cfg.optim.optimizer, resolve=True),
        scheduler=OmegaConf.to_container(cfg.optim.scheduler, resolve=True) if cfg.optim.get("scheduler") else None,
        calibration=calibration,
        max_bad_steps=max_bad_steps,
    )


# Model settings a run may resume with other values of: speed and memory knobs (they never change
# the function computed) and settings used only to initialise weights the checkpoint replaces.
RESUMABLE_CHANGES = (
    "mpi_decoder.channels_last", "mpi_decoder.plane_chunk", "mpi_decoder.checkpoint",
    "depth_encoder.pretrained", "pose_encoder.pretrained", "mpi_decoder.sigma_bias",
)


def _flat(tree: dict, prefix: str = "") -> dict:
    """``{"a.b": value}`` of a nested dict."""
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def training_complete(checkpoint: dict, trainer: DictConfig) -> bool:
    """Whether Lightning's fit loop, resuming ``checkpoint``, would stop before a step under the
    ``trainer`` config's ``max_steps`` / ``max_epochs`` (completed epochs; neither set: Lightning's
    1000 epochs)."""
    max_steps, max_epochs = trainer.get("max_steps", -1), trainer.get("max_epochs")
    if max_epochs is None and max_steps in (None, -1):
        max_epochs = 1000
    epochs = checkpoint.get("loops", {}).get("fit_loop", {}).get("epoch_progress", {}).get("current", {}).get("processed", 0)
    steps_done = max_steps not in (None, -1) and checkpoint.get("global_step", 0) >= max_steps
    return steps_done or (max_epochs not in (None, -1) and epochs >= max_epochs)


def check_resumable(cfg: DictConfig, ckpt_path: str, own_run: bool = False) -> None:
    """``ConfigError`` when the checkpoint to resume was trained with another model (any ``model.*``
    setting but ``RESUMABLE_CHANGES``, calibration included), or, given as a file for a new run (not
    ``own_run``'s ``ckpt_path=last``, whose finished job returns its stored metrics or runs its
    evaluation), has already reached the config's ``trainer.max_steps`` / ``max_epochs``, so that
    nothing would train; ``CheckpointError`` when it is no usable checkpoint; a
    warning naming the loss, optimizer and scheduler settings that differ. The loss settings of
    ``cfg`` apply from the resumed step on; the optimizer's and the scheduler's are restored from the
    checkpoint with their states (learning rate, milestones), so changing those takes another run."""
    checkpoint = read_checkpoint(ckpt_path)
    if not own_run and cfg.get("trainer") is not None and training_complete(checkpoint, cfg.trainer):
        raise ConfigError(
            f"ckpt_path={ckpt_path} is trained to step {checkpoint.get('global_step')} already, the end that "
            f"trainer.max_steps={cfg.trainer.get('max_steps')} / max_epochs={cfg.trainer.get('max_epochs')} set: "
            "raise them to train on, or evaluate it with eval.py ckpt_path=..."
        )
    hparams = checkpoint["hyper_parameters"]
    wanted = module_kwargs(cfg)
    trained = _flat({**hparams["net"], "calibration": hparams.get("calibration", True)})
    now = _flat({**wanted["net"], "calibration": wanted["calibration"]})
    differ = [
        f"model.{key}={trained.get(key)} (this config: {value})"
        for key, value in now.items()
        if key not in RESUMABLE_CHANGES and trained.get(key) != value
    ]
    if differ:
        raise ConfigError(
            f"ckpt_path={ckpt_path} was trained with {', '.join(differ)}: resume with the checkpoint's model "
            "settings, or start another run (run_name=...)"
        )
    for group in ("loss", "optimizer", "scheduler"):
        if hparams.get(group) != wanted[group]:
            effect = ("they apply from here" if group == "loss" else
                      "the checkpoint's are restored with its state, so they do not apply (start another run for them)")
            log.warning("resuming %s with other %s settings (%s -> %s): %s", ckpt_path, group, hparams.get(group),
                        wanted[group], effect)


def build_module(cfg: DictConfig) -> MonoNeRFModule:
    """The LightningModule described by ``cfg``."""
    return MonoNeRFModule(**module_kwargs(cfg))
