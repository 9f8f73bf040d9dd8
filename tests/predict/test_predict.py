"""predict.py end to end with a tiny checkpoint: every output, frame counts and sizes, bad input."""

import json
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from predict_utils import predict_config, write_video

from mononerf.evaluation.io import read_tum
from mononerf.predict.errors import PredictError
from mononerf.predict.pipeline import predict

ROOT = Path(__file__).resolve().parents[2]


def run(out, checkpoint, inputs, *overrides):
    return predict(predict_config(out, f"input={inputs}", f"ckpt_path={checkpoint}", "path_frames=6", *overrides))


def test_video_writes_every_output(tmp_path, tiny_checkpoint, scene_video):
    summary = run(tmp_path / "out", tiny_checkpoint, scene_video, "viewer=true")
    out = tmp_path / "out"
    names = [f"frame{i:06d}" for i in (0, 3, 6, 9, 12, 15)]  # 30 fps -> 10 fps
    assert summary["frames"] == 6 and summary["frame"] == 3 and summary["working_size"] == [64, 64]
    for name in names:
        depth = iio.imread(out / "depth" / f"{name}.png")
        assert depth.shape == (64, 64) and depth.dtype == np.uint16
        assert 200 <= depth.min() and depth.max() <= 20000  # millimetres of the [0.2, 20] range
        assert iio.imread(out / "depth_preview" / f"{name}.png").shape == (64, 64, 3)
    stamps, c2w = read_tum(out / "trajectory.txt")
    assert torch.allclose(stamps, torch.tensor([0, 3, 6, 9, 12, 15], dtype=torch.float64) / 30)
    assert torch.allclose(c2w[0], torch.eye(4, dtype=torch.float64), atol=1e-9)
    assert iio.imread(out / "trajectory.png").ndim == 3
    video = iio.imread(out / "novel_views" / "swing.mp4", plugin="FFMPEG")
    assert video.shape == (6, 64, 64, 3)
    sheet = iio.imread(out / "novel_views" / "swing_sheet.png")
    assert sheet.shape == (2 * 64 + 2, 4 * 64 + 6, 3)
    depth_sheet = iio.imread(out / "depth_sheet.png")  # all 6 frames in one row, each above its preview
    assert depth_sheet.shape == (2 * 64, 6 * 64 + 5 * 2, 3)
    for k, name in enumerate(names):
        assert (depth_sheet[64:, k * 66 : k * 66 + 64] == iio.imread(out / "depth_preview" / f"{name}.png")).all()
        assert depth_sheet[:64, k * 66 : k * 66 + 64].std() > 0  # the frame
    layers = sorted((out / "viewer" / "layers").glob("*.png"))
    assert len(layers) == 4 and iio.imread(layers[0]).shape == (64, 64, 4)
    meta = json.loads((out / "viewer" / "mpi.json").read_text())
    assert len(meta["depths"]) == 4 and meta["depths"] == sorted(meta["depths"])
    assert "guess from a 60 deg" in summary["intrinsics"] and summary["pose_reliable"]
    assert 0 < summary["photometric_error"] < 1
    written = json.loads((out / "summary.json").read_text())["files"]
    assert len(written["depth"]) == len(written["depth_preview"]) == 6
    assert all(Path(p).is_file() for group in written.values() for p in ([group] if isinstance(group, str) else group))


def test_hololens_folder_with_its_camera_file(tmp_path, tiny_checkpoint, shared_data):
    root = shared_data / "hololens_re10k"
    folder = root / "frames" / "test" / "hololens000"
    summary = run(tmp_path, tiny_checkpoint, folder, f"camera_file={root / 'test' / 'hololens000.txt'}",
                  "path=trajectory", "frame=0")
    stems = sorted((p.stem for p in folder.glob("*.png")), key=int)
    assert summary["frames"] == 30 and summary["kind"] == "folder"
    assert [Path(p).stem for p in summary["files"]["depth"]] == stems
    assert len(read_tum(tmp_path / "trajectory.txt")[0]) == 30
    assert iio.imread(tmp_path / "novel_views" / "trajectory.mp4", plugin="FFMPEG").shape == (30, 64, 64, 3)
    assert summary["intrinsics"].startswith("camera file") and summary["pose_reliable"]


