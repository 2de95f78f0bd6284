"""The package's version, in the lowest layer so that no module has to import the package root for it.

The root (`evo_ued.__version__`) re-exports it; pyproject.toml states the same number.
"""

__version__ = "0.1.0"
