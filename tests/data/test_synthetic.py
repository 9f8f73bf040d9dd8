"""Synthetic room generator: geometry of the written ground truth, file formats, determinism,
camera paths and texture richness."""

import json

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from datamodules import synthetic as syn
from datamodules.re10k import parse_camera_file, w2c_to_c2w

SIZE, FRAMES, SEED = 128, 12, 3
OPTIONS = dict(num_train=2, num_val=1, num_test=1, frames=FRAMES, size=SIZE, seed=SEED, workers=1)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """A tiny set written in both layouts: (root, meta)."""
    root = tmp_path_factory.mktemp("synthetic")
    return root, syn.generate(root, layout="both", **OPTIONS)


def _frame(root, record, index):
    """RGB (H,W,3) float in [0,1], depth (H,W) metres, c2w (4,4), pixel K (3,3) of one frame."""
    cameras = parse_camera_file(root / record["split"] / f"{record['name']}.txt")
    stamp = cameras.timestamps_us[index]
    folder = f"{record['split']}/{record['name']}/{stamp}.png"
    rgb = cv2.imread(str(root / "frames" / folder))[..., ::-1] / 255.0
    depth = cv2.imread(str(root / "depth" / folder), cv2.IMREAD_UNCHANGED) / 1000.0
    K = syn.pixel_intrinsics(cameras.intrinsics[index], rgb.shape[1])
    return rgb, depth, w2c_to_c2w(cameras.w2c[index]), K


def _backproject(depth, K, c2w):
    """World points (H*W,3) of every pixel centre of a z-depth map (H,W)."""
    h, w = depth.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([xs, ys, np.ones_like(xs)], -1).reshape(-1, 3) @ np.linalg.inv(K).T
    return (rays * depth.reshape(-1, 1)) @ c2w[:3, :3].T + c2w[:3, 3]


def test_layouts_written(generated):
    root, meta = generated
    assert (root / ".complete").is_file() and json.loads((root / "meta.json").read_text()) == meta
    for record in meta["sequences"]:
        split, name = record["split"], record["name"]
        assert len(list((root / "frames" / split / name).glob("*.png"))) == FRAMES
        assert len(list((root / "depth" / split / name).glob("*.png"))) == FRAMES
        scene = root / "scannet" / name
        for folder, ext in (("color", "jpg"), ("depth", "png"), ("pose", "txt")):
            assert sorted(p.name for p in (scene / folder).iterdir()) == sorted(f"{i}.{ext}" for i in range(FRAMES))
        assert cv2.imread(str(scene / "depth" / "0.png"), cv2.IMREAD_UNCHANGED).dtype == np.uint16
    for split, count in zip(syn.SPLITS, (2, 1, 1)):
        assert len((root / "scannet" / f"{split}.txt").read_text().split()) == count


def test_gt_depth_and_pose_explain_the_motion(generated):
    """Warping the last frame into the first with GT depth and pose nearly reproduces it."""
    root, meta = generated
    for record in meta["sequences"]:
        target, depth, c2w_t, K = _frame(root, record, 0)
        source, _, c2w_s, _ = _frame(root, record, FRAMES - 1)
        points_s = (np.linalg.inv(c2w_s) @ np.c_[_backproject(depth, K, c2w_t), np.ones(SIZE * SIZE)].T)[:3]
        pix = K @ points_s
        x, y = pix[0] / pix[2], pix[1] / pix[2]
        grid = torch.tensor(np.stack([(2 * x + 1) / SIZE - 1, (2 * y + 1) / SIZE - 1], -1)).reshape(1, SIZE, SIZE, 2)
        image = torch.tensor(source.copy()).permute(2, 0, 1)[None]
        warped = F.grid_sample(image, grid, align_corners=False)[0].permute(1, 2, 0).numpy()
        valid = ((np.abs(grid[0].numpy()) < 1).all(-1) & (depth > 0)).reshape(SIZE, SIZE)
        assert valid.mean() > 0.5
        warp_error = np.abs(warped - target)[valid].mean()
        still_error = np.abs(source - target)[valid].mean()
        assert warp_error < 0.3 * still_error, (record["name"], warp_error, still_error)