def test_single_image_gives_depth_and_novel_views_only(tmp_path, tiny_checkpoint, shared_data):
    image = shared_data / "hololens_re10k" / "frames" / "test" / "hololens000" / "300000.png"
    summary = run(tmp_path, tiny_checkpoint, image, "path=zoom", "intrinsics=[495.6,495.5,269.5,169.2]")
    assert summary["frames"] == 1 and "trajectory" not in summary["files"] and "photometric_error" not in summary
    assert (tmp_path / "depth" / "300000.png").is_file()
    assert iio.imread(tmp_path / "novel_views" / "zoom.mp4", plugin="FFMPEG").shape[0] == 6
    assert summary["intrinsics"].startswith("given intrinsics: fx=495.6")
    with pytest.raises(PredictError, match="needs a video of at least 3 frames"):
        run(tmp_path / "again", tiny_checkpoint, image, "finetune_steps=1")


def test_a_much_smaller_input_than_the_working_size_is_flagged(tmp_path, tiny_checkpoint, scene_frames):
    small, full = tmp_path / "small.png", tmp_path / "full.png"
    iio.imwrite(small, np.ascontiguousarray(scene_frames[0][::8, ::8]))  # 8x8 for the checkpoint's 64x64
    iio.imwrite(full, scene_frames[0])
    summary = run(tmp_path / "small", tiny_checkpoint, small, "fov_deg=60")
    assert summary["input_warning"] == "the 8x8 input is enlarged 8x to the working 64x64: depth and views are those of a blurred image"
    assert "input_warning" not in run(tmp_path / "full", tiny_checkpoint, full, "fov_deg=60")


def test_size_gives_another_working_resolution(tmp_path, tiny_checkpoint, scene_frames):
    image = tmp_path / "frame.png"
    iio.imwrite(image, scene_frames[0])
    summary = run(tmp_path / "out", tiny_checkpoint, image, "size=[96,128]")  # the checkpoint's is 64x64
    assert summary["working_size"] == [96, 128]
    assert iio.imread(tmp_path / "out" / "depth" / "frame.png").shape == (96, 128)


def test_finetuning_reports_before_and_after(tmp_path, tiny_checkpoint, scene_video):
    before = torch.load(tiny_checkpoint, map_location="cpu", weights_only=False)["state_dict"]
    summary = run(tmp_path, tiny_checkpoint, scene_video, "finetune_steps=2", "lr=1e-3", "max_frames=4")
    result = summary["finetune"]
    assert result["steps"] == 2 and np.isfinite(result["loss_last"])
    assert result["photometric_error_before"] != result["photometric_error_after"]
    after = torch.load(tiny_checkpoint, map_location="cpu", weights_only=False)["state_dict"]
    assert all(torch.equal(before[k], after[k]) for k in before)  # the checkpoint file is left alone


def test_static_video_flags_the_pose(tmp_path, tiny_checkpoint, scene_frames):
    video = write_video(tmp_path / "still.mp4", [scene_frames[0]] * 9)
    summary = run(tmp_path / "out", tiny_checkpoint, video)
    assert summary["pose_reliable"] is False and "barely change" in summary["pose_warning"]
    assert (tmp_path / "out" / "trajectory.txt").is_file()


