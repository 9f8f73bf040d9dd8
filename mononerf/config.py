"""Start-up validation of a composed config and construction of the training objects.

Every check raises ``ConfigError`` with one line naming the key, the value and what is allowed,
before any data is read or any network is built.
"""

import logging
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from mononerf.lit.checkpoint_io import read_checkpoint
from mononerf.lit.module import MonoNeRFModule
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


def validate_model(model: DictConfig):
    """Check the ``model`` group."""
    planes = check_integer(model.num_planes, "model.num_planes", 2)
    check_integer(model.get("max_bad_steps", 20), "model.max_bad_steps", 1)
    lo, hi = float(model.min_depth), float(model.max_depth)
    _require(0 < lo < hi, f"model.min_depth/max_depth must satisfy 0 < min_depth < max_depth, got {lo}/{hi}")
    check_integer(model.num_scales, "model.num_scales", 1, 4)
    check_integer(model.get("min_valid_planes", 2), "model.min_valid_planes", 1, planes)
    chunk = model.get("mpi_decoder", {}).get("plane_chunk")
    if chunk is not None:
        check_integer(chunk, "model.mpi_decoder.plane_chunk", 1)


def validate_loss(loss: DictConfig):
    """Check the ``loss`` group: the SSIM window is odd (a centred Gaussian)."""
    window = loss.get("ssim_window", 7)
    _require(
        isinstance(window, int) and window >= 3 and window % 2 == 1,
        f"loss.ssim_window must be an odd integer >= 3, got {window}",
    )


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
    size = list(data.image_size)
    _require(
        len(size) == 2 and valid_image_size(*map(int, size)),
        f"data.image_size must be [H, W] with {IMAGE_SIZE_RULE}, got {size}",
    )
    ratio = float(data.get("ratio", 1.0))
    _require(0.0 < ratio <= 1.0, f"data.ratio must be in (0, 1], got {ratio}")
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


def check_resumable(cfg: DictConfig, ckpt_path: str) -> None:
    """``ConfigError`` when the checkpoint to resume was trained with another model (any ``model.*``
    setting but ``RESUMABLE_CHANGES``, calibration included; ``CheckpointError`` when it is no
    usable checkpoint); a warning naming the loss, optimizer and scheduler settings that differ. The
    loss settings of ``cfg`` apply from the resumed step on; the optimizer's and the scheduler's are
    restored from the checkpoint with their states (learning rate, milestones), so changing those
    takes another run."""
    hparams = read_checkpoint(ckpt_path)["hyper_parameters"]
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
