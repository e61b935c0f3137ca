"""Edges: every reader and writer of files (TOML, logs, processed HDF5); nothing else opens a path."""