def test_bad_input_raises_one_line(tmp_path, tiny_checkpoint, scene_frames, scene_video):
    short = write_video(tmp_path / "short.mp4", scene_frames[:4])  # 4 frames at 30 fps -> 2 at 10 fps
    folder, tiny_folder = tmp_path / "frames", tmp_path / "two_frames"
    for index, frame in enumerate(scene_frames[:4]):
        for target in (folder, tiny_folder) if index < 2 else (folder,):
            target.mkdir(exist_ok=True)
            iio.imwrite(target / f"{index:03d}.png", frame)
    checkpoint = torch.load(tiny_checkpoint, map_location="cpu", weights_only=False)
    checkpoint["hyper_parameters"]["net"]["depth_encoder"] = {"width": 1.0}
    torch.save(checkpoint, tmp_path / "wider.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"junk")
    checkpoint["callbacks"] = {"custom": Path("/elsewhere")}  # an object weights-only loading refuses to build
    torch.save(checkpoint, tmp_path / "pickled.ckpt")
    cases = [
        ((short,), r"2 frame\(s\) kept \(fps=10\), the camera trajectory needs at least 3; raise fps,"),
        ((short, "max_frames=2"), r"2 frame\(s\) kept \(fps=10, max_frames=2\), .*; raise fps or max_frames,"),
        ((folder, "max_frames=2"), r"2 frame\(s\) kept \(max_frames=2\), .*; raise max_frames,"),
        ((tiny_folder,), r"2 frame\(s\) kept \(every image of the folder\), .*; add frames,"),
        ((scene_video, "intrinsics=[1,2,3]"), "expected four numbers"),
        ((scene_video, "frame=6"), r"frame=6: must be in 0\.\.5"),
        ((scene_video, "path=orbit"), "path=orbit"),
    ]
    for (inputs, *overrides), problem in cases:
        with pytest.raises(PredictError, match=problem):
            run(tmp_path, tiny_checkpoint, inputs, *overrides)
    for checkpoint, problem in ((tmp_path / "wider.ckpt", "incompatible"), (tmp_path / "junk.ckpt", "not a readable"),
                                (tmp_path / "pickled.ckpt", "holds objects other than tensors and plain values")):
        with pytest.raises(PredictError, match=problem) as info:
            run(tmp_path, checkpoint, scene_video)
        assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "override, problem",
    [
        ("finetune_steps=abc", "finetune_steps=abc: must be an integer >= 0"),
        ("max_frames=2.5", "max_frames=2.5: must be a positive integer or null"),
        ("lr=abc", "lr=abc: must be a positive number"),
        ("finetune_batch_size=0", "finetune_batch_size=0: must be an integer >= 1"),
        ("path_scale=-1", "path_scale=-1: must be a positive number"),
        ("video_fps=0", "video_fps=0: must be a positive frame rate"),
        ("static_threshold=abc", "static_threshold=abc: must be a number >= 0"),
        ("fov_deg=175", "fov_deg=175: must be in 1..170 degrees"),  # FOV_RANGE_DEG, as for given intrinsics
        ("fov_deg=0.5", "fov_deg=0.5: must be in 1..170 degrees"),
        ("device=gpu", "device=gpu: must be auto, cpu, cuda or cuda:N"),
        ("input=/nonexistent/clip.mp4", "input=/nonexistent/clip.mp4: no such file or folder"),
    ],
)
def test_options_are_checked_before_the_checkpoint_is_read(tmp_path, scene_video, override, problem):
    with pytest.raises(PredictError, match=problem):  # the checkpoint does not exist: it is never read
        run(tmp_path / "out", tmp_path / "missing.ckpt", scene_video, override)


def test_an_earlier_prediction_is_kept_unless_overwritten(tmp_path, tiny_checkpoint, scene_video, capsys):
    out = tmp_path / "out"
    run(out, tiny_checkpoint, scene_video, "clip_gap=5")
    assert "clip_gap=5 needs 11 kept frames, there are 6: clips use clip_gap=2" in capsys.readouterr().out
    with pytest.raises(PredictError, match="holds an earlier prediction .*depth.*summary.json.*overwrite=true"):
        run(out, tiny_checkpoint, scene_video, "max_frames=4")
    summary = run(out, tiny_checkpoint, scene_video, "max_frames=4", "overwrite=true")
    assert summary["frames"] == 4 and len(list((out / "depth").iterdir())) == 4


