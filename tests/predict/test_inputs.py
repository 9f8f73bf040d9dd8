"""Reading inputs and choosing intrinsics: subsampling, order, sizes, and one-line errors."""

import logging
import math

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from predict_utils import write_video

from datamodules.re10k import parse_camera_file
from datamodules.transforms import pixel_intrinsics
from mononerf.predict.checkpoint import working_size
from mononerf.predict.errors import PredictError
from mononerf.predict.inputs import decoded, keep_at_rate, read_frames
from mononerf.predict.intrinsics import choose_intrinsics, fov_intrinsics, parse_intrinsics, working_K


def kept(count, source_fps, fps):
    return [i for i, _ in keep_at_rate(range(count), source_fps, fps)]


def test_keep_at_rate():
    assert kept(10, 30, 10) == [0, 3, 6, 9]
    assert kept(7, 25, 10) == [0, 3, 5]  # the first frame at or after 0, 0.1, 0.2 s
    assert kept(5, 30, None) == kept(5, 30, 60) == [0, 1, 2, 3, 4]


def test_video_subsampled_resized_and_limited(scene_video):
    frames = read_frames(scene_video, (32, 64), fps=10)
    assert frames.kind == "video" and frames.source_hw == (64, 64)
    assert frames.images.shape == (6, 3, 32, 64) and frames.images.dtype == torch.float32
    assert frames.names == [f"frame{i:06d}" for i in (0, 3, 6, 9, 12, 15)]
    assert torch.allclose(frames.timestamps, torch.tensor([0, 3, 6, 9, 12, 15], dtype=torch.float64) / 30)
    assert len(read_frames(scene_video, (64, 64), fps=10, max_frames=4).images) == 4
    assert len(read_frames(scene_video, (64, 64), fps=None).images) == 16


def test_folder_in_natural_order_and_single_image(tmp_path, scene_frames):
    for index in (10, 9, 100):
        iio.imwrite(tmp_path / f"f{index}.png", scene_frames[0])
    (tmp_path / "notes.txt").write_text("not an image")
    frames = read_frames(tmp_path, (64, 64))
    assert frames.kind == "folder" and frames.names == ["f9", "f10", "f100"]
    assert len(read_frames(tmp_path, (64, 64), fps=10, input_fps=20).images) == 2
    single = read_frames(tmp_path / "f9.png", (32, 32))
    assert single.kind == "image" and single.images.shape == (1, 3, 32, 32)


def test_unusable_inputs_raise_one_line(tmp_path, scene_frames):
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"\x00not a video" * 100)
    (tmp_path / "empty").mkdir()
    (tmp_path / "sizes").mkdir()
    iio.imwrite(tmp_path / "sizes" / "a.png", scene_frames[0])
    iio.imwrite(tmp_path / "sizes" / "b.png", scene_frames[0][:32])
    (tmp_path / "clip.xyz").write_text("?")
    (tmp_path / "blank.mp4").write_bytes(b"")
    (tmp_path / "stems").mkdir()
    for name in ("a.png", "a.jpg"):
        iio.imwrite(tmp_path / "stems" / name, scene_frames[0])
    (tmp_path / "corrupt").mkdir()
    iio.imwrite(tmp_path / "corrupt" / "a.png", scene_frames[0])
    (tmp_path / "corrupt" / "b.png").write_bytes(b"\x89PNG not really")
    cases = {
        tmp_path / "missing.mp4": "no such file",
        broken: "cannot read the video",
        tmp_path / "blank.mp4": "the file is empty",
        tmp_path / "empty": "holds no images",
        tmp_path / "sizes": "share one size",
        tmp_path / "clip.xyz": r"not a video \(.mp4.*\), image \(.png.*\.ppm.*\) or folder",
        tmp_path / "stems": "a.jpg and a.png share the name a, which names their outputs",
        tmp_path / "corrupt": "b.png",
    }
    for path, problem in cases.items():
        with pytest.raises(PredictError, match=problem) as info:
            read_frames(path, (64, 64))
        assert str(path) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(PredictError) as info:  # one image: its path once
        read_frames(tmp_path / "corrupt" / "b.png", (64, 64))
    assert str(info.value).count("b.png") == 1
    assert "The recording" not in str(pytest.raises(PredictError, read_frames, broken, (64, 64)).value)


def test_a_video_ending_before_its_header_says_is_logged(tmp_path, scene_frames, caplog):
    video = write_video(tmp_path / "clip.mp4", scene_frames[:6])
    with caplog.at_level(logging.WARNING, logger="mononerf.predict.inputs"):
        assert len(list(decoded(video, 6))) == 6 and not caplog.records
        assert len(list(decoded(video, 30))) == 6
    assert "ended after 6 frames, its header gives about 30" in caplog.text


def test_zero_frame_video(tmp_path, scene_frames):
    video = write_video(tmp_path / "one.mp4", scene_frames[:1])
    video.write_bytes(video.read_bytes()[:200])  # header only
    with pytest.raises(PredictError, match="video"):
        read_frames(video, (64, 64))


