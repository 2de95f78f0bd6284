"""The one trust rule for stored data (docs/trust.md).

A checkpoint's config, a store's params and tags and a sweep's stored spec are data that anyone with
write access to the file or store controls. A ``module:function`` plugin they name is imported (its
module's code runs) only when the user opts in: ``--trust-plugins`` on the command line,
``trust_plugins=True`` in the API, or (``run --resume``) the same plugin named again among the
command line's own values. Every command that reads stored data calls :func:`refuse_stored_plugins`
before any work; the built-in names are not imports and always pass.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from evo_ued.common.plugins import split_list
from evo_ued.config import PLUGIN_KEYS, ConfigError, RunConfig, plugin_specs

TRUST_FLAG = "--trust-plugins"
API_TRUST = "trust_plugins=True"
# A run's `algorithm` tag is its display name (ACCEL, or a user class's own), not a plugin spec.
TAG_KEYS = tuple(k for k in PLUGIN_KEYS if k != "algorithm")


class UntrustedPluginError(ConfigError):
    """Stored data names a plugin the user has not trusted; one line naming it and the way to opt in."""


def refuse_stored_plugins(stored: RunConfig | Mapping[str, Any], source: str, *, trusted: bool,
                          what: str = "stored data", given: Mapping[str, Any] | None = None,
                          opt_in: str = TRUST_FLAG, keys: tuple[str, ...] = PLUGIN_KEYS) -> None:
    """Raise :class:`UntrustedPluginError` when ``stored`` (a config, or a run's params or tags: a
    mapping with the config's keys, of which ``keys`` are read) names a ``module:function`` plugin,
    unless ``trusted`` (the user passed ``opt_in``) or the user names the same plugin in ``given``
    (the command line's own values; None where the command cannot name plugins).

    ``source`` says where the values came from ("the checkpoint's config"), ``what`` what is not
    trusted ("a checkpoint"): the message is ``<source> names the plugin k='m:f'; <what> is not
    trusted to import code: <the way to opt in>``."""
    if trusted:
        return
    for key, spec in plugin_specs(stored):
        if key not in keys:
            continue
        value = (given or {}).get(key, "")
        if spec in (split_list(value) if isinstance(value, str) else list(value)):
            continue
        flag = "--" + key.replace("_", "-")
        way = (f"pass {opt_in}" if given is None
               else f"give {flag} {spec} on the command line (or {opt_in})")
        raise UntrustedPluginError(f"{source} names the plugin {key}={spec!r}; {what} is not trusted to import "
                                   f"code: {way}")


def refuse_stored_run(params: Mapping[str, Any], tags: Mapping[str, Any], run_id: str, *, trusted: bool,
                      opt_in: str = TRUST_FLAG) -> None:
    """The rule for a run read from a store: its params and its tags are both store data."""
    refuse_stored_plugins(params, f"run {run_id}'s params", what="a store", trusted=trusted, opt_in=opt_in)
    refuse_stored_plugins(tags, f"run {run_id}'s tags", what="a store", trusted=trusted, opt_in=opt_in,
                          keys=TAG_KEYS)
