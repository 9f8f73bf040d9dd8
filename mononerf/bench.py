"""Speed and memory benchmark of training and inference: ``python -m mononerf.bench``.

For every config, ``HxWxDxB`` (image height, width, planes, batch) of the default training config
or the name of an experiment config (``demo``: the CPU demo's size, scales and loss weights), it
measures the training step
(forward, objective, backward, gradient clipping, optimizer step) on random clips, the split of
its time between the sub-networks, the renderer, the losses and the optimizer (torch.profiler;
backward ops are attributed to the stage whose forward op created them), its FLOPs
(``FlopCounterMode``: convolutions and matrix products) against a plain matmul in the same dtype,
peak memory (and, on a CPU, the peak of live tensors: what a GPU would hold), inference latencies (monocular depth, MPI build, novel view from a cached MPI),
with ``--precision bf16`` the deviation of the loss, the gradient and a rendered view from float32, and
the data loader's clips/s on the configured dataset, from its folders and from LitData shards of the
same clips (datamodules/shards.py). The model, loss weights, optimizer and
data loader come from the Hydra configs in ``conf/`` (``--override`` adds Hydra overrides).

Prints one JSON object on stdout and a table on stderr.
"""

import argparse
import contextlib
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from hydra.utils import instantiate
from omegaconf import DictConfig
from torch.profiler import ProfilerActivity, profile, record_function
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_leaves
from torch.utils.flop_counter import FlopCounterMode

from datamodules.cli import count
from datamodules.shards import ShardDataModule, convert
from mononerf import native
from mononerf.config import IMAGE_SIZE_RULE, module_kwargs, valid_image_size
from mononerf.geometry.planes import plane_disparities
from mononerf.rendering.fused import available as fused_renderer_available
from mononerf.rendering.mpi import MPI, render_target
from mononerf.precision import warn_if_bf16_is_emulated
from mononerf.lit.module import MonoNeRFModule

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "conf" / "experiment"
DEFAULT_CONFIGS = "256x256x64x4,demo"
SUBNETS = ("depth_encoder", "pose_encoder", "mpi_decoder")
STAGES = (*SUBNETS, "renderer", "losses", "optimizer", "other")
RANGE = "stage::"
BACKWARD = "autograd::engine::evaluate_function:"


@dataclass(frozen=True)
class BenchConfig:
    """Image size, plane count and batch of one benchmarked configuration, optionally on top of an
    experiment config (``conf/experiment/<name>.yaml``, e.g. the CPU demo's scales and loss weights)."""

    height: int
    width: int
    planes: int
    batch: int
    experiment: str | None = None

    @classmethod
    def parse(cls, text: str) -> "BenchConfig":
        """``HxWxDxB`` (the default training config at that size) or an experiment's name (its size)."""
        if (EXPERIMENTS / f"{text}.yaml").is_file():
            data, model = (compose_config(None, [f"experiment={text}"])[key] for key in ("data", "model"))
            return cls(*data.image_size, model.num_planes, data.batch_size, experiment=text)
        parts = text.lower().split("x")
        if len(parts) != 4 or not all(p.isdigit() for p in parts):
            names = ", ".join(sorted(f.stem for f in EXPERIMENTS.glob("*.yaml")))
            raise argparse.ArgumentTypeError(
                f"config must look like HxWxDxB (e.g. 256x256x64x4) or name an experiment ({names}), got {text!r}"
            )
        height, width, planes, batch = map(int, parts)
        if not valid_image_size(height, width):
            raise argparse.ArgumentTypeError(f"config {text!r}: H and W must be {IMAGE_SIZE_RULE}")
        if planes < 2 or batch < 1:
            raise argparse.ArgumentTypeError(f"config {text!r}: at least 2 planes (D) and a batch (B) of 1")
        return cls(height, width, planes, batch)

    @property
    def size(self) -> str:
        return f"{self.height}x{self.width}x{self.planes}x{self.batch}"

    def __str__(self) -> str:
        return self.experiment or self.size


# -- set-up ----------------------------------------------------------------------------------------
def compose_config(bc: BenchConfig | None, overrides: list[str]) -> DictConfig:
    """The training config of ``python train.py`` (with the config's experiment) at the config's size,
    plus user overrides; a bad override exits with Hydra's message."""
    experiment = [f"experiment={bc.experiment}"] if bc and bc.experiment else []
    size = [] if bc is None else [
        f"model.num_planes={bc.planes}", f"data.image_size=[{bc.height},{bc.width}]", f"data.batch_size={bc.batch}"
    ]
    try:
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            return compose("train", overrides=[f"paths.root_dir={ROOT}", *experiment, *size, *overrides])
    except HydraException as error:
        raise SystemExit(f"python -m mononerf.bench: cannot compose the config with {overrides}: {error}") from None


