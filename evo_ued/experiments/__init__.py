"""Experiments: a run end to end, its preflight and progress, sweeps, evaluation and reports."""
