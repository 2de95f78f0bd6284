"""Helpers every layer may use: errors, plugin loading, threads, devices, the palette."""
