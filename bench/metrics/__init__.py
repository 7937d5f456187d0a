"""Metrics as pure functions: trajectories, surfaces, panoramas. No file I/O here."""
