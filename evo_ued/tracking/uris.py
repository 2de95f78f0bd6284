"""Where runs are stored: the tracking URI's default and resolution, and a bounded-time check that a store
can be used there (sqlite files, SQL databases, HTTP servers)."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

DEFAULT_TRACKING_URI = "sqlite:///runs/mlflow.db"


def sqlite_path(uri: str) -> str | None:
    """The database file path of an `sqlite:///` URI, None for in-memory or non-sqlite URIs."""
    if not uri.startswith("sqlite:///"):
        return None
    path = uri[len("sqlite:///") :].split("?", 1)[0]
    if path in ("", ":memory:"):
        return None
    return path


def resolve_tracking_uri(cli_value: str | None = None, create: bool = True) -> str:
    """The tracking URI to use: the flag, else $MLFLOW_TRACKING_URI, else `DEFAULT_TRACKING_URI`.

    For an sqlite store, the database's folder is created (ValueError if that is impossible), unless
    ``create`` is False (a store that must already exist).
    """
    uri = cli_value or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
    uri = uri.strip()
    if uri.startswith("file:") or (":" not in uri and uri != "databricks"):
        if os.environ.get("MLFLOW_ALLOW_FILE_STORE", "").lower() not in ("true", "1"):
            raise ValueError(
                f"tracking URI {uri!r} is a file store, which MLflow >= 3.13 refuses; "
                "use an sqlite store such as 'sqlite:///runs/mlflow.db'"
            )
    path = sqlite_path(uri)
    if path is not None and create:
        parent = Path(path).parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ValueError(
                f"tracking URI {uri!r}: cannot create its folder {str(parent)!r} ({e.strerror or e})"
            ) from None
        if not os.access(parent, os.W_OK):
            raise ValueError(f"tracking URI {uri!r}: folder {str(parent)!r} is not writable")
    return uri


CONNECT_TIMEOUT_ENV = "EVO_UED_CONNECT_TIMEOUT"


DEFAULT_CONNECT_TIMEOUT_S = 10.0


# The SQLAlchemy back-ends MLflow stores runs in, besides sqlite.
_DATABASE_SCHEMES = ("postgresql", "mysql", "mssql")


# Driver module -> the pip package that provides it (SQLAlchemy names the module, pip wants the package).
_DRIVER_PACKAGES = {"psycopg2": "psycopg2-binary", "psycopg": "psycopg[binary]", "pg8000": "pg8000",
                    "MySQLdb": "mysqlclient", "pymysql": "PyMySQL", "mysql": "mysql-connector-python",
                    "pyodbc": "pyodbc", "pymssql": "pymssql"}


_checked_uris: set[str] = set()


def connect_timeout() -> float:
    """Seconds a tracking server may take to answer the check before work ($EVO_UED_CONNECT_TIMEOUT, default 10)."""
    text = os.environ.get(CONNECT_TIMEOUT_ENV, "").strip()
    try:
        value = float(text) if text else DEFAULT_CONNECT_TIMEOUT_S
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{CONNECT_TIMEOUT_ENV}={text!r} must be a number of seconds > 0")
    return value


def check_tracking_uri(uri: str) -> str:
    """``uri`` if a store can be used there, else a one-line ValueError, in bounded time: an sqlite URI
    names a database file, a database URI has its driver installed and its server accepts a connection,
    an http(s) server answers within :func:`connect_timeout`. MLflow itself would retry a dead server
    for minutes and report a missing driver as a long traceback. Checked once per process and URI."""
    if uri in _checked_uris:
        return uri
    scheme = uri.split(":", 1)[0].lower()
    if scheme == "sqlite":
        _check_sqlite_uri(uri)
    elif scheme in ("http", "https"):
        _check_http_uri(uri, connect_timeout())
    elif scheme.split("+", 1)[0] in _DATABASE_SCHEMES:
        _check_database_uri(uri, connect_timeout())
    _checked_uris.add(uri)
    return uri


def _check_sqlite_uri(uri: str) -> None:
    path = uri[len("sqlite:///"):].split("?", 1)[0] if uri.startswith("sqlite:///") else ""
    if not path or path == ":memory:":
        raise ValueError(f"tracking URI {uri!r} names no database file; use sqlite:///PATH, "
                         "e.g. sqlite:///runs/mlflow.db (an in-memory store would lose every run)")
    if Path(path).is_dir():
        raise ValueError(f"tracking URI {uri!r} names a directory, not a database file; "
                         f"use e.g. sqlite:///{path.rstrip('/')}/mlflow.db")


def _check_database_uri(uri: str, timeout: float) -> None:
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError

    shown = _redact(uri)
    try:
        url = make_url(uri)
        dialect = url.get_dialect()
    except (ArgumentError, NoSuchModuleError, ValueError) as exc:
        raise ValueError(f"tracking URI {shown!r} is not a database URL SQLAlchemy knows ({exc})") from None
    try:
        (dialect.import_dbapi if hasattr(dialect, "import_dbapi") else dialect.dbapi)()
    except ImportError as exc:
        module = (exc.name or "").split(".")[0]
        package = _DRIVER_PACKAGES.get(module, module or "the database driver")
        raise ValueError(f"tracking URI {shown!r} needs the {url.drivername} driver, which is not installed: "
                         f"pip install '{package}'") from None
    if url.host:
        default_port = {"postgresql": 5432, "mysql": 3306, "mssql": 1433}.get(url.get_backend_name(), 0)
        _tcp_reachable(shown, url.host, url.port or default_port, timeout)


def _tcp_reachable(shown: str, host: str, port: int, timeout: float) -> None:
    import socket

    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise ValueError(f"tracking URI {shown!r}: cannot connect to {host}:{port} within {timeout:g} s "
                         f"({_reason(exc)}); start the server or give another --tracking-uri") from None


def _check_http_uri(uri: str, timeout: float) -> None:
    """Any HTTP answer (an error status or a login page included) shows a server is there."""
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(urllib.request.Request(uri, method="GET"), timeout=timeout):
            pass
    except urllib.error.HTTPError:
        return
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = exc.reason if isinstance(exc, urllib.error.URLError) else exc
        what = (f"no tracking server answered within {timeout:g} s" if isinstance(reason, TimeoutError)
                else f"cannot reach a tracking server ({_reason(reason)})")
        raise ValueError(f"tracking URI {uri!r}: {what}; start it (e.g. mlflow server), give another --tracking-uri, "
                         f"or set {CONNECT_TIMEOUT_ENV} to wait longer") from None


def _reason(exc: object) -> str:
    if isinstance(exc, TimeoutError):
        return "timed out"
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror.lower()
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def _redact(uri: str) -> str:
    """``uri`` with its password hidden (a database URL may carry one)."""
    return re.sub(r"(//[^/:@]*:)[^/@]*@", r"\1***@", uri)


def default_artifact_location(tracking_uri: str, experiment: str) -> str | None:
    """Where an experiment's artifacts go: `<db folder>/artifacts/<experiment>` for an sqlite file store.

    For the default store that is `runs/artifacts/<experiment>`. None (MLflow's choice) otherwise.
    """
    path = sqlite_path(tracking_uri)
    if path is None:
        return None
    safe = re.sub(r"[^A-Za-z0-9_.\-]+", "_", experiment).strip("._") or "experiment"
    return (Path(path).parent / "artifacts" / safe).resolve().as_uri()
