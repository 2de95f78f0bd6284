"""Levels: the grid, its individual (fitness, lineage), rendering, generators, the held-out mazes."""
