"""Partially observable MAPF environments."""
