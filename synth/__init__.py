"""Synthetic data: procedural bodies, poses, BVH motion, rendering, sensor noise, datasets and recordings."""
