"""Export of one frame's multiplane image with a self-contained HTML viewer.

``<folder>/layers/layer_<i>.png`` (``layer_00.png`` …) are RGBA planes, near → far, at the working resolution: colour is
the MPI colour (after source blending), alpha the plane's opacity along each pixel's ray,
``1 − exp(−σ_i δ_i)`` with δ_i the ray length to the next plane (the renderer's rule; the last
plane is nearly opaque). Compositing them back to front with "over" reproduces the source render.
``mpi.json`` holds the plane depths (model units), the pixel intrinsics at that resolution and the
viewer's motion range. ``index.html`` shows the planes with CSS 3D transforms: one CSS pixel at
depth z covers z / f model units, so the planes project exactly onto the input frame at the rest
position. It needs no network; the camera follows the mouse (sideways), the wheel or W/S
(forward/back), the arrow keys, R (reset) and the URL hash ``#x=..&y=..&z=..`` (model units,
OpenCV axes: x right, y down, z forward).
"""

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch

from mononerf.geometry.intrinsics import invert_intrinsics, pixel_grid
from mononerf.rendering.mpi import LAST_DELTA, MPI

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>MonoNeRF multiplane image</title>
<style>
html, body { margin: 0; height: 100%; background: #111; color: #ccc; font: 13px sans-serif; overflow: hidden; }
#frame { position: absolute; left: 50%; top: 50%; transform-origin: 0 0; }
#view { position: absolute; left: 0; top: 0; overflow: hidden; background: #000; }
#scene { position: absolute; left: 0; top: 0; width: 100%; height: 100%; transform-style: preserve-3d; }
#scene img { position: absolute; left: 0; top: 0; width: 100%; height: 100%; }
#help { position: absolute; left: 8px; bottom: 6px; opacity: 0.7; }
</style></head>
<body>
<div id="frame"><div id="view"><div id="scene"></div></div></div>
<div id="help">mouse / arrow keys: sideways &middot; wheel / W S: forward, back &middot; R: reset</div>
<script id="mpi" type="application/json">__MPI__</script>
<script>
"use strict";
const mpi = JSON.parse(document.getElementById("mpi").textContent);
const frame = document.getElementById("frame"), view = document.getElementById("view");
const scene = document.getElementById("scene");
const cam = { x: 0, y: 0, z: 0 };
let f = 1;

function layout() {
  // Display scale u; y is drawn stretched by fx/fy and squeezed back by #frame, so the 3D space is isotropic.
  const u = 0.95 * Math.min(innerWidth / mpi.width, innerHeight / mpi.height);
  const aspect = mpi.fx / mpi.fy, w = mpi.width * u, h = mpi.height * u * aspect;
  f = mpi.fx * u;
  const ox = (mpi.cx + 0.5) * u, oy = (mpi.cy + 0.5) * u * aspect;  // pixel centres sit at integers
  frame.style.transform = `translate(${-w / 2}px, ${-mpi.height * u / 2}px) scaleY(${1 / aspect})`;
  Object.assign(view.style, { width: `${w}px`, height: `${h}px`, perspective: `${f}px`,
                              perspectiveOrigin: `${ox}px ${oy}px` });
  for (const img of scene.children) {
    const z = Number(img.dataset.depth);
    img.style.transformOrigin = `${ox}px ${oy}px`;
    img.style.transform = `translateZ(${f * (1 - z)}px) scale(${z})`;
  }
  draw();
}

function draw() {
  const near = 0.8 * mpi.depths[0];
  cam.z = Math.min(cam.z, near);
  scene.style.transform = `translate3d(${-f * cam.x}px, ${-f * cam.y}px, ${f * cam.z}px)`;
}

function fromHash() {
  const params = new URLSearchParams(location.hash.slice(1));
  for (const key of ["x", "y", "z"]) cam[key] = Number(params.get(key) || 0);
  draw();
}

for (const [i, name] of [...mpi.layers.entries()].reverse()) {  // far planes first in the DOM
  const img = document.createElement("img");
  img.src = name;
  img.dataset.depth = mpi.depths[i];
  scene.appendChild(img);
}
addEventListener("resize", layout);
addEventListener("hashchange", fromHash);
addEventListener("mousemove", (e) => {
  cam.x = (e.clientX / innerWidth - 0.5) * 2 * mpi.range;
  cam.y = (e.clientY / innerHeight - 0.5) * 2 * mpi.range;
  draw();
});
addEventListener("wheel", (e) => { cam.z -= Math.sign(e.deltaY) * mpi.range / 5; draw(); });
addEventListener("keydown", (e) => {
  const step = mpi.range / 10;
  const moves = { ArrowLeft: ["x", -step], ArrowRight: ["x", step], ArrowUp: ["y", -step], ArrowDown: ["y", step],
                  w: ["z", step], s: ["z", -step] };
  if (e.key === "r") { cam.x = cam.y = cam.z = 0; }
  else if (moves[e.key]) { cam[moves[e.key][0]] += moves[e.key][1]; }
  draw();
});
layout();
fromHash();
</script>
</body></html>
"""


def layer_rgba(mpi: MPI, K: torch.Tensor) -> torch.Tensor:
    """(D, 4, H, W) float64 colour and opacity of each plane of a one-image MPI seen from its camera."""
    height, width = mpi.size
    depth = 1.0 / mpi.disparity[0].double()
    rays = invert_intrinsics(K.double()) @ pixel_grid(height, width, device=depth.device, dtype=depth.dtype)
    ray_norm = rays.norm(dim=0).view(1, 1, height, width)
    delta = torch.cat([(depth[1:] - depth[:-1])[:, None, None, None] * ray_norm,
                       torch.full_like(depth[:1, None, None, None], LAST_DELTA).expand(1, 1, height, width)])
    alpha = 1.0 - torch.exp(-mpi.sigma[0].double() * delta)
    return torch.cat([mpi.rgb[0].double(), alpha], 1).clamp(0, 1)


def export_viewer(folder: Path, mpi: MPI, K: torch.Tensor, motion_range: float) -> list[Path]:
    """Write the layers, ``mpi.json`` and ``index.html`` of a one-image MPI; returns the paths."""
    folder = Path(folder)
    (folder / "layers").mkdir(parents=True, exist_ok=True)
    pixels = (layer_rgba(mpi, K.to(mpi.rgb.device)) * 255).round().byte().permute(0, 2, 3, 1).cpu().numpy()
    names = [f"layers/layer_{i:02d}.png" for i in range(len(pixels))]
    for name, layer in zip(names, pixels):
        iio.imwrite(folder / name, np.ascontiguousarray(layer))
    K = K.double().cpu()
    height, width = mpi.size
    meta = {
        "width": width,
        "height": height,
        "fx": K[0, 0].item(),
        "fy": K[1, 1].item(),
        "cx": K[0, 2].item(),
        "cy": K[1, 2].item(),
        "depths": (1.0 / mpi.disparity[0].double()).cpu().tolist(),
        "layers": names,
        "range": float(motion_range),
    }
    (folder / "mpi.json").write_text(json.dumps(meta, indent=2) + "\n")
    (folder / "index.html").write_text(PAGE.replace("__MPI__", json.dumps(meta)))
    return [folder / name for name in names] + [folder / "mpi.json", folder / "index.html"]
