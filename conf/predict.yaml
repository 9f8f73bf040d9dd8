# Root config of `python predict.py input=<video | image folder | image> ckpt_path=<ckpt> [key=value ...]`.
# What it writes and how: README.md, "Use it on your own video"; code in mononerf/predict/.
defaults:
  - _self_
  - paths: default

task_name: predict
run_name: ${now:%Y-%m-%d_%H-%M-%S}
input: ???               # video file (mp4, mov, avi, mkv, webm, m4v), folder of images, or one image
ckpt_path: ???           # MonoNeRFModule checkpoint of train.py
out: ${paths.log_dir}/${task_name}/${run_name}
overwrite: false         # an `out` holding an earlier prediction is refused; true replaces its outputs
device: auto             # auto (CUDA if available, else CPU) | cpu | cuda | cuda:N

# frames
fps: 10                  # frames kept per second of video (null: every frame)
input_fps: null          # frame rate of an image folder (null: every image kept, timestamps at `fps`)
max_frames: null         # keep only the first N kept frames
size: null               # working [H, W] (multiples of 32); null: the checkpoint's training resolution

# camera: intrinsics, else camera_file, else the fov_deg guess
intrinsics: null         # fx,fy,cx,cy in pixels at the input resolution; all < 2: normalised (fx, cx by W; fy, cy by H)
camera_file: null        # RealEstate10K camera file: intrinsics of its first camera line
fov_deg: 60              # horizontal field of view guess: square pixels, principal point at the centre

# outputs
depth_source: rendered   # rendered (the MPI depth, as evaluated) | monocular (the depth-encoder head)
frame: null              # kept-frame index of the novel views and the viewer (null: the middle one)
path: swing              # novel-view camera path: zoom | swing | trajectory
path_frames: 48          # poses of the zoom and swing paths
path_scale: 0.1          # zoom / swing motion as a fraction of the frame's median depth
video_fps: 24
viewer: false            # also export the frame's multiplane image with an HTML viewer
static_threshold: 0.01   # median mean-absolute frame difference below which the pose is flagged unreliable
batch_size: 8

# test-time fine-tuning on the clip's 3-frame clips (i - clip_gap, i, i + clip_gap)
finetune_steps: 0
lr: 1.0e-4
clip_gap: 1
finetune_batch_size: 2
seed: 0

hydra:
  run:
    dir: ${out}
  output_subdir: null    # .hydra/ is written once out= is accepted (mononerf/run_config.py)
  job:
    chdir: false
  job_logging:
    loggers:
      mononerf.predict.report:   # the console messages (printed by rich) also go to predict.log
        handlers: [file]
        propagate: false