def build(cfg: DictConfig, device: torch.device) -> tuple[MonoNeRFModule, torch.optim.Optimizer]:
    """The LightningModule of the config and its optimizer."""
    module = MonoNeRFModule(**module_kwargs(cfg)).to(device)
    optim = module.configure_optimizers()
    return module, optim["optimizer"] if isinstance(optim, dict) else optim


def random_clip(bc: BenchConfig, clip_length: int, device: torch.device) -> dict:
    """A training batch of random frames with a 70°-ish pinhole camera, middle frame as source."""
    f = 0.7 * bc.width
    K = torch.tensor([[f, 0, (bc.width - 1) / 2], [0, f, (bc.height - 1) / 2], [0, 0, 1]], device=device)
    return {
        "images": torch.rand(bc.batch, clip_length, 3, bc.height, bc.width, device=device),
        "K": K.expand(bc.batch, clip_length, 3, 3).contiguous(),
        "source_index": clip_length // 2,
    }


def autocast(device: torch.device, precision: str):
    """Mixed-precision context as in Lightning's ``bf16-mixed`` (a no-op for fp32)."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")


def synchronize(device: torch.device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn, repeats: int, warmup: int, device: torch.device) -> list[float]:
    """Wall-clock seconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        synchronize(device)
        start = time.perf_counter()
        fn()
        synchronize(device)
        times.append(time.perf_counter() - start)
    return times


# -- memory ----------------------------------------------------------------------------------------
def reset_peak_memory(device: torch.device):
    """Reset the CUDA peak counter, or the process's peak RSS (Linux ``clear_refs``)."""
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
        return
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")


