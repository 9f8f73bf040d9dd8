"""Procedural textured-room videos with exact depth and camera ground truth.

Every sequence is one furnished room rendered by exact ray casting against axis-aligned and
yaw-rotated boxes, seen by a pinhole camera on a slow, smooth, real-estate-like path.

World frame: metres, axes aligned with a level OpenCV camera (x right, y **down**, z forward).
The room spans x in [0, width], y in [-height, 0] (floor at y = 0), z in [0, length].
Poses are camera-to-world (``c2w``, OpenCV axes) in memory and world-to-camera in the
RealEstate10K camera files. Depth is z-depth along the optical axis. Pixel centres sit at
integer pixel coordinates (see docs/conventions.md).

CLI: ``python -m datamodules.synthetic --out data/synthetic`` (see docs/synthetic.md).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import time
from dataclasses import dataclass
from multiprocessing import Pool
from pathlib import Path

import cv2
import numpy as np

from datamodules.cli import count
from datamodules.re10k import parse_camera_file, w2c_to_c2w, write_camera_file

FPS = 30
SPLITS = ("train", "val", "test")
MIN_CLEARANCE = 0.4  # metres from a camera centre to the nearest surface
MAX_STEP_M = 0.07  # bound on the per-frame camera translation
MAX_STEP_DEG = 1.0  # bound on the per-frame camera rotation
SUPERSAMPLE = 2  # colour is averaged over SUPERSAMPLE x SUPERSAMPLE rays per pixel
DETAIL = 3.0  # frequency of the noise detail relative to a texture's pattern
GRAIN_M = 0.1  # cell size of the texture grain fixed in metres
BLUR_PX = 0.5  # Gaussian optical blur (sigma, pixels) that band-limits the frames
TEXTURES = ("checker", "stripes", "wood", "blobs", "bricks", "dots")


# --------------------------------------------------------------------------- scene


@dataclass
class Material:
    """A procedural texture fixed to a surface; ``scale`` is the pattern period in metres."""

    kind: str
    colours: np.ndarray  # (2,3) RGB in [0,1]: base and pattern colour
    scale: float
    angle: float  # rotation of the pattern on the surface, radians
    offset: np.ndarray  # (2,) pattern shift in pattern units
    seed: int


@dataclass
class Scene:
    """A room (inside of a box) with furniture boxes, materials and lights."""

    size: np.ndarray  # (3,) room width (x), height (y), length (z)
    centres: np.ndarray  # (B,3) box centres
    halves: np.ndarray  # (B,3) box half extents in the box frame
    yaws: np.ndarray  # (B,) box rotation about the world y axis, radians
    face_material: np.ndarray  # (1+B,6) material per face; primitive 0 is the room
    materials: list[Material]
    lights: np.ndarray  # (2,3) unit directions towards the key and fill lights
    light_weights: np.ndarray  # (3,) ambient, key and fill weights

    @property
    def lo(self) -> np.ndarray:
        """(3,) minimum room corner."""
        return np.array([0.0, -self.size[1], 0.0])

    @property
    def hi(self) -> np.ndarray:
        """(3,) maximum room corner."""
        return np.array([self.size[0], 0.0, self.size[2]])


def _rot_x(a: float) -> np.ndarray:
    """(3,3) rotation about x by a radians."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    """(3,3) rotation about y by a radians (maps +z towards +x)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rot_z(a: float) -> np.ndarray:
    """(3,3) rotation about z by a radians."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _to_box_frame(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate world vectors v (...,3) into box frames with yaw (...) (inverse of R_y(yaw))."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] - s * v[..., 2], v[..., 1], s * v[..., 0] + c * v[..., 2]], -1)


def _from_box_frame(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate box-frame vectors v (...,3) with yaw (...) into the world (R_y(yaw) @ v)."""
    return _to_box_frame(v, -yaw)


def _hsv(h: float, s: float, v: float) -> np.ndarray:
    """(3,) RGB of a hue/saturation/value triple, all in [0,1]."""
    k = (np.array([5.0, 3.0, 1.0]) + h * 6.0) % 6.0
    return v - v * s * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)


def _random_material(rng: np.random.Generator, kinds: tuple[str, ...], scale: tuple[float, float],
                     light: bool = False) -> Material:
    """Material of a random kind from ``kinds`` with a log-uniform period in ``scale`` (m)."""
    hue = rng.uniform()
    value = rng.uniform(0.6, 0.9) if light else rng.uniform(0.3, 0.85)
    c0 = _hsv(hue, rng.uniform(0.1, 0.7), value)
    hue1 = hue + rng.normal(0.0, 0.08) if rng.uniform() < 0.5 else rng.uniform()
    contrast = rng.uniform(0.25, 0.45) * (1.0 if value < 0.55 else -1.0)
    c1 = _hsv(hue1 % 1.0, rng.uniform(0.1, 0.8), float(np.clip(value + contrast, 0.08, 0.97)))
    return Material(
        kind=str(rng.choice(kinds)),
        colours=np.stack([c0, _with_contrast(c0, c1, 0.2)]).astype(np.float32),
        scale=float(np.exp(rng.uniform(*np.log(scale)))),
        angle=float(rng.choice([0.0, 0.0, math.pi / 2, rng.uniform(0, math.pi)])),
        offset=rng.uniform(0, 10, 2),
        seed=int(rng.integers(2**31)),
    )


def _luminance(rgb: np.ndarray) -> float:
    """Rec. 601 luma of an RGB colour (3,)."""
    return float(rgb @ np.array([0.299, 0.587, 0.114]))


def _with_contrast(c0: np.ndarray, c1: np.ndarray, minimum: float) -> np.ndarray:
    """c1 rescaled (if needed) so its luma differs from c0's by at least ``minimum``."""
    l0, l1 = _luminance(c0), _luminance(c1)
    if abs(l1 - l0) >= minimum:
        return c1
    target = l0 + minimum if l0 < 0.5 else l0 - minimum
    scaled = np.clip(c1 * target / max(l1, 1e-3), 0.0, 1.0)
    return scaled if abs(_luminance(scaled) - l0) >= minimum else np.full(3, target)


def _part(centre, half, yaw=0.0) -> tuple[np.ndarray, np.ndarray, float]:
    """One box of a furniture item in the item frame (front faces -z, floor at y = 0)."""
    return np.asarray(centre, float), np.asarray(half, float), float(yaw)


