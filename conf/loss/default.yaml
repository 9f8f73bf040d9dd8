# Loss weights (mononerf/losses/objective.py::LossWeights). See README, "The method as implemented"
# (choices not fixed by the paper), for the reading of the paper's weight list.
l1: 1.0            # L1(Î_t, I_t), masked by validity
ssim: 1.0          # (1 - SSIM)/2 (Gaussian window) between Î_t and I_t, masked
ssim_window: 7
smooth: 0.01       # edge-aware smoothness of the rendered source disparity 1/D̂_s
smooth_mono: 0.001 # edge-aware smoothness of the monocular disparity 1/D_s
distortion: 0.3    # distortion of the source-view weights over the planes (Mip-NeRF 360 L_dist); 0 = the paper
consist: 1.0       # calibration (i): |1/D_s - 1/D̂_s|
consist_grad: scale # scale: L_consist reaches D_s only through its mean disparity (shape from reproj); both: every pixel
consist_normalise: true  # each image's L_consist divided by its mean monocular disparity (scale-invariant); false = the paper
reproj: 1.0        # calibration (ii): photometric reprojection of I_t into the source through D_s, T_s2t
automask: false    # monodepth2 auto-masking of pixels better explained by no motion (README: off, measured)
scale_decay: 1.0   # weight of decoder scale s is scale_decay^s