def peak_memory_mb(device: torch.device) -> float:
    """CUDA max allocated, or the process's peak RSS since the last reset."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20
    with contextlib.suppress(OSError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class LiveTensorMemory(TorchDispatchMode):
    """Bytes held by live tensor storages, and their peak, while the mode is active.

    Every operator's outputs are counted once until their storage is freed, as CUDA's caching
    allocator counts ``max_memory_allocated`` (without its block rounding and library workspaces):
    on a CPU it estimates the GPU memory a step needs. ``hold`` registers tensors alive beforehand.
    """

    def __init__(self):
        super().__init__()
        self.sizes: dict[int, int] = {}
        self.current = self.peak = 0

    def hold(self, tensor: torch.Tensor):
        storage = tensor.untyped_storage()
        key, size = storage.data_ptr(), storage.nbytes()
        if size == 0 or key in self.sizes:
            return
        self.sizes[key] = size
        self.current += size
        self.peak = max(self.peak, self.current)
        weakref.finalize(storage, self._release, key)

    def _release(self, key: int):
        self.current -= self.sizes.pop(key, 0)

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        for value in tree_leaves(out):
            if isinstance(value, torch.Tensor):
                self.hold(value)
        return out


def tensor_peak_mb(step: "TrainStep") -> float:
    """Peak MB of live tensors (weights, optimizer state, batch, activations, gradients) over one step."""
    tracker = LiveTensorMemory()
    optimizer_state = [v for state in step.optimizer.state.values() for v in state.values() if torch.is_tensor(v)]
    batch = [v for v in step.batch.values() if torch.is_tensor(v)]
    with tracker:
        for tensor in [*step.module.parameters(), *step.module.buffers(), *optimizer_state, *batch]:
            tracker.hold(tensor)
        step()
    return tracker.peak / 2**20


# -- training step ---------------------------------------------------------------------------------
class TrainStep:
    """One optimisation step of the LightningModule's model and objective: forward, loss, backward,
    gradient clipping by norm, Adam. What ``trainer.fit`` adds around it is left out: the finite
    loss and gradient checks (one host sync per step on a GPU), the collapse statistics and logging."""

    def __init__(self, module: MonoNeRFModule, optimizer, batch: dict, precision: str, clip_norm: float | None):
        self.module, self.optimizer, self.batch = module, optimizer, batch
        self.precision, self.clip_norm = precision, clip_norm
        self.device = batch["images"].device

    def forward(self) -> torch.Tensor:
        with autocast(self.device, self.precision):
            with record_function(RANGE + "model"):
                out = self.module.model(self.batch)
            with record_function(RANGE + "losses"):
                return self.module.objective(self.batch, out)["total"]

    def __call__(self):
        self.forward().backward()
        with record_function(RANGE + "optimizer"):
            if self.clip_norm:
                torch.nn.utils.clip_grad_norm_(self.module.parameters(), self.clip_norm)
            self.optimizer.step()
            self.optimizer.zero_grad(set_to_none=True)


@contextlib.contextmanager
def subnet_ranges(model: torch.nn.Module):
    """Profiler ranges ``stage::<name>`` around the forward of each sub-network."""
    open_ranges, handles = [], []

    def enter(name):
        def hook(module, args):
            open_ranges.append(record_function(RANGE + name).__enter__())

        return hook

    def leave(module, args, output):
        open_ranges.pop().__exit__(None, None, None)

    for name in SUBNETS:
        sub = getattr(model, name)
        handles += [sub.register_forward_pre_hook(enter(name)), sub.register_forward_hook(leave)]
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()


def _stage_of(event) -> str | None:
    """Innermost ``stage::`` range around a profiler event (``model`` itself means the renderer)."""
    while event is not None:
        if event.name.startswith(RANGE):
            name = event.name[len(RANGE):]
            return "renderer" if name == "model" else name
        event = event.cpu_parent
    return None


def _has_backward_ancestor(event) -> bool:
    event = event.cpu_parent
    while event is not None:
        if event.name.startswith(BACKWARD):
            return True
        event = event.cpu_parent
    return False


def stage_breakdown(step: TrainStep) -> dict:
    """Forward and backward milliseconds per stage of one profiled step.

    Backward nodes are charged to the stage of the forward op with the same sequence number;
    gradient accumulation into parameters and anything else unmatched is ``other``.
    """
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if step.device.type == "cuda" else [])
    with subnet_ranges(step.module.model), profile(activities=activities) as prof:
        step()
        synchronize(step.device)
    events = prof.events()

    def duration(e) -> float:
        return (e.device_time_total if step.device.type == "cuda" else e.cpu_time_total) / 1e3

    fwd = dict.fromkeys(STAGES, 0.0)
    bwd = dict.fromkeys(STAGES, 0.0)
    seq_stage = {}
    for e in events:
        if e.name.startswith(RANGE):
            name = e.name[len(RANGE):]
            fwd["renderer" if name == "model" else name] += duration(e)
            if name in SUBNETS:
                fwd["renderer"] -= duration(e)
        elif e.sequence_nr >= 0 and not e.name.startswith(BACKWARD) and e.sequence_nr not in seq_stage:
            seq_stage[e.sequence_nr] = _stage_of(e)
    for e in events:
        if e.name.startswith(BACKWARD) and not _has_backward_ancestor(e):
            bwd[seq_stage.get(e.sequence_nr) or "other"] += duration(e)
    total = sum(fwd.values()) + sum(bwd.values())
    return {
        s: {"forward_ms": round(fwd[s], 1), "backward_ms": round(bwd[s], 1), "share": round((fwd[s] + bwd[s]) / total, 3)}
        for s in STAGES
        if fwd[s] or bwd[s]
    }


def step_flops(step: TrainStep) -> dict:
    """FLOPs of one forward + backward (``FlopCounterMode``).

    Only the total: the counter's per-module split attributes backward operators to whichever
    module's backward hook is open (here most of the decoder's backward went to the pose
    encoder), so it is not reported.
    """
    counter = FlopCounterMode(display=False)
    with counter:
        step.forward().backward()
    step.optimizer.zero_grad(set_to_none=True)
    return {"total": counter.get_total_flops()}


def matmul_flops_per_s(device: torch.device, dtype: torch.dtype, size: int, repeats: int = 5) -> float:
    """FLOP/s of a square ``size``² matmul on this device and dtype, the best of ``repeats``: the
    reference of ``%matmul`` is what the machine reaches, not a slow moment of it."""
    a = torch.randn(size, size, device=device, dtype=dtype)
    b = torch.randn(size, size, device=device, dtype=dtype)
    seconds = min(timed(lambda: a @ b, repeats, 2, device))
    return 2 * size**3 / seconds


def reference_matmul(args, device: torch.device) -> float:
    """``matmul_flops_per_s`` in the benchmark's dtype, at ``--matmul-size`` (CPU 2048, GPU 8192)."""
    dtype = torch.bfloat16 if args.precision == "bf16" else torch.float32
    return matmul_flops_per_s(device, dtype, args.matmul_size or (8192 if device.type == "cuda" else 2048))