def _slab(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float, yaw: float = 0.0):
    """Item-frame box spanning [x0,x1] x [y0,y1] x [z0,z1]; y is height above the floor."""
    return _part([(x0 + x1) / 2, -(y0 + y1) / 2, (z0 + z1) / 2],
                 [(x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2], yaw)


def _small_objects(rng: np.random.Generator, x: tuple[float, float], z: tuple[float, float],
                   floor: float, max_height: float, count: int) -> list:
    """Up to ``count`` small boxes standing on a surface at height ``floor``."""
    parts = []
    for _ in range(count):
        w, d = rng.uniform(0.06, 0.3), rng.uniform(0.06, 0.25)
        h = rng.uniform(0.05, max_height)
        cx = rng.uniform(x[0] + w / 2, max(x[0] + w / 2, x[1] - w / 2))
        cz = rng.uniform(z[0] + d / 2, max(z[0] + d / 2, z[1] - d / 2))
        parts.append(_slab(cx - w / 2, cx + w / 2, floor, floor + h, cz - d / 2, cz + d / 2,
                           rng.uniform(-0.4, 0.4)))
    return parts


def _cabinet(rng: np.random.Generator) -> list:
    """Closed box (cabinet, bed, crate), sometimes with objects on top; list of (part, slot)."""
    w, d, h = rng.uniform(0.4, 1.8), rng.uniform(0.4, 0.9), rng.uniform(0.35, 1.3)
    parts = [(_slab(-w / 2, w / 2, 0, h, -d / 2, d / 2), 0)]
    n = int(rng.integers(0, 3))
    parts += [(p, 1) for p in _small_objects(rng, (-w / 2, w / 2), (-d / 2, d / 2), h, 0.4, n)]
    return parts


def _table(rng: np.random.Generator) -> list:
    """Table top on four legs with a few objects; list of (part, slot)."""
    w, d, h = rng.uniform(0.7, 1.6), rng.uniform(0.5, 1.0), rng.uniform(0.45, 0.8)
    t, leg = rng.uniform(0.03, 0.07), rng.uniform(0.04, 0.09)
    parts = [(_slab(-w / 2, w / 2, h - t, h, -d / 2, d / 2), 0)]
    for sx in (-1, 1):
        for sz in (-1, 1):
            cx, cz = sx * (w / 2 - leg), sz * (d / 2 - leg)
            parts.append((_slab(cx - leg / 2, cx + leg / 2, 0, h - t, cz - leg / 2, cz + leg / 2), 0))
    n = int(rng.integers(0, 4))
    parts += [(p, 1) for p in _small_objects(rng, (-w / 2, w / 2), (-d / 2, d / 2), h, 0.35, n)]
    return parts


def _shelf(rng: np.random.Generator) -> list:
    """Open bookshelf (sides, back, boards) with boxes on the boards; list of (part, slot)."""
    w, d, h = rng.uniform(0.6, 1.5), rng.uniform(0.28, 0.45), rng.uniform(1.2, 2.2)
    t = rng.uniform(0.02, 0.04)
    parts = [(_slab(-w / 2, -w / 2 + t, 0, h, -d / 2, d / 2), 0),
             (_slab(w / 2 - t, w / 2, 0, h, -d / 2, d / 2), 0),
             (_slab(-w / 2, w / 2, 0, h, d / 2 - t, d / 2), 0)]
    boards = np.linspace(0.0, h - t, int(rng.integers(3, 6)))
    for y in boards:
        parts.append((_slab(-w / 2 + t, w / 2 - t, y, y + t, -d / 2, d / 2 - t), 0))
    gap = boards[1] - boards[0] - t
    for y in boards[:-1]:
        n = int(rng.integers(0, 3))
        items = _small_objects(rng, (-w / 2 + t, w / 2 - t), (-d / 2 + 0.02, d / 2 - t), y + t,
                               0.9 * gap, n)
        parts += [(p, 1) for p in items]
    return parts


def _sofa(rng: np.random.Generator) -> list:
    """Seat, backrest and two armrests; list of (part, slot)."""
    w, d = rng.uniform(1.3, 2.2), rng.uniform(0.75, 0.95)
    seat, back, arm = rng.uniform(0.38, 0.48), rng.uniform(0.75, 0.95), rng.uniform(0.12, 0.2)
    return [(_slab(-w / 2 + arm, w / 2 - arm, 0, seat, -d / 2, d / 2 - 0.2), 0),
            (_slab(-w / 2, w / 2, 0, back, d / 2 - 0.2, d / 2), 1),
            (_slab(-w / 2, -w / 2 + arm, 0, 0.6, -d / 2, d / 2 - 0.2), 1),
            (_slab(w / 2 - arm, w / 2, 0, 0.6, -d / 2, d / 2 - 0.2), 1)]


def _item_extent(parts: list) -> tuple[float, float]:
    """(half width, half depth) of the footprint of an item's parts, in the item frame."""
    hw = hd = 0.0
    for (c, h, yaw), _ in parts:
        cs, sn = abs(math.cos(yaw)), abs(math.sin(yaw))
        hw = max(hw, abs(c[0]) + h[0] * cs + h[2] * sn)
        hd = max(hd, abs(c[2]) + h[0] * sn + h[2] * cs)
    return hw, hd


def _footprints_overlap(a: tuple, b: tuple, margin: float) -> bool:
    """True if floor rectangles a, b = (centre (2,) as (x, z), half (2,), yaw) come closer than
    ``margin`` along some separating axis (separating axis test)."""
    def axes(yaw):
        return np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])

    ax_a, ax_b = axes(a[2]), axes(b[2])
    gap = b[0] - a[0]
    for axis in np.concatenate([ax_a, ax_b]):
        reach = np.abs(ax_a @ axis) @ a[1] + np.abs(ax_b @ axis) @ b[1]
        if abs(gap @ axis) > reach + margin:
            return False
    return True


# Inward normals of the walls x = 0, x = W, z = 0, z = L and the yaw that turns an item's front
# (its -z side) into the room.
_WALLS = ((np.array([1.0, 0, 0]), -math.pi / 2), (np.array([-1.0, 0, 0]), math.pi / 2),
          (np.array([0, 0, 1.0]), math.pi), (np.array([0, 0, -1.0]), 0.0))


