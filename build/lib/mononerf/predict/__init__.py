"""Depth, camera trajectory and novel views for a user's own video (``predict.py``).

``inputs`` reads and subsamples frames, ``intrinsics`` chooses the camera, ``checkpoint`` loads the
model, ``inference`` runs it, ``finetune`` adapts it to the clip, ``camera_path`` and ``outputs``
render and write the results, ``viewer`` exports the multiplane image with an HTML viewer and
``pipeline`` ties the steps together.
"""
