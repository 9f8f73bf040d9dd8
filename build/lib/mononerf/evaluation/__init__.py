"""Evaluation protocols (depth, pose, novel views), their file formats and the runner behind eval.py."""