def _place(rng: np.random.Generator, size: np.ndarray, parts: list, against_wall: bool
           ) -> tuple[np.ndarray, float]:
    """Floor position (x, z) and yaw of an item, against a random wall or free-standing."""
    hw, hd = _item_extent(parts)
    if against_wall:
        normal, yaw = _WALLS[int(rng.integers(4))]
        along = rng.uniform(-1, 1)
        pos = np.array([size[0] / 2, size[2] / 2])
        axis = 0 if normal[0] != 0 else 1  # wall-normal axis in (x, z)
        pos[axis] = hd + 0.01 if normal[2 * axis] > 0 else size[2 * axis] - hd - 0.01
        span = size[2 * (1 - axis)] / 2 - hw - 0.05
        pos[1 - axis] += along * max(span, 0.0)
        return pos, yaw
    r = math.hypot(hw, hd)
    pos = np.array([rng.uniform(r, size[0] - r), rng.uniform(r, size[2] - r)])
    return pos, float(rng.uniform(-math.pi, math.pi))


def make_scene(rng: np.random.Generator) -> Scene:
    """Random furnished room: 4-8 m wide and long, 2.5-3 m high, 5-11 furniture items (fewer
    when they do not fit), 1-4 wall pictures and often a rug."""
    size = np.array([rng.uniform(4, 8), rng.uniform(2.5, 3.0), rng.uniform(4, 8)])
    materials = [_random_material(rng, ("wood", "checker", "bricks", "blobs"), (0.15, 0.6)),
                 _random_material(rng, ("blobs", "dots", "checker", "stripes"), (0.2, 0.8), True)]
    walls = [_random_material(rng, TEXTURES, (0.15, 0.6)) for _ in range(2)]
    materials += walls
    wall_ids = [2 + int(rng.integers(2)) for _ in range(4)]
    # face order: x-, x+, y- (ceiling), y+ (floor), z-, z+
    faces = [[wall_ids[0], wall_ids[1], 1, 0, wall_ids[2], wall_ids[3]]]
    centres, halves, yaws = [], [], []
    footprints: list[tuple] = []
    makers = (_cabinet, _table, _shelf, _sofa)
    wanted = int(rng.integers(5, 12))
    for _ in range(6 * wanted):  # placement attempts
        if len(footprints) >= wanted:
            break
        kind = int(rng.choice(4, p=[0.35, 0.25, 0.25, 0.15]))
        parts = makers[kind](rng)
        pos, yaw = _place(rng, size, parts, kind in (2, 3) or rng.uniform() < 0.5)
        rect = (pos, np.array(_item_extent(parts)), yaw)
        if any(_footprints_overlap(rect, other, 0.08) for other in footprints):
            continue
        footprints.append(rect)
        slots = [len(materials), len(materials) + 1]
        materials += [_random_material(rng, TEXTURES, (0.1, 0.45)) for _ in slots]
        for (c, h, local_yaw), slot in parts:
            centres.append(np.array([pos[0], 0.0, pos[1]]) + _rot_y(yaw) @ c)
            halves.append(h)
            yaws.append(yaw + local_yaw)
            faces.append([slots[slot]] * 6)
    if rng.uniform() < 0.6:  # a rug, free to lie under furniture
        w, d = rng.uniform(1.0, 0.45 * size[0]), rng.uniform(0.8, 0.45 * size[2])
        centres.append(np.array([rng.uniform(w / 2, size[0] - w / 2), -0.005,
                                 rng.uniform(d / 2, size[2] - d / 2)]))
        halves.append(np.array([w / 2, 0.005, d / 2]))
        yaws.append(float(rng.choice([0.0, rng.uniform(-0.5, 0.5)])))
        faces.append([len(materials)] * 6)
        materials.append(_random_material(rng, TEXTURES, (0.08, 0.3)))
    for _ in range(int(rng.integers(1, 5))):  # pictures and panels on the walls
        normal, yaw = _WALLS[int(rng.integers(4))]
        w, h = rng.uniform(0.3, 1.2), rng.uniform(0.3, 0.9)
        axis = 0 if normal[0] != 0 else 2
        centre = np.array([size[0] / 2, -rng.uniform(1.0, 2.0), size[2] / 2])
        centre[axis] = 0.015 if normal[axis] > 0 else size[axis] - 0.015
        centre[2 - axis] += rng.uniform(-1, 1) * (size[2 - axis] / 2 - w / 2 - 0.1)
        centres.append(centre)
        halves.append(np.array([w / 2, h / 2, 0.015]))
        yaws.append(yaw)
        faces.append([len(materials)] * 6)
        materials.append(_random_material(rng, TEXTURES, (0.05, 0.2)))
    key = np.array([rng.uniform(-1, 1), -rng.uniform(1.0, 2.0), rng.uniform(-1, 1)])
    fill = np.array([-key[0], rng.uniform(-0.3, 0.6), -key[2]]) + rng.normal(0, 0.3, 3)
    lights = np.stack([key / np.linalg.norm(key), fill / np.linalg.norm(fill)])
    weights = np.array([rng.uniform(0.45, 0.6), rng.uniform(0.4, 0.6), rng.uniform(0.1, 0.25)])
    return Scene(size, np.array(centres).reshape(-1, 3), np.array(halves).reshape(-1, 3),
                 np.array(yaws, float), np.array(faces, int), materials, lights, weights)


