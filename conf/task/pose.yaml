# Trajectories (mononerf/evaluation/pose.py): chained consecutive relative poses, Sim(3)-aligned ATE.
name: pose
data:                    # VideoDataModule arguments of this task
  task: pose
  pose_clip_length: 30   # frames per clip (Video Autoencoder protocol: the first 30 of a sequence ...)
  pose_max_sequences: 100  # ... of the first 100 sequences
  pose_clips_per_sequence: 1
  load_depth: false
align: sim3              # sim3 | se3 | none
convention: centers      # centers: camera centres | w2c_translation: world-to-camera translation columns (VideoAE)
max_plots: 10            # trajectory plots (top and side view) written for the first clips
