# Single-image novel view synthesis (mononerf/evaluation/nvs.py): source MPI rendered at the target pose.
name: nvs
data:                    # VideoDataModule arguments of this task
  task: nvs
  nvs_gap: 5             # target = source + 5 listed frames
pose_scale: predicted    # GT translation to model units: predicted (model's pose estimate) | depth (GT depth) | none
lpips_net: vgg           # vgg | alex | null (LPIPS needs local backbone weights, see docs/evaluation.md)
grid_items: 8            # pairs shown in nvs_grid.png (source, target, rendered, error)