def bench_training(cfg: DictConfig, bc: BenchConfig, args, device: torch.device) -> dict:
    """Step time, throughput, peak memory, stage split and FLOPs of one training config."""
    torch.manual_seed(0)
    module, optimizer = build(cfg, device)
    module.train()
    batch = random_clip(bc, int(cfg.data.clip_length), device)
    step = TrainStep(module, optimizer, batch, args.precision, cfg.trainer.get("gradient_clip_val"))
    matmul = [reference_matmul(args, device)]
    reset_peak_memory(device)  # the steps' peak, not the reference matmul's operands
    timed(step, 0, args.warmup, device)
    times, faults, system_s = [], [], []  # per timed step; the kernel's share: mapping and zero-filling pages
    for _ in range(args.steps):
        before = resource.getrusage(resource.RUSAGE_SELF)
        times += timed(step, 1, 0, device)
        after = resource.getrusage(resource.RUSAGE_SELF)
        faults.append(after.ru_minflt - before.ru_minflt)
        system_s.append(round(after.ru_stime - before.ru_stime, 3))
    peak_mb = peak_memory_mb(device)
    matmul.append(reference_matmul(args, device))
    seconds = statistics.median(times)
    result = {
        "step_s": round(seconds, 4),
        "step_s_all": [round(t, 4) for t in times],
        "images_per_s": round(bc.batch / seconds, 3),
        "peak_memory_mb": round(peak_mb, 1),
    }
    if device.type == "cpu":  # what a GPU would hold: CUDA's max_memory_allocated counts live tensors
        result["tensor_peak_mb"] = round(tensor_peak_mb(step), 1)
        # medians, as the step time; the lists show a heap still growing after the warm-up
        result["page_faults_per_step"] = round(statistics.median(faults))
        result["page_faults_all"] = faults
        result["system_s_per_step"] = statistics.median(system_s)
        result["system_s_all"] = system_s
    if not args.no_profile:
        result["stages"] = stage_breakdown(step)
    if not args.no_flops:
        flops = step_flops(step)
        result["flops"] = flops
        result["achieved_flop_per_s"] = flops["total"] / seconds
        result["matmul_flop_per_s"] = max(matmul)  # just before and after the timed steps
    return result


# -- bf16 deviation --------------------------------------------------------------------------------
def _flat_grads(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).flatten().double() for p in module.parameters()])


def bench_bf16_deviation(cfg: DictConfig, bc: BenchConfig, device: torch.device) -> dict:
    """How far bf16 autocast moves the training loss, its gradient and a novel view from float32:
    same initial weights, same random clip, same pose."""
    torch.manual_seed(0)
    module, _ = build(cfg, device)
    module.train()
    batch = random_clip(bc, int(cfg.data.clip_length), device)
    loss, grads = {}, {}
    for precision in ("fp32", "bf16"):
        module.zero_grad(set_to_none=True)
        torch.manual_seed(1)  # the same jittered plane disparities
        total = TrainStep(module, None, batch, precision, None).forward()
        total.backward()
        loss[precision], grads[precision] = total.item(), _flat_grads(module)
    net = module.model.eval()
    image, K = batch["images"][:, 0], batch["K"][:, 0]
    T = torch.eye(4, device=device)[None].clone()
    T[0, :3, 3] = torch.tensor([0.05, -0.02, 0.1])
    views = {}
    with torch.inference_mode():
        for precision in ("fp32", "bf16"):
            with autocast(device, precision):
                views[precision] = net.render(net.build_mpi(image), K, K, T)
    g32, g16 = grads["fp32"], grads["bf16"]
    return {
        "loss_fp32": round(loss["fp32"], 6),
        "loss_rel_dev": abs(loss["bf16"] - loss["fp32"]) / abs(loss["fp32"]),
        "grad_rel_dev": ((g16 - g32).norm() / g32.norm()).item(),
        "grad_cosine": torch.nn.functional.cosine_similarity(g16, g32, dim=0).item(),
        "view_rgb_max_abs_dev": (views["bf16"]["rgb"] - views["fp32"]["rgb"]).abs().max().item(),
        "view_rgb_mean_abs_dev": (views["bf16"]["rgb"] - views["fp32"]["rgb"]).abs().mean().item(),
        "view_depth_rel_dev": ((views["bf16"]["depth"] - views["fp32"]["depth"]).abs() / views["fp32"]["depth"]).mean().item(),
    }