def test_command_line(tmp_path, tiny_checkpoint, scene_video):
    command = [sys.executable, "predict.py", f"input={scene_video}", f"ckpt_path={tiny_checkpoint}",
               f"out={tmp_path / 'cli'}", "path_frames=4", "intrinsics=60,60,32,32"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    assert "intrinsics: given intrinsics: fx=60.0" in done.stdout and "trajectory.txt" in done.stdout
    log = (tmp_path / "cli" / "predict.log").read_text()  # the messages, once each, without the table
    assert log.count("intrinsics: given intrinsics: fx=60.0") == 1 and "written to" in log
    overrides = (tmp_path / "cli" / ".hydra" / "overrides.yaml").read_text()
    assert "path_frames=4" in overrides
    failed = subprocess.run([*command, "fps=0"], cwd=ROOT, capture_output=True, text=True)
    assert failed.returncode != 0 and "Traceback" not in failed.stderr
    assert failed.stderr.strip().splitlines() == ["error: fps=0: must be a positive frame rate or null"]
    assert (tmp_path / "cli" / "predict.log").read_text().strip().endswith("error: fps=0: must be a positive frame rate or null")
    assert (tmp_path / "cli" / ".hydra" / "overrides.yaml").read_text() == overrides  # the refused run's is not recorded


def test_depth_sheet_shows_evenly_spaced_frames_above_their_depth(tmp_path):
    from mononerf.predict.outputs import disparity_range, write_depth_sheet

    count, h, w = 30, 8, 10
    images = torch.arange(count, dtype=torch.float32).div(255).view(count, 1, 1, 1).expand(count, 3, h, w)
    depths = torch.linspace(0.5, 5.0, count).view(count, 1, 1, 1).expand(count, 1, h, w)
    write_depth_sheet(tmp_path / "sheet.png", images, depths, disparity_range(depths))
    sheet = iio.imread(tmp_path / "sheet.png")
    assert sheet.shape == (2 * (2 * h) + 2, 8 * w + 7 * 2, 3)  # 16 of 30 frames, 8 columns
    tiles = [sheet[r * (2 * h + 2) : r * (2 * h + 2) + 2 * h, c * (w + 2) : c * (w + 2) + w] for r in range(2) for c in range(8)]
    frames = [int(tile[:h, :, 0].mean()) for tile in tiles]
    assert frames == torch.linspace(0, count - 1, 16).round().long().tolist()  # the first and the last included
    near, far = tiles[0][h:], tiles[-1][h:]  # turbo: near (high disparity) red, far blue
    assert near[..., 0].mean() > near[..., 2].mean() and far[..., 2].mean() > far[..., 0].mean()


@pytest.mark.parametrize("count", [1, 5])
def test_contact_sheet_leaves_white_gaps_and_empty_cells(tmp_path, count):
    from mononerf.predict.outputs import write_contact_sheet

    h, w = 6, 7
    levels = torch.arange(count) * 40 + 20
    images = (levels / 255).view(count, 1, 1, 1).expand(count, 3, h, w)
    write_contact_sheet(tmp_path / "sheet.png", images, count=8, columns=4)
    sheet = iio.imread(tmp_path / "sheet.png")[..., 0].astype(int)
    rows, columns = -(-count // 4), min(count, 4)
    assert sheet.shape == (rows * (h + 2) - 2, columns * (w + 2) - 2)
    for k in range(rows * columns):
        top, left = (k // 4) * (h + 2), (k % 4) * (w + 2)
        expected = int(levels[k]) if k < count else 255  # an empty cell is white
        assert (sheet[top : top + h, left : left + w] == expected).all()
    if count > 1:
        assert (sheet[h : h + 2] == 255).all() and (sheet[:, w : w + 2] == 255).all()
