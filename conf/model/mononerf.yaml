# MonoNeRF autoencoder (mononerf/models/mononerf.py). CPU-sized defaults; experiment/paper_*.yaml
# set the paper's 64 planes.
num_planes: 16            # D, planes uniform in disparity over [1/max_depth, 1/min_depth]
min_depth: 0.2
max_depth: 20.0
num_scales: 4             # decoder scales rendered and supervised in training
min_valid_planes: 2       # a target pixel counts in the loss when >= this many planes project inside the source
source_blending: true     # visible plane colours come from the source image (decoder paints occluded parts)
calibration: true         # auto scale calibration losses (consist + reproj); false = the ablation
render_pose_grad: false   # rendering losses also train the pose encoder (forced on when calibration=false)
max_bad_steps: 20         # consecutive non-finite steps (skipped) after which training stops
depth_encoder:
  width: 1.0              # MnasNet width multiplier: 0.5, 0.75, 1.0, 1.3
  pretrained: false       # ImageNet weights (needs network access on first use)
  decoder_channels: [16, 32, 64, 128, 256]
pose_encoder:
  depth: 18               # ResNet depth: 18, 34, 50
  pretrained: false
  output_scale: 0.01      # small-motion initialisation of the pose head
  time_order: true        # the earlier frame first (T_s2t inverted where the target precedes the source)
mpi_decoder:
  channels: [16, 32, 64, 128, 256]
  pe_freqs: 10            # PE(d) = [d, sin(2^k d), cos(2^k d)], k < pe_freqs -> 21 dims
  sigma_bias: 0.0
  # speed / memory knobs, none changes the function computed (docs/benchmarks.md):
  channels_last: true     # NHWC convolutions (faster here in float32 and bf16: docs/benchmarks.md)
  plane_chunk: null       # decode this many planes at a time ...
  checkpoint: false       # ... and recompute each chunk's activations in the backward pass (less memory)
