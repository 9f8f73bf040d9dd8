"""Training objectives of MonoNeRF."""
