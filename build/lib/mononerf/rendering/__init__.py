"""Multiplane image warping and volume rendering."""