# -- inference -------------------------------------------------------------------------------------
def bench_inference(cfg: DictConfig, bc: BenchConfig, args, device: torch.device) -> dict:
    """Single-image latencies in evaluation mode: depth, MPI build, its copy for viewing
    (``MPI.for_viewing``), novel view from that cached MPI."""
    torch.manual_seed(0)
    module, _ = build(cfg, device)
    net = module.model.eval()
    clip = random_clip(BenchConfig(bc.height, bc.width, bc.planes, 1), 1, device)
    image, K = clip["images"][:, 0], clip["K"][:, 0]
    T = torch.eye(4, device=device)[None].clone()
    T[0, :3, 3] = torch.tensor([0.05, -0.02, 0.1])
    repeats = max(args.steps, 3)
    with torch.inference_mode(), autocast(device, args.precision):
        depth = timed(lambda: net.predict_depth(image), repeats, 1, device)
        build_mpi = timed(lambda: net.build_mpi(image), repeats, 1, device)
        built = net.build_mpi(image)
        for_viewing = timed(built.for_viewing, repeats, 1, device)  # the pixel-major copy, where it pays
        mpi = built.for_viewing()  # the one kept for the views
        render = timed(lambda: net.render(mpi, K, K, T), 3 * repeats, 2, device)
    view_s = statistics.median(render)
    return {
        "depth_ms": round(1e3 * statistics.median(depth), 2),
        "mpi_build_ms": round(1e3 * statistics.median(build_mpi), 2),
        "mpi_for_viewing_ms": round(1e3 * statistics.median(for_viewing), 2),
        "render_ms": round(1e3 * view_s, 2),
        "views_per_s": round(1.0 / view_s, 2),
    }


# -- renderer --------------------------------------------------------------------------------------
def copy_of(device: torch.device, megabytes: int = 256):
    """A large tensor copy (each byte read once and written once) and the bytes it moves."""
    source = torch.rand(megabytes * 2**18, device=device)
    target = torch.empty_like(source)
    return (lambda: target.copy_(source)), 2 * source.numel() * source.element_size()


def bench_renderer(bc: BenchConfig, args, device: torch.device) -> dict:
    """Warp + composite forward and backward (``render_target``) of a random MPI against the
    memory-bandwidth bound: reading the planes (RGB + σ, fp32) and writing the warped planes
    forward, reading their gradient and writing the planes' gradient backward (4 passes over
    ``B·D·4·H·W`` floats) at the copy bandwidth. The copy is timed in turns with the default path's
    steps, so that the ratio compares the two in the same phases of the machine. Times the default
    path (the fused kernel on the CPU) and the PyTorch path (``grid_sample`` +
    ``composite_separable``), and the default path's forward alone (no autograd). Each backward
    writes fresh plane gradients (``torch.autograd.grad``), as in training, where the planes are
    not leaves that accumulate. The pose is fixed, as in default training
    (``model.render_pose_grad=false``: the fused kernel then computes the planes' gradients only);
    ``fwd_bwd_ms_pose_grad`` times the default path with the pose's gradient too."""
    torch.manual_seed(0)
    B, D, H, W = bc.batch, bc.planes, bc.height, bc.width
    rgb = torch.rand(B, D, 3, H, W, device=device, requires_grad=True)
    sigma = torch.rand(B, D, 1, H, W, device=device, requires_grad=True)
    disparity = plane_disparities(B, D, 0.2, 20.0, False, device)
    K = torch.tensor([[0.8 * W, 0, W / 2], [0, 0.8 * H, H / 2], [0, 0, 1]], device=device).expand(B, 3, 3)
    T = torch.eye(4, device=device).repeat(B, 1, 1)
    T[:, :3, 3] = torch.tensor([0.05, -0.02, 0.1], device=device)

    T_trained = T.clone().requires_grad_()

    def render(fused: bool, pose: torch.Tensor = T) -> dict:
        return render_target(MPI(rgb=rgb, sigma=sigma, disparity=disparity), K, K, pose, fused=fused)

    def step(fused: bool, pose: torch.Tensor = T):
        out = render(fused, pose)
        torch.autograd.grad(out["rgb"].sum() + out["depth"].sum(), (rgb, sigma, *([pose] if pose.requires_grad else [])))

    def forward():
        with torch.no_grad():
            render(True)

    repeats = max(args.steps, 3)
    copy, copy_bytes = copy_of(device)
    step(True)  # warm-up
    step_times, copy_times = [], []
    for _ in range(repeats):  # in turns; each copy after an untimed one, so that none starts on the step's dirty caches
        step_times += timed(lambda: step(True), 1, 0, device)
        copy_times += timed(copy, 1, 1, device)
    seconds, bandwidth = statistics.median(step_times), copy_bytes / statistics.median(copy_times)
    pytorch_seconds = statistics.median(timed(lambda: step(False), repeats, 1, device))
    pose_grad_seconds = statistics.median(timed(lambda: step(True, T_trained), repeats, 1, device))
    forward_seconds = statistics.median(timed(forward, repeats, 1, device))
    plane_bytes = (rgb.numel() + sigma.numel()) * rgb.element_size()
    bound = 4 * plane_bytes / bandwidth
    return {
        "fused_kernel": device.type == "cpu" and fused_renderer_available(),
        "fwd_bwd_ms": round(1e3 * seconds, 2),
        "fwd_ms": round(1e3 * forward_seconds, 2),
        "fwd_bwd_ms_pose_grad": round(1e3 * pose_grad_seconds, 2),
        "fwd_bwd_ms_pytorch_path": round(1e3 * pytorch_seconds, 2),
        "copy_gb_per_s": round(bandwidth / 1e9, 2),
        "bandwidth_bound_ms": round(1e3 * bound, 2),
        "ratio_to_bound": round(seconds / bound, 2),
    }


