"""Camera geometry: rigid poses, intrinsics, disparity planes and plane-induced homographies."""