def box_corners(scene: Scene) -> np.ndarray:
    """(B,8,3) world corners of every box."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    local = signs[None] * scene.halves[:, None]
    return scene.centres[:, None] + _from_box_frame(local, scene.yaws[:, None])


def _box_sdf(scene: Scene, p: np.ndarray) -> np.ndarray:
    """(N,B) signed distance from points p (N,3) to each box (negative inside)."""
    q = np.abs(_to_box_frame(p[:, None] - scene.centres[None], scene.yaws[None])) - scene.halves
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)


def _room_sdf(scene: Scene, p: np.ndarray) -> np.ndarray:
    """(N,) distance from points p (N,3) inside the room to the nearest room face."""
    return np.minimum(p - scene.lo, scene.hi - p).min(-1)


def clearance(scene: Scene, p: np.ndarray) -> np.ndarray:
    """(N,) free-space distance of points p (N,3): to room faces and box exteriors."""
    return np.minimum(_room_sdf(scene, p), _box_sdf(scene, p).min(-1, initial=np.inf))


def surface_distance(scene: Scene, p: np.ndarray) -> np.ndarray:
    """(N,) unsigned distance of points p (N,3) to the nearest scene surface."""
    boxes = np.abs(_box_sdf(scene, p)).min(-1, initial=np.inf)
    return np.minimum(np.abs(_room_sdf(scene, p)), boxes)


# --------------------------------------------------------------------------- ray casting


def _safe_inverse(d: np.ndarray) -> np.ndarray:
    """1 / d with |d| raised to at least 1e-12 (keeps slab arithmetic free of inf - inf)."""
    return 1.0 / np.where(np.abs(d) < 1e-12, np.float32(1e-12), d)


def _room_exit(o: np.ndarray, inv: list[np.ndarray], scene: Scene) -> np.ndarray:
    """(H',W') exit distance from inside the room of rays o (3,) + t d, inv = 1 / d per axis."""
    bounds = zip(o.tolist(), inv, scene.lo.tolist(), scene.hi.tolist())
    far = [np.maximum((lo - oa) * ia, (hi - oa) * ia) for oa, ia, lo, hi in bounds]
    return np.minimum(np.minimum(far[0], far[1]), far[2])


def _box_entry(o: np.ndarray, inv: list[np.ndarray], half: np.ndarray) -> np.ndarray:
    """Entry distance of rays o (3,) + t d into the box |x| <= half (both in the box frame;
    inv = 1 / d per axis); inf where the ray misses the box or starts inside it."""
    mid = [-oa * ia for oa, ia in zip(o.tolist(), inv)]
    reach = [ha * np.abs(ia) for ha, ia in zip(half.tolist(), inv)]
    near = np.maximum(np.maximum(mid[0] - reach[0], mid[1] - reach[1]), mid[2] - reach[2])
    far = np.minimum(np.minimum(mid[0] + reach[0], mid[1] + reach[1]), mid[2] + reach[2])
    return np.where((near <= far) & (near > 1e-6), near, np.float32(np.inf))


NEAR = 0.1  # cast ignores hits with z-depth below this (clearance keeps real hits beyond 0.28 m)
_EDGES = np.array([(i, i ^ bit) for i in range(8) for bit in (1, 2, 4) if i < i ^ bit])  # (12,2)


def _screen_windows(corners: np.ndarray, K: np.ndarray, c2w: np.ndarray, xs: np.ndarray,
                    ys: np.ndarray) -> list[tuple[slice, slice] | None]:
    """Per box with world corners (B,8,3): the rows/columns of the ray grid xs (W',) x ys (H',)
    that can see its part beyond the plane z = NEAR, or None when there are none."""
    cam = (corners - c2w[:3, 3]) @ c2w[:3, :3]
    z0, z1 = cam[:, _EDGES[:, 0], 2], cam[:, _EDGES[:, 1], 2]
    crosses = (z0 - NEAR) * (z1 - NEAR) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(crosses, (NEAR - z0) / (z1 - z0), 0.0)[..., None]
    cut = cam[:, _EDGES[:, 0]] + lam * (cam[:, _EDGES[:, 1]] - cam[:, _EDGES[:, 0]])
    points = np.concatenate([cam, cut], 1)  # (B,20,3)
    valid = np.concatenate([cam[..., 2] >= NEAR, crosses], 1)
    z = np.where(valid, points[..., 2], 1.0)
    u = np.where(valid, K[0, 0] * points[..., 0] / z + K[0, 2], np.nan)
    v = np.where(valid, K[1, 1] * points[..., 1] / z + K[1, 2], np.nan)
    windows = []
    for b in range(len(corners)):
        if not valid[b].any():
            windows.append(None)
            continue
        c0, c1 = np.searchsorted(xs, [np.nanmin(u[b]) - 1, np.nanmax(u[b]) + 1])
        r0, r1 = np.searchsorted(ys, [np.nanmin(v[b]) - 1, np.nanmax(v[b]) + 1])
        windows.append((slice(r0, r1), slice(c0, c1)) if c1 > c0 and r1 > r0 else None)
    return windows


def cast(scene: Scene, K: np.ndarray, c2w: np.ndarray, xs: np.ndarray, ys: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hits of the rays through pixel coordinates xs (W',) x ys (H',), both ascending.

    K: (3,3) pixel intrinsics, c2w: (4,4). Ray directions d = R K^-1 [x, y, 1] have camera
    z = 1, so the hit distance t along d is the z-depth. A box is tested only by the rays that
    can see its part beyond z = NEAR. Returns t (H',W') float32, the hit primitive (H',W') int
    (0 = room, b + 1 = box b) and the world directions d (H',W',3).
    """
    cx = ((xs - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    cy = ((ys - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    R = c2w[:3, :3].astype(np.float32)
    d = [R[a, 0] * cx + R[a, 1] * cy + R[a, 2] for a in range(3)]
    o = c2w[:3, 3]
    inv = [_safe_inverse(da) for da in d]
    t = _room_exit(o, inv, scene)
    prim = np.zeros(t.shape, np.int32)
    for b, window in enumerate(_screen_windows(box_corners(scene), K, c2w, xs, ys)):
        if window is None:
            continue
        c, s = np.float32(math.cos(scene.yaws[b])), np.float32(math.sin(scene.yaws[b]))
        dx, dz = d[0][window], d[2][window]
        local_inv = [_safe_inverse(c * dx - s * dz), inv[1][window], _safe_inverse(s * dx + c * dz)]
        local_o = _to_box_frame(o - scene.centres[b], scene.yaws[b])
        tb = _box_entry(local_o, local_inv, scene.halves[b])
        closer = tb < t[window]
        t[window] = np.where(closer, tb, t[window])
        prim[window] = np.where(closer, b + 1, prim[window])
    return t, prim, np.stack(d, -1)


# --------------------------------------------------------------------------- textures


_LATTICE_BITS = 10
_LATTICE = np.random.default_rng(20230723).random(4 ** _LATTICE_BITS, dtype=np.float32)


def _hash01(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Uniform [0,1) float32 value of integer lattice points ix, iy (same shape, int32) for a
    seed: a lookup in a fixed random table that repeats every 1024 cells."""
    mask = (1 << _LATTICE_BITS) - 1
    col = (ix + (seed & mask)) & mask
    row = (iy + ((seed >> _LATTICE_BITS) & mask)) & mask
    return _LATTICE[(row << _LATTICE_BITS) | col]


def _value_noise(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Smooth lattice value noise in [0,1] with unit cell size, same shape as x and y."""
    mask = (1 << _LATTICE_BITS) - 1
    x = x + float(seed & mask)
    y = y + float((seed >> _LATTICE_BITS) & mask)
    fx, fy = np.floor(x), np.floor(y)
    ix, iy = fx.astype(np.int32), fy.astype(np.int32)
    fx, fy = x - fx, y - fy
    sx, sy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    c0, c1 = ix & mask, (ix + 1) & mask
    r0, r1 = (iy & mask) << _LATTICE_BITS, ((iy + 1) & mask) << _LATTICE_BITS
    a, b, c, d = _LATTICE[r0 | c0], _LATTICE[r0 | c1], _LATTICE[r1 | c0], _LATTICE[r1 | c1]
    return (a + (b - a) * sx) * (1 - sy) + (c + (d - c) * sx) * sy


def _fbm(x: np.ndarray, y: np.ndarray, seed: int, octaves: int) -> np.ndarray:
    """Fractal sum of value noise octaves (frequency x2, weight /2), normalised to [0,1]."""
    total, norm = np.zeros_like(x), 0.0
    for k in range(octaves):
        f, w = 2.0**k, 0.5**k
        total += w * _value_noise(x * f + 13.7 * k, y * f - 7.3 * k, seed + 977 * k)
        norm += w
    return total / np.float32(norm)


def _int(x: np.ndarray) -> np.ndarray:
    """int32 copy of an integer-valued float array."""
    return x.astype(np.int32)


def _pattern(kind: str, x: np.ndarray, y: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Pattern mix s in [0,1] (0 = base, 1 = pattern colour) and per-cell variation in [0,1]."""
    if kind == "checker":
        cx, cy = np.floor(x), np.floor(y)
        return (cx + cy) % 2, _hash01(_int(cx), _int(cy), seed)
    if kind == "stripes":
        cx = np.floor(x)
        return (x - cx < 0.5).astype(x.dtype), _hash01(_int(cx), 0, seed)
    if kind == "wood":
        plank = np.floor(y)
        along = x / 3.0 + _hash01(_int(plank), 0, seed) * 7.0
        grain = 2.0 * y + 1.2 * _fbm(along, 2.0 * y, seed + 1, 2)
        joint = (np.abs(y - plank - 0.5) > 0.45) | (np.abs(along - np.round(along)) < 0.02)
        cell = _hash01(_int(plank), _int(np.floor(along)), seed + 2)
        return np.maximum((0.5 + 0.5 * np.sin(2 * math.pi * grain)) ** 2, joint), cell
    if kind == "blobs":
        n = _fbm(x, y, seed, 3)
        return np.clip((n - 0.45) * 8.0, 0.0, 1.0), _value_noise(x * 0.3, y * 0.3, seed + 9)
    if kind == "bricks":
        row = np.floor(y)
        bx = x / 2.0 + 0.5 * (row % 2)
        col = np.floor(bx)
        mortar = ((bx - col) * 2.0 < 0.08) | (y - row < 0.08)
        return mortar.astype(x.dtype), _hash01(_int(col), _int(row), seed)
    if kind == "dots":
        row = np.floor(y)
        dx = x + 0.5 * (row % 2)
        col = np.floor(dx)
        r = np.hypot(dx - col - 0.5, y - row - 0.5)
        return (r < 0.3).astype(x.dtype), _hash01(_int(col), _int(row), seed)
    raise ValueError(f"unknown texture kind {kind!r}")


def texture(mat: Material, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N,3) albedo of material ``mat`` at surface coordinates u, v (N,) in metres."""
    c, s = math.cos(mat.angle), math.sin(mat.angle)
    ox, oy = mat.offset.tolist()
    x = (c * u - s * v) / mat.scale + ox
    y = (s * u + c * v) / mat.scale + oy
    mix, cell = _pattern(mat.kind, x, y, mat.seed)
    fine = _value_noise(x * DETAIL, y * DETAIL, mat.seed + 5)  # detail below the pattern period
    grain = _value_noise(u / GRAIN_M, v / GRAIN_M, mat.seed + 7)  # a few pixels at 3 m
    shade = (0.9 + 0.2 * cell) * (0.85 + 0.3 * fine) * (0.8 + 0.4 * grain)
    albedo = mat.colours[0] + (mat.colours[1] - mat.colours[0]) * mix[:, None]
    return albedo * shade[:, None]


_TANGENTS = np.array([(2, 1), (0, 2), (0, 1)])  # surface (u, v) axes for normals along x, y, z


def _primitives(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres (1+B,3), half extents (1+B,3) and yaws (1+B,) with the room as primitive 0."""
    centres = np.concatenate([[(scene.lo + scene.hi) / 2], scene.centres])
    halves = np.concatenate([[scene.size / 2], scene.halves])
    return centres, halves, np.concatenate([[0.0], scene.yaws])


def face_light(scene: Scene) -> np.ndarray:
    """(1+B,6) Lambertian light factor per primitive face (x-, x+, y-, y+, z-, z+); room faces
    are lit from inside, box faces from outside."""
    _, _, yaws = _primitives(scene)
    local = np.concatenate([-np.eye(3), np.eye(3)], 1).reshape(6, 3)  # outward box normals
    sign = np.where(np.arange(len(yaws)) == 0, -1.0, 1.0)[:, None, None]
    normals = _from_box_frame(sign * local[None], yaws[:, None])
    cosines = np.maximum(normals @ scene.lights.T, 0.0)
    return scene.light_weights[0] + cosines @ scene.light_weights[1:]


def shade(scene: Scene, o: np.ndarray, d: np.ndarray, t: np.ndarray, prim: np.ndarray
          ) -> np.ndarray:
    """(N,3) Lambertian colour of the hits o (3,) + t d (N,3) on primitives prim (N,).

    A hit's face is the axis where its primitive-frame point is largest relative to the half
    extent; textures use the point measured from the primitive's minimum corner.
    """
    centres, halves, yaws = _primitives(scene)
    p = (o.astype(np.float32) + t[:, None] * d) - centres[prim].astype(np.float32)
    local = _to_box_frame(p, yaws[prim].astype(np.float32))
    r = np.abs(local / halves[prim].astype(np.float32))
    axis = np.where((r[:, 0] >= r[:, 1]) & (r[:, 0] >= r[:, 2]), 0, np.where(r[:, 1] >= r[:, 2], 1, 2))
    rows = np.arange(len(p))
    face = 2 * axis + (local[rows, axis] > 0)
    corner = local + halves[prim].astype(np.float32)
    tangent = _TANGENTS[axis]
    u, v = corner[rows, tangent[:, 0]], corner[rows, tangent[:, 1]]
    mat = scene.face_material[prim, face]
    colour = np.empty_like(p)
    for m in np.unique(mat):
        sel = mat == m
        colour[sel] = texture(scene.materials[m], u[sel], v[sel])
    return colour * face_light(scene)[prim, face][:, None].astype(np.float32)


def render(scene: Scene, K: np.ndarray, c2w: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Square view of ``scene``: RGB (size,size,3) float32 in [0,1] (SUPERSAMPLE^2 rays per
    pixel, then a BLUR_PX Gaussian blur) and z-depth (size,size) float32 in metres at pixel
    centres."""
    px = np.arange(size, dtype=float)
    depth = cast(scene, K, c2w, px, px)[0]
    sub = (px[:, None] + (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5).ravel()
    t, prim, d = cast(scene, K, c2w, sub, sub)
    colour = shade(scene, c2w[:3, 3], d.reshape(-1, 3), t.ravel(), prim.ravel())
    rgb = colour.reshape(size, SUPERSAMPLE, size, SUPERSAMPLE, 3).mean((1, 3))
    rgb = cv2.GaussianBlur(rgb.astype(np.float32), (0, 0), BLUR_PX)
    return np.clip(rgb, 0.0, 1.0).astype(np.float32), depth.astype(np.float32)


# --------------------------------------------------------------------------- camera paths


def _wave(rng: np.random.Generator, n: np.ndarray, max_rate: float) -> np.ndarray:
    """Low-frequency sinusoid over frame indices n (N,) whose slope never exceeds max_rate."""
    omega = 2 * math.pi / rng.uniform(60.0, 200.0)
    return rng.uniform(0.0, max_rate) / omega * np.sin(omega * n + rng.uniform(0, 2 * math.pi))


def _random_path(scene: Scene, rng: np.random.Generator, frames: int) -> np.ndarray:
    """(frames,4,4) c2w of a smooth walk: 2.5-5 cm per frame on average (±25 % along the path) and
    < 1 deg, gentle yaw."""
    n = np.arange(frames, dtype=float)
    w, _, length = scene.size
    start = np.array([rng.uniform(0.5, w - 0.5), -rng.uniform(1.1, 1.7), rng.uniform(0.5, length - 0.5)])
    yaw0 = math.atan2(w / 2 - start[0], length / 2 - start[2]) + rng.normal(0.0, 0.6)
    deg = math.pi / 180
    yaw = yaw0 + rng.uniform(-0.45, 0.45) * deg * n + _wave(rng, n, 0.3 * deg)
    pitch = rng.uniform(-10, 4) * deg + _wave(rng, n, 0.1 * deg)
    roll = rng.normal(0.0, 0.8) * deg + _wave(rng, n, 0.05 * deg)
    heading = float(rng.choice([0.0, math.pi, math.pi / 2, -math.pi / 2], p=[0.5, 0.1, 0.2, 0.2]))
    direction = yaw + heading + rng.normal(0.0, 0.25) + _wave(rng, n, 0.3 * deg)
    speed = rng.uniform(0.025, 0.05) * (1.0 + 0.25 * np.sin(2 * math.pi * n / rng.uniform(40, 120)
                                                            + rng.uniform(0, 2 * math.pi)))
    step = speed[:, None] * np.stack([np.sin(direction), np.zeros(frames), np.cos(direction)], -1)
    centres = start + np.concatenate([np.zeros((1, 3)), np.cumsum(step[:-1], 0)])
    centres[:, 1] += _wave(rng, n, 0.0003)  # slight bob, under 1 cm
    c2w = np.tile(np.eye(4), (frames, 1, 1))
    for i in range(frames):
        c2w[i, :3, :3] = _rot_y(yaw[i]) @ _rot_x(pitch[i]) @ _rot_z(roll[i])
    c2w[:, :3, 3] = centres
    return c2w


def _path_ok(scene: Scene, c2w: np.ndarray) -> bool:
    """True if per-frame motion stays within MAX_STEP_M / MAX_STEP_DEG, every camera centre
    keeps MIN_CLEARANCE and the view axis has >= 1.5 m free (checked every 8 frames)."""
    trans, rot = motion_steps(c2w)
    if trans.max() > MAX_STEP_M or rot.max() > MAX_STEP_DEG:
        return False
    if clearance(scene, c2w[:, :3, 3]).min() < MIN_CLEARANCE:
        return False
    axis = np.zeros(1)
    return all(cast(scene, np.eye(3), pose, axis, axis)[0][0, 0] >= 1.5 for pose in c2w[::8])


def make_path(scene: Scene, rng: np.random.Generator, frames: int) -> np.ndarray | None:
    """(frames,4,4) c2w of a valid path in ``scene``, or None when 50 draws all fail."""
    for _ in range(50):
        c2w = _random_path(scene, rng, frames)
        if _path_ok(scene, c2w):
            return c2w
    return None


def make_sequence(seed: int, frames: int) -> tuple[Scene, np.ndarray, np.ndarray]:
    """Scene, normalised intrinsics (4,) = (fx, fy, cx, cy) and c2w (frames,4,4) of a seed."""
    rng = np.random.default_rng(seed)
    fx = rng.uniform(0.7, 0.8)
    while True:
        scene = make_scene(rng)
        c2w = make_path(scene, rng, frames)
        if c2w is not None:
            return scene, np.array([fx, fx, 0.5, 0.5]), c2w


def scene_seed(seed: int, split: str, index: int) -> int:
    """Scene seed of sequence ``index`` of ``split``; independent of the other splits' sizes."""
    return int(np.random.SeedSequence([seed, SPLITS.index(split), index]).generate_state(1)[0])


def pixel_intrinsics(intrinsics: np.ndarray, size: int) -> np.ndarray:
    """(3,3) pixel K at size x size from normalised (fx, fy, cx, cy)."""
    fx, fy, cx, cy = intrinsics
    return np.array([[fx * size, 0, cx * size], [0, fy * size, cy * size], [0, 0, 1.0]])


def timestamps_us(frames: int) -> np.ndarray:
    """(frames,) int64 timestamps in microseconds at FPS."""
    return np.round(np.arange(frames) * 1e6 / FPS).astype(np.int64)


def motion_steps(c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame translation (N-1,) in metres and rotation (N-1,) in degrees of c2w (N,4,4)."""
    trans = np.linalg.norm(np.diff(c2w[:, :3, 3], axis=0), axis=-1)
    rel = np.einsum("nji,njk->nik", c2w[:-1, :3, :3], c2w[1:, :3, :3])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    return trans, np.degrees(np.arccos(cos))


# --------------------------------------------------------------------------- files


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    """uint16 millimetres of a depth map in metres; 0 where invalid or beyond 65.535 m."""
    mm = np.round(depth * 1000.0)
    return np.where((mm > 0) & (mm < 65536), mm, 0).astype(np.uint16)


def _matrix_text(m: np.ndarray) -> str:
    """Rows of a matrix as space-separated numbers."""
    return "\n".join(" ".join(f"{x:.10g}" for x in row) for row in m) + "\n"


def _imwrite(path: Path, image: np.ndarray, params: tuple = ()) -> None:
    """``cv2.imwrite`` that raises where it would return False (a full disk, a missing folder)."""
    if not cv2.imwrite(str(path), image, list(params)):
        raise OSError(f"could not write {path}")


def _write_sequence(job: dict) -> dict:
    """Render one sequence and write it in the requested layouts; returns its meta record
    plus raw per-frame steps and depth quantiles for the set statistics."""
    out, name, split, size, layout = Path(job["out"]), job["name"], job["split"], job["size"], job["layout"]
    scene, intrinsics, c2w = make_sequence(job["scene_seed"], job["frames"])
    K = pixel_intrinsics(intrinsics, size)
    stamps = timestamps_us(len(c2w))
    re10k, scannet = layout in ("re10k", "both"), layout in ("scannet", "both")
    dirs = {}
    if re10k:
        dirs["frames"], dirs["depth"] = out / "frames" / split / name, out / "depth" / split / name
    if scannet:
        root = out / "scannet" / name
        dirs.update(color=root / "color", scannet_depth=root / "depth", pose=root / "pose",
                    intrinsic=root / "intrinsic")
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    quantiles = []
    for i, (t, pose) in enumerate(zip(stamps, c2w)):
        rgb, depth = render(scene, K, pose, size)
        bgr = np.round(rgb[..., ::-1] * 255.0).astype(np.uint8)
        mm = depth_to_mm(depth)
        quantiles.append(np.percentile(depth, [0, 5, 50, 95, 100]))
        if re10k:
            _imwrite(dirs["frames"] / f"{t}.png", bgr)
            _imwrite(dirs["depth"] / f"{t}.png", mm)
        if scannet:
            _imwrite(dirs["color"] / f"{i}.jpg", bgr, (cv2.IMWRITE_JPEG_QUALITY, 95))
            _imwrite(dirs["scannet_depth"] / f"{i}.png", mm)
            (dirs["pose"] / f"{i}.txt").write_text(_matrix_text(pose))
    if re10k:
        w2c = np.linalg.inv(c2w)[:, :3]
        write_camera_file(out / split / f"{name}.txt", f"synthetic://{name}", stamps,
                          np.tile(intrinsics, (len(c2w), 1)), w2c)
    if scannet:
        K4 = np.eye(4)
        K4[:3, :3] = K
        for f in ("intrinsic_color.txt", "intrinsic_depth.txt"):
            (dirs["intrinsic"] / f).write_text(_matrix_text(K4))
    trans, rot = motion_steps(c2w)
    boxes = np.concatenate([scene.centres, scene.halves, scene.yaws[:, None]], 1)
    return {"name": name, "split": split, "scene_seed": job["scene_seed"], "frames": len(c2w),
            "room_size": scene.size.round(4).tolist(), "boxes": boxes.round(4).tolist(),
            "intrinsics": intrinsics.round(10).tolist(),
            "_steps": (trans, rot), "_baseline5": np.linalg.norm(c2w[5:, :3, 3] - c2w[:-5, :3, 3], axis=-1),
            "_depth": np.array(quantiles)}


def _set_stats(records: list[dict]) -> dict:
    """Motion and depth statistics over all sequences: the steps' and 5-frame baselines' median,
    max and percentiles over all of them; ``depth_m`` min / max over all frames, its p5, median
    and p95 the medians of the frames' percentiles."""
    trans = np.concatenate([r["_steps"][0] for r in records])
    rot = np.concatenate([r["_steps"][1] for r in records])
    base = np.concatenate([r["_baseline5"] for r in records])
    depth = np.concatenate([r["_depth"] for r in records])
    return {"step_m": {"median": float(np.median(trans)), "max": float(trans.max())},
            "step_deg": {"median": float(np.median(rot)), "max": float(rot.max())},
            "baseline_gap5_m": {"p5": float(np.percentile(base, 5)), "median": float(np.median(base)),
                                "p95": float(np.percentile(base, 95))},
            "depth_m": {"min": float(depth[:, 0].min()), "p5": float(np.median(depth[:, 1])),
                        "median": float(np.median(depth[:, 2])), "p95": float(np.median(depth[:, 3])),
                        "max": float(depth[:, 4].max())}}


def _prepare_output(out: Path) -> None:
    """Make ``out`` ready for a new set: clears an earlier generated set (complete or cut off),
    refuses other folders, and marks ``out`` as a generated set's with a first ``meta.json``."""
    if out.exists() and any(out.iterdir()) and not (out / "meta.json").exists():
        raise SystemExit(f"{out} is not empty and holds no generated set (meta.json); refusing to write")
    (out / ".complete").unlink(missing_ok=True)
    for sub in (*SPLITS, "frames", "depth", "scannet"):
        shutil.rmtree(out / sub, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "meta.json").write_text(json.dumps({"generator": "datamodules.synthetic", "complete": False}))


def generate(out: str | Path, layout: str = "re10k", num_train: int = 32, num_val: int = 4,
             num_test: int = 8, frames: int = 48, size: int = 128, seed: int = 0,
             workers: int = 2) -> dict:
    """Render and write a full set under ``out``; returns (and writes) meta.json's content.

    Writes ``<out>/.complete`` last. The frames, depths and cameras are a function of the options
    except ``workers`` (``meta.json`` also records the time taken).
    """
    out = Path(out)
    start = time.perf_counter()
    _prepare_output(out)
    counts = dict(zip(SPLITS, (num_train, num_val, num_test)))
    jobs = [{"out": str(out), "split": split, "name": f"{split}_{i:03d}", "size": size,
             "frames": frames, "layout": layout, "scene_seed": scene_seed(seed, split, i)}
            for split in SPLITS for i in range(counts[split])]
    if len({j["scene_seed"] for j in jobs}) != len(jobs):
        raise RuntimeError("scene seeds collide; choose another --seed")
    if workers > 1:
        with Pool(workers) as pool:
            records = list(pool.imap(_write_sequence, jobs))
    else:
        records = [_write_sequence(j) for j in jobs]
    if layout in ("scannet", "both"):
        for split in SPLITS:
            names = [r["name"] for r in records if r["split"] == split]
            (out / "scannet" / f"{split}.txt").write_text("".join(f"{n}\n" for n in names))
    meta = {"generator": "datamodules.synthetic", "complete": True,
            "options": {"layout": layout, "num_train": num_train, "num_val": num_val,
                        "num_test": num_test, "frames": frames, "size": size, "seed": seed},
            "fps": FPS, "world": "metres; y down, floor y=0, room x in [0,W], y in [-H,0], z in [0,L]",
            "stats": _set_stats(records), "seconds": round(time.perf_counter() - start, 1),
            "sequences": [{k: v for k, v in r.items() if not k.startswith("_")} for r in records]}
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    (out / ".complete").touch()
    return meta


# --------------------------------------------------------------------------- preview


def _load_clip(out: Path, layout: str, record: dict, indices: list[int]
               ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """RGB frames (H,W,3) uint8 and depths (H,W) metres at ``indices``, and all c2w (N,4,4)."""
    name, split = record["name"], record["split"]
    if layout == "scannet":
        root = out / "scannet" / name
        c2w = np.stack([np.loadtxt(root / "pose" / f"{i}.txt") for i in range(record["frames"])])
        colour = [root / "color" / f"{i}.jpg" for i in indices]
        depth = [root / "depth" / f"{i}.png" for i in indices]
    else:
        cameras = parse_camera_file(out / split / f"{name}.txt")
        stamps, c2w = cameras.timestamps_us, w2c_to_c2w(cameras.w2c)
        colour = [out / "frames" / split / name / f"{stamps[i]}.png" for i in indices]
        depth = [out / "depth" / split / name / f"{stamps[i]}.png" for i in indices]
    images = [cv2.imread(str(p), cv2.IMREAD_COLOR)[..., ::-1] for p in colour]
    depths = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) / 1000.0 for p in depth]
    return images, depths, c2w


def _draw_top_view(ax, record: dict, c2w: np.ndarray) -> None:
    """Room outline, box footprints and the camera path (x right, z up) on axes ``ax``."""
    w, _, length = record["room_size"]
    ax.plot([0, w, w, 0, 0], [0, 0, length, length, 0], "k-", lw=1.5)
    for cx, _, cz, hx, _, hz, yaw in record["boxes"]:
        corner = np.array([[-hx, 0, -hz], [hx, 0, -hz], [hx, 0, hz], [-hx, 0, hz], [-hx, 0, -hz]])
        xz = _from_box_frame(corner, np.full(5, yaw))[:, [0, 2]] + [cx, cz]
        ax.fill(xz[:, 0], xz[:, 1], color="0.8", ec="0.4", lw=0.5)
    centres = c2w[:, :3, 3]
    ax.plot(centres[:, 0], centres[:, 2], "r-", lw=1.5)
    for pose in c2w[:: max(1, len(c2w) // 6)]:
        fwd = pose[:3, 2] * 0.4
        ax.arrow(pose[0, 3], pose[2, 3], fwd[0], fwd[2], head_width=0.1, color="b", lw=0.8)
    ax.set_aspect("equal")
    ax.set_title(f"top view {w:.1f} x {length:.1f} m", fontsize=8)
    ax.tick_params(labelsize=6)


def preview(out: str | Path, path: str | Path, clips: int = 3) -> None:
    """PNG overview of a generated set: first/last frame and GT depth of a few clips (test split
    first) with a top view of each camera path in its room."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    meta = json.loads((out / "meta.json").read_text())
    records = sorted(meta["sequences"], key=lambda r: r["split"] != "test")[:clips]
    fig, axes = plt.subplots(len(records), 5, figsize=(15, 3.1 * len(records)), squeeze=False)
    for row, record in zip(axes, records):
        last = record["frames"] - 1
        images, depths, c2w = _load_clip(out, meta["options"]["layout"], record, [0, last])
        vmax = max(float(d.max()) for d in depths)
        for k, (img, dep, i) in enumerate(zip(images, depths, [0, last])):
            row[2 * k].imshow(img)
            row[2 * k].set_title(f"{record['name']} frame {i}", fontsize=8)
            shown = row[2 * k + 1].imshow(np.where(dep > 0, dep, np.nan), cmap="turbo", vmin=0, vmax=vmax)
            row[2 * k + 1].set_title(f"GT depth {dep[dep > 0].min():.2f}-{dep.max():.2f} m", fontsize=8)
            fig.colorbar(shown, ax=row[2 * k + 1], fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
        for ax in row[:4]:
            ax.axis("off")
        _draw_top_view(row[4], record, c2w)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- CLI


def main(argv: list[str] | None = None) -> None:
    """Command line entry point (``python -m datamodules.synthetic``)."""
    parser = argparse.ArgumentParser(prog="python -m datamodules.synthetic", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="data/synthetic", help="output folder (default %(default)s)")
    parser.add_argument("--layout", choices=("re10k", "scannet", "both"), default="re10k",
                        help="RealEstate10K layout, ScanNet export layout under <out>/scannet, or both")
    parser.add_argument("--num-train", type=count(1), default=32)
    parser.add_argument("--num-val", type=count(0), default=4)
    parser.add_argument("--num-test", type=count(0), default=8)
    parser.add_argument("--frames", type=count(6), default=48, help="frames per sequence")
    parser.add_argument("--size", type=count(16), default=128, help="image width = height in pixels")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=count(1), default=2, help="processes rendering sequences")
    parser.add_argument("--preview", metavar="PATH",
                        help="write a PNG preview; with a complete set at --out nothing is regenerated")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out}: exists and is not a folder")
    if args.preview is None or not (out / ".complete").exists():
        meta = generate(out, args.layout, args.num_train, args.num_val, args.num_test, args.frames,
                        args.size, args.seed, args.workers)
        s = meta["stats"]
        print(f"wrote {len(meta['sequences'])} sequences x {args.frames} frames to {out} "
              f"in {meta['seconds']:.1f} s; per-frame step {1000 * s['step_m']['median']:.1f} mm / "
              f"{s['step_deg']['median']:.2f} deg (median), depth {s['depth_m']['min']:.2f}-"
              f"{s['depth_m']['max']:.2f} m")
    if args.preview:
        preview(out, args.preview)
        print(f"wrote preview {args.preview}")


if __name__ == "__main__":
    main()