# -- data ------------------------------------------------------------------------------------------
def clips_per_s(datamodule, batches: int) -> dict:
    """Training clips/s of ``datamodule``'s train loader over ``batches`` batches (the first, which
    starts the workers, is not timed)."""
    iterator = iter(datamodule.train_dataloader())
    next(iterator)
    clips, start = 0, time.perf_counter()
    for _ in range(batches):
        try:
            clips += next(iterator)["images"].shape[0]
        except StopIteration:
            break
    seconds = time.perf_counter() - start
    return {"clips": clips, "clips_per_s": round(clips / seconds, 2)}


def bench_data(cfg: DictConfig, batches: int, shards: Path | None = None) -> dict:
    """Clips/s of the configured folder data and of the same clips as LitData shards (``shards``,
    or converted into a temporary folder first, conversion time reported), same workers and batch."""
    folders = instantiate(cfg.data, _convert_="all")
    folders.setup("fit")
    result = {"root": str(cfg.data.root), "num_workers": int(cfg.data.num_workers), "folders": clips_per_s(folders, batches)}
    with tempfile.TemporaryDirectory() as tmp:
        if shards is None:
            shards, start = Path(tmp) / "shards", time.perf_counter()
            convert(folders, shards, num_workers=max(int(cfg.data.num_workers), 1))
            result["conversion_s"] = round(time.perf_counter() - start, 2)
        d = cfg.data
        sharded = ShardDataModule(str(shards), image_size=d.image_size, resize=d.resize, mirror=d.mirror,
                                  colour_jitter=d.colour_jitter, batch_size=d.batch_size,
                                  num_workers=int(d.num_workers), seed=d.seed)
        result["shards"] = {"root": str(shards), **clips_per_s(sharded, batches)}
    return result


# -- report ----------------------------------------------------------------------------------------
def machine(device: torch.device) -> dict:
    """Hardware, software and load of this run. A virtual machine may name its CPU only by vendor
    ("AMD EPYC"), so its family / model numbers and the instruction set ATen's kernels were picked
    for (``cpu_capability``: AVX512, AVX2, ...) tell CPU generations apart."""
    info = native.cpuinfo()
    cpu = info.get("model name") or platform.processor()
    return {
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else cpu,
        "cpu": cpu,
        "cpu_family_model": f"{info['cpu family']}/{info['model']}" if "cpu family" in info and "model" in info else None,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "torch_threads": torch.get_num_threads(),
        "loadavg": [round(v, 2) for v in os.getloadavg()],
    }


def _cpu_label(m: dict) -> str:
    """'CPU AVX2 kernels, family/model 25/1' from ``machine()``'s fields (the family where known)."""
    family_model = f", family/model {m['cpu_family_model']}" if m.get("cpu_family_model") else ""
    return f"CPU {m['cpu_capability']} kernels{family_model}"


