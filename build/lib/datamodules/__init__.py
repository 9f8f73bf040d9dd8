"""Data layer: dataset readers, clip samplers and the Lightning data module (docs/datasets.md)."""