def test_pixel_and_normalised_intrinsics_agree():
    hw = (360, 540)
    pixels = parse_intrinsics("500,480,270,180", hw)
    assert np.allclose(pixels, [500 / 540, 480 / 360, 0.5, 0.5])
    assert np.allclose(parse_intrinsics([0.9, 1.3, 0.5, 0.5], hw), [0.9, 1.3, 0.5, 0.5])
    K = working_K(pixels, hw, (0, 0, 360, 540), (64, 96))
    assert torch.allclose(K, torch.tensor([[500 * 96 / 540, 0, 270 * 96 / 540], [0, 480 * 64 / 360, 180 * 64 / 360],
                                           [0, 0, 1]]), atol=1e-4)


@pytest.mark.parametrize("value", ["500,480,270", "a,b,c,d", "0,480,270,180", "500;480;270;180x", 500])
def test_wrong_intrinsics_format(value):
    with pytest.raises(PredictError, match="intrinsics=.*fx,fy,cx,cy"):
        parse_intrinsics(value, (360, 540))


@pytest.mark.parametrize(
    "value, problem",
    [
        ("1.2,1.6,272,184", "1.2 px gives a 179.49 deg horizontal field of view"),  # normalised focals, pixel centre
        ("500,500,-270,180", "principal point cx=-270.0 cy=180.0 px lies outside the 360x540"),
        ("1400,1400,960,540", "principal point cx=960.0 cy=540.0 px lies outside"),  # another camera's pixels
        ("100000,100000,270,180", "0.31 deg horizontal field of view"),
    ],
)
def test_implausible_intrinsics_are_refused(value, problem):
    with pytest.raises(PredictError, match=f"intrinsics={value}: .*{problem}.*in pixels at the input resolution"):
        choose_intrinsics(value, None, 60, (360, 540))


def test_unusable_camera_files_are_named_with_the_problem(tmp_path):
    pose = " 1 0 0 0 0 1 0 0 0 0 1 0"
    cases = {
        "negative.txt": (f"https://example\n300000 -0.9 0.9 0.5 0.5 0 0{pose}\n", r"negative.txt:2: fx fy cx cy must be .* got -0.9"),
        "words.txt": (f"300000 a b c d 0 0{pose}\n", r"words.txt:1: fx fy cx cy must be numbers"),
        "pixels.txt": (f"300000 900 900 270 180 0 0{pose}\n", "principal point .* outside .* normalised intrinsics"),
        "short.txt": (f"https://example\n300000 0.9 0.9 0.5 0.5 0 0{pose[:-6]}\n300000 0.9 0.9 0.5 0.5 0 0{pose}\n",
                      r"short.txt:2: a camera line has 19 numbers .* got 16"),
    }
    for name, (text, problem) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(PredictError, match=problem):
            choose_intrinsics(None, tmp_path / name, 60, (360, 540))
    (tmp_path / "binary.txt").write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(PredictError, match="binary.txt: not a text file"):
        choose_intrinsics(None, tmp_path / "binary.txt", 60, (360, 540))
    with pytest.raises(PredictError, match="is a folder"):
        choose_intrinsics(None, tmp_path, 60, (360, 540))


def test_camera_file_and_field_of_view(shared_data):
    camera_file = shared_data / "hololens_re10k" / "test" / "hololens000.txt"
    norm, origin = choose_intrinsics(None, camera_file, 60, (360, 540))
    assert np.allclose(norm, parse_camera_file(camera_file).intrinsics[0])
    assert origin.startswith("camera file") and "fx=495.6" in origin
    guess = fov_intrinsics(60, (360, 540))
    K = pixel_intrinsics(guess, (360, 540), (0, 0, 360, 540), (360, 540))
    assert K[0, 0] == pytest.approx(270 / math.tan(math.radians(30))) and K[1, 1] == pytest.approx(K[0, 0])
    assert "60 deg" in choose_intrinsics(None, None, 60, (360, 540))[1]
    with pytest.raises(PredictError, match="not both"):
        choose_intrinsics("1,1,0.5,0.5", camera_file, 60, (360, 540))
    with pytest.raises(PredictError, match="no RealEstate10K camera line"):
        choose_intrinsics(None, shared_data / "hololens_re10k" / "SOURCES.md", 60, (360, 540))


def test_working_size_takes_what_the_networks_take():
    assert working_size([64, 96], "size=[64, 96]") == (64, 96)
    for bad in ([60, 64], [32, 64], [0, 64]):
        with pytest.raises(PredictError, match=r"size=.*: H and W must be positive multiples of 32 .* at least 64, got"):
            working_size(bad, f"size={bad}")
    with pytest.raises(PredictError, match="expected \\[H, W\\]"):
        working_size([64, 64, 64], "size=[64, 64, 64]")