def table(report: dict) -> str:
    """Human-readable summary of ``report``."""
    labels = {  # a config's name, with its size where the name is an experiment's: demo 64x64x8x4
        name: name if name.startswith(r.get("size", name)) else f"{name} {r['size']}" for name, r in report["configs"].items()
    }
    col = max([16, *(len(label) + 2 for label in labels.values())])
    lines = [
        f"{report['machine']['device']} ({_cpu_label(report['machine'])}), {report['precision']}, "
        f"{report['machine']['torch_threads']} threads, "
        f"load {report['machine']['loadavg']} -> {report['loadavg_end']}; %matmul against the best matmul "
        f"of the run's start ({report['matmul_flop_per_s'] / 1e9:.0f} GFLOP/s) and the config's own",
        f"{'config':<{col}}{'s/step':>9}{'img/s':>8}{'peak MB':>10}{'tensor MB':>10}{'GFLOP':>9}{'%matmul':>9}"
        f"{'depth ms':>10}{'MPI ms':>9}{'views/s':>9}{'clips/s':>9}{'shards':>8}",
    ]
    for name, r in report["configs"].items():
        t, i, d = r.get("train", {}), r.get("inference", {}), r.get("data", {})
        flops = t.get("flops", {}).get("total")
        ratio = t.get("flop_ratio_to_matmul")
        cells = [
            t.get("step_s"), t.get("images_per_s"), t.get("peak_memory_mb"), t.get("tensor_peak_mb"),
            flops / 1e9 if flops else None, 100 * ratio if ratio else None,
            i.get("depth_ms"), i.get("mpi_build_ms"), i.get("views_per_s"),
            d.get("folders", {}).get("clips_per_s"), d.get("shards", {}).get("clips_per_s"),
        ]
        widths = (9, 8, 10, 10, 9, 9, 10, 9, 9, 9, 8)
        lines.append(f"{labels[name]:<{col}}" + "".join(_cell(c, w) for c, w in zip(cells, widths)))
        if "page_faults_per_step" in t:
            lines.append(
                f"    page faults per timed step {', '.join(map(str, t['page_faults_all']))}; "
                f"system time {', '.join(map(str, t['system_s_all']))} s"
            )
        for stage, split in t.get("stages", {}).items():
            lines.append(f"    {stage:<14}{split['forward_ms']:>10.1f} ms fwd{split['backward_ms']:>10.1f} ms bwd{100 * split['share']:>7.1f} %")
        if "renderer" in r:
            rr = r["renderer"]
            lines.append(
                f"    renderer fwd+bwd {rr['fwd_bwd_ms']:.1f} ms{' (fused kernel)' if rr['fused_kernel'] else ''} "
                f"(fwd alone {rr['fwd_ms']:.1f} ms, with the pose's gradient {rr['fwd_bwd_ms_pose_grad']:.1f} ms), "
                f"PyTorch path {rr['fwd_bwd_ms_pytorch_path']:.1f} ms; bandwidth bound {rr['bandwidth_bound_ms']:.1f} ms "
                f"(copy {rr['copy_gb_per_s']:.1f} GB/s): {rr['ratio_to_bound']:.1f}x the bound"
            )
        if "bf16_deviation" in r:
            dev = r["bf16_deviation"]
            lines.append(
                f"    bf16 vs fp32: loss {dev['loss_rel_dev']:.2e} rel., gradient {dev['grad_rel_dev']:.2e} rel. "
                f"(cosine {dev['grad_cosine']:.5f}), view RGB max {dev['view_rgb_max_abs_dev']:.2e} / mean "
                f"{dev['view_rgb_mean_abs_dev']:.2e}, view depth {dev['view_depth_rel_dev']:.2e} rel."
            )
        for error in (r.get("error"), d.get("error")):
            if error:
                lines.append(f"    error: {error}")
    return "\n".join(lines)


def _cell(value, width: int) -> str:
    if value is None:
        return f"{'-':>{width}}"
    return f"{value:>{width}.3g}" if isinstance(value, float) else f"{value:>{width}}"


PARTS = ("train", "inference", "renderer", "data")


def parts_of(allowed: tuple):
    """argparse type: a comma-separated selection of ``allowed``, returned as given."""
    def parse(text: str) -> str:
        unknown = [part for part in text.split(",") if part not in allowed]
        if unknown or not text:
            raise argparse.ArgumentTypeError(f"{', '.join(unknown) or 'nothing'}: not one of {', '.join(allowed)}")
        return text
    return parse


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m mononerf.bench", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--configs", default=DEFAULT_CONFIGS,
        help="comma-separated HxWxDxB (height, width, planes, batch) or experiment names (demo: the CPU demo); "
        "a repeated config is measured again and reported as 'NAME (2)', ...",
    )
    p.add_argument("--steps", type=count(1), default=5, help="timed training steps per config (median reported)")
    p.add_argument("--warmup", type=count(0), default=2, help="untimed steps before timing")
    p.add_argument("--precision", choices=("fp32", "bf16"), default="fp32", help="bf16: autocast as trainer.precision=bf16-mixed")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--threads", type=count(1), default=None, help="torch intra-op threads (default: OMP_NUM_THREADS or all cores)")
    p.add_argument("--override", action="append", default=[], help="Hydra override, e.g. model.mpi_decoder.plane_chunk=8")
    p.add_argument("--parts", type=parts_of(PARTS), default=",".join(PARTS), help=f"comma-separated, any of {', '.join(PARTS)}")
    p.add_argument("--data-batches", type=count(1), default=10, help="timed batches of the data benchmark")
    p.add_argument("--shards", type=Path, default=None, help="shards of the same data (default: convert into a temporary folder)")
    p.add_argument("--matmul-size", type=count(1), default=None, help="side of the reference matmul (CPU 2048, GPU 8192)")
    p.add_argument("--memory-limit-gb", type=float, default=None, help="address-space limit; a config over it reports an error")
    p.add_argument("--no-profile", action="store_true", help="skip the per-stage profile")
    p.add_argument("--no-flops", action="store_true", help="skip the FLOP count")
    p.add_argument("--json", type=Path, default=None, help="also write the JSON report here")
    p.add_argument("--same-process", action="store_true", help="run every config in this process (default: one process each)")
    return p.parse_args(argv)


