"""Visualisation in Drake's Meshcat. It only reads results (robots, configurations, meshes,
trajectories); it never changes them."""