def test_camera_files_round_trip(generated):
    root, meta = generated
    for record in meta["sequences"]:
        _, intrinsics, c2w = syn.make_sequence(record["scene_seed"], FRAMES)
        cameras = parse_camera_file(root / record["split"] / f"{record['name']}.txt")
        assert cameras.url == f"synthetic://{record['name']}"
        np.testing.assert_array_equal(cameras.timestamps_us, np.round(np.arange(FRAMES) * 1e6 / 30))
        np.testing.assert_allclose(cameras.intrinsics, np.tile(intrinsics, (FRAMES, 1)), atol=1e-9)
        np.testing.assert_allclose(w2c_to_c2w(cameras.w2c), c2w, atol=1e-7)
        scene = root / "scannet" / record["name"]
        poses = np.stack([np.loadtxt(scene / "pose" / f"{i}.txt") for i in range(FRAMES)])
        np.testing.assert_allclose(poses, c2w, atol=1e-7)
        for name in ("intrinsic_color.txt", "intrinsic_depth.txt"):
            K = np.loadtxt(scene / "intrinsic" / name)
            np.testing.assert_allclose(K[:3, :3], syn.pixel_intrinsics(intrinsics, SIZE), atol=1e-7)
        assert 0.7 <= intrinsics[0] <= 0.8 and intrinsics[0] == intrinsics[1]
        np.testing.assert_array_equal(intrinsics[2:], [0.5, 0.5])


def test_same_seed_same_set_and_disjoint_splits(generated, tmp_path):
    root, meta = generated
    only_train = {**OPTIONS, "num_val": 0, "num_test": 0, "workers": 2}
    again = syn.generate(tmp_path / "again", **only_train)
    other = syn.generate(tmp_path / "other", **{**only_train, "seed": SEED + 1, "num_train": 1})
    assert again["sequences"] == [r for r in meta["sequences"] if r["split"] == "train"]
    files = sorted(p.relative_to(root) for p in (root / "frames" / "train").rglob("*.png"))
    assert len(files) == 2 * FRAMES
    assert all((root / f).read_bytes() == (tmp_path / "again" / f).read_bytes() for f in files)
    first = "frames/train/train_000/0.png"
    assert (root / first).read_bytes() != (tmp_path / "other" / first).read_bytes()
    seeds = {split: {syn.scene_seed(SEED, split, i) for i in range(500)} for split in syn.SPLITS}
    assert all(len(s) == 500 for s in seeds.values())
    assert not (seeds["train"] & seeds["val"] or seeds["train"] & seeds["test"] or seeds["val"] & seeds["test"])


@pytest.mark.parametrize("index", range(8))
def test_camera_stays_in_free_space_with_bounded_smooth_motion(index):
    scene, _, c2w = syn.make_sequence(syn.scene_seed(11, "train", index), 48)
    centres = c2w[:, :3, 3]
    assert syn.clearance(scene, centres).min() >= syn.MIN_CLEARANCE
    assert (centres >= scene.lo).all() and (centres <= scene.hi).all()
    trans, rot = syn.motion_steps(c2w)
    assert trans.max() <= syn.MAX_STEP_M and rot.max() <= syn.MAX_STEP_DEG
    assert 0.015 < np.median(trans) < 0.065
    baseline = np.linalg.norm(centres[5:] - centres[:-5], axis=-1)
    assert 0.07 < np.median(baseline) < 0.32
    rotations = c2w[:, :3, :3]
    np.testing.assert_allclose(rotations @ np.swapaxes(rotations, 1, 2), np.tile(np.eye(3), (48, 1, 1)), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-9)
    velocity = np.diff(centres, axis=0)
    assert np.linalg.norm(np.diff(velocity, axis=0), axis=-1).max() < 0.003  # smooth, no jerks
    assert np.abs(velocity[:, 1]).max() < 0.001  # walking height, almost no vertical motion