def run_config_in_subprocess(config: str, argv: list[str]) -> dict:
    """``run_config`` in a fresh interpreter: peak memory and the allocator's state are the config's own
    (freed memory stays mapped for the process, ``mononerf.allocator``)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "report.json"
        argv = [a for a in _drop_option(_drop_option(argv, "--configs"), "--json") if a != "--same-process"]
        cmd = [sys.executable, "-m", "mononerf.bench", *argv, "--configs", config, "--json", str(out), "--same-process"]
        done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if done.returncode != 0:
            return {"error": f"benchmark process failed: {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}"}
        return json.loads(out.read_text())["configs"][config]


def _drop_option(argv: list[str], name: str) -> list[str]:
    """``argv`` without ``name VALUE`` / ``name=VALUE``."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == name:
            skip = True
        elif not arg.startswith(name + "="):
            out.append(arg)
    return out


def run_config(bc: BenchConfig, args, device: torch.device) -> dict:
    """All requested parts for one config; an out-of-memory error is reported, not raised."""
    cfg = compose_config(bc, args.override)
    parts = set(args.parts.split(","))
    warn_if_bf16_is_emulated(args.precision, device.type == "cpu")
    result = {}
    try:
        if "train" in parts:
            result["train"] = bench_training(cfg, bc, args, device)
            if args.precision == "bf16":
                result["bf16_deviation"] = bench_bf16_deviation(cfg, bc, device)
        if "inference" in parts:
            result["inference"] = bench_inference(cfg, bc, args, device)
        if "renderer" in parts:
            result["renderer"] = bench_renderer(bc, args, device)
    except (MemoryError, torch.OutOfMemoryError, RuntimeError) as error:  # ATen's CPU allocator raises RuntimeError
        if not isinstance(error, (MemoryError, torch.OutOfMemoryError)) and not any(
            words in str(error).lower() for words in ("out of memory", "not enough memory", "can't allocate memory")
        ):
            raise
        result["error"] = f"out of memory: {str(error).splitlines()[0][:200]}"
    if "data" in parts:  # a missing dataset is reported with the other parts' figures kept
        try:
            result["data"] = bench_data(cfg, args.data_batches, args.shards)
        except FileNotFoundError as error:
            hint = "`make data` writes the synthetic rooms of the default data config"
            result["data"] = {"error": f"no data to load: {error} ({hint})"}
    return result


def main(argv=None) -> dict:
    args = parse_args(argv)
    try:
        configs = [BenchConfig.parse(c) for c in args.configs.split(",") if c]
    except argparse.ArgumentTypeError as error:
        raise SystemExit(f"python -m mononerf.bench: --configs: {error}") from None
    if args.json and not args.json.parent.is_dir():  # before the runs, not after them
        raise SystemExit(f"python -m mononerf.bench: --json {args.json}: no such folder {args.json.parent}")
    try:
        device = torch.device(args.device)
    except RuntimeError:
        raise SystemExit(f"python -m mononerf.bench: --device {args.device}: not a device (cpu, cuda, cuda:N)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit(f"python -m mononerf.bench: --device {args.device}: torch sees no CUDA GPU here")
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.memory_limit_gb:
        limit = int(args.memory_limit_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    report = {
        "command": " ".join(["python -m mononerf.bench", *(argv if argv is not None else sys.argv[1:])]),
        "machine": machine(device),
        "precision": args.precision,
        "matmul_flop_per_s": reference_matmul(args, device),
        "configs": {},
    }
    argv = list(argv if argv is not None else sys.argv[1:])
    for index, bc in enumerate(configs):
        if args.same_process or len(configs) == 1:
            result = run_config(bc, args, device)
        else:
            print(f"{bc} ...", file=sys.stderr, flush=True)
            result = run_config_in_subprocess(str(bc), argv)
        repeat = configs[:index].count(bc) + 1
        report["configs"][str(bc) if repeat == 1 else f"{bc} ({repeat})"] = result = {"size": bc.size, **result}
        train = result.get("train", {})
        if "achieved_flop_per_s" in train:  # against the fastest matmul of the run and of this config
            reference = max(report["matmul_flop_per_s"], train["matmul_flop_per_s"])
            train["flop_ratio_to_matmul"] = round(train["achieved_flop_per_s"] / reference, 3)
    report["loadavg_end"] = [round(v, 2) for v in os.getloadavg()]
    text = json.dumps(report, indent=1)
    print(text)
    print(table(report), file=sys.stderr)
    if args.json:
        args.json.write_text(text + "\n")
    return report


if __name__ == "__main__":
    main()