def test_depth_is_z_depth_on_the_hit_surface(generated):
    """Points back-projected with the depth as z lie on scene surfaces; read as ray length
    they do not (off-axis pixels land in front of the surface)."""
    root, meta = generated
    for record in meta["sequences"]:
        scene, _, _ = syn.make_sequence(record["scene_seed"], FRAMES)
        for index in (0, FRAMES - 1):
            _, depth, c2w, K = _frame(root, record, index)
            assert (depth > 0).all() and 0.2 < depth.min() and depth.max() < 20
            points = _backproject(depth, K, c2w)
            assert syn.surface_distance(scene, points).max() < 2e-3
            rays = np.c_[np.mgrid[0:SIZE, 0:SIZE][::-1].reshape(2, -1).T, np.ones(SIZE * SIZE)] @ np.linalg.inv(K).T
            as_length = _backproject(depth / np.linalg.norm(rays, axis=-1).reshape(SIZE, SIZE), K, c2w)
            corner = np.linalg.norm(rays, axis=-1) > 1.2
            assert np.median(syn.surface_distance(scene, as_length[corner])) > 0.05


def test_frames_are_textured_everywhere(generated):
    """Almost no 8x8 patch is flat (luma std < 0.02), so photometric losses see gradients."""
    root, meta = generated
    for record in meta["sequences"]:
        for index in range(0, FRAMES, 4):
            rgb, _, _, _ = _frame(root, record, index)
            luma = rgb @ np.array([0.299, 0.587, 0.114])
            flat = luma.reshape(SIZE // 8, 8, SIZE // 8, 8).std(axis=(1, 3)) < 0.02
            assert flat.mean() < 0.25, (record["name"], index, flat.mean())


def test_preview_reuses_a_complete_set(generated, tmp_path):
    root, _ = generated
    before = (root / "meta.json").stat().st_mtime_ns
    syn.main(["--out", str(root), "--preview", str(tmp_path / "preview.png")])
    assert (root / "meta.json").stat().st_mtime_ns == before
    assert cv2.imread(str(tmp_path / "preview.png")).shape[2] == 3


def test_refuses_to_overwrite_a_foreign_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(SystemExit, match="no generated set"):
        syn.generate(tmp_path, num_train=1, num_val=0, num_test=0, frames=6, size=16, workers=1)
    assert (tmp_path / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize(
    "flag, value, message",
    [("--num-train", "0", "argument --num-train: must be a whole number of at least 1, got '0'"),
     ("--num-test", "-1", "argument --num-test: must be a whole number of at least 0, got '-1'"),
     ("--size", "-5", "argument --size: must be a whole number of at least 16, got '-5'"),
     ("--frames", "5", "argument --frames: must be a whole number of at least 6, got '5'")],
)
def test_bad_generator_arguments_are_refused_before_writing(tmp_path, capsys, flag, value, message):
    from datamodules.synthetic import main

    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "out"), flag, value])
    assert message in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_a_generation_cut_off_after_its_first_sequence_can_be_run_again(tmp_path, monkeypatch):
    calls = []

    def cut_off(job):
        if calls:
            raise KeyboardInterrupt
        calls.append(job)
        return write_sequence(job)

    write_sequence = syn._write_sequence
    monkeypatch.setattr(syn, "_write_sequence", cut_off)
    options = dict(num_train=2, num_val=0, num_test=0, frames=6, size=16, workers=1)
    with pytest.raises(KeyboardInterrupt):
        syn.generate(tmp_path / "set", **options)
    assert not (tmp_path / "set" / ".complete").exists() and (tmp_path / "set" / "train").is_dir()
    monkeypatch.setattr(syn, "_write_sequence", write_sequence)
    meta = syn.generate(tmp_path / "set", **options)
    assert meta["complete"] and len(meta["sequences"]) == 2 and (tmp_path / "set" / ".complete").exists()


def test_a_frame_that_cannot_be_written_stops_the_generation(tmp_path, monkeypatch):
    monkeypatch.setattr(syn.cv2, "imwrite", lambda *args: False)
    with pytest.raises(OSError, match=r"could not write .*train_000.*\.png"):
        syn.generate(tmp_path / "set", num_train=1, num_val=0, num_test=0, frames=6, size=16, workers=1)
    assert not (tmp_path / "set" / ".complete").exists()
