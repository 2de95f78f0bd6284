"""Where runs are stored: the tracking URI's default and resolution, and a bounded-time check that a store
can be used there (sqlite files, SQL databases, HTTP servers)."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import NamedTuple

DEFAULT_TRACKING_URI = "sqlite:///runs/mlflow.db"
DEFAULT_STORE = Path("runs") / "mlflow.db"   # the default store's file, relative to a folder


def sqlite_path(uri: str) -> str | None:
    """The database file path of an `sqlite:///` URI, None for in-memory or non-sqlite URIs."""
    if not uri.startswith("sqlite:///"):
        return None
    path = uri[len("sqlite:///") :].split("?", 1)[0]
    if path in ("", ":memory:"):
        return None
    return path


def find_default_store(start: str | os.PathLike | None = None) -> Path | None:
    """The nearest ``runs/mlflow.db`` in ``start`` (default: the current folder) or a folder above it,
    as git finds ``.git``: runs made from a subfolder of a project join the project's store."""
    here = Path(start if start is not None else os.getcwd()).resolve()
    for folder in (here, *here.parents):
        candidate = folder / DEFAULT_STORE
        if candidate.is_file():
            return candidate
    return None


class Store(NamedTuple):
    """The store a command means, decided once (:func:`given_uri`) and handed on: a tuple, so
    ``uri, origin = given_uri(flag)`` reads it too."""

    uri: str
    origin: str
    """Where it came from, for the banner: "given", "from $MLFLOW_TRACKING_URI", "in the current folder",
    "made in the current folder" or "found above the current folder"."""


def given_uri(cli_value: str | None = None) -> Store:
    """The store a command means, creating nothing: the flag, else $MLFLOW_TRACKING_URI, else the
    nearest ``runs/mlflow.db`` at or above the current folder, else ``runs/mlflow.db`` in the current
    folder. The one place the default store is decided."""
    if cli_value:
        return Store(cli_value.strip(), "given")
    env = os.environ.get("MLFLOW_TRACKING_URI", "").strip()
    if env:
        return Store(env, "from $MLFLOW_TRACKING_URI")
    found = find_default_store()
    if found is None:
        return Store(DEFAULT_TRACKING_URI, "made in the current folder")
    if found.parent.parent == Path.cwd().resolve():
        return Store(DEFAULT_TRACKING_URI, "in the current folder")
    return Store(f"sqlite:///{found}", "found above the current folder")


def resolve_tracking_uri(cli_value: str | None = None, create: bool = False) -> str:
    """The tracking URI to use (:func:`given_uri`), its form checked (:func:`check_uri_form`).

    With ``create``, an sqlite store's folder is created (ValueError if that is impossible); by
    default nothing is made: :func:`evo_ued.tracking.store.open_store`, the first write, makes it.
    """
    uri = check_uri_form(given_uri(cli_value).uri)
    if create:
        make_store_folder(uri)
    return uri


def make_store_folder(uri: str) -> None:
    """Create an sqlite store's folder (ValueError naming it if that is impossible or not writable)."""
    path = sqlite_path(uri)
    if path is None:
        return
    parent = Path(path).parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(
            f"tracking URI {uri!r}: cannot create its folder {str(parent)!r} ({e.strerror or e})"
        ) from None
    if not os.access(parent, os.W_OK):
        raise ValueError(f"tracking URI {uri!r}: folder {str(parent)!r} is not writable")


# What a tracking URI may be: MLflow knows more schemes (databricks, uc, ...), which need accounts
# and services evo-ued neither sets up nor tests; they fail deep inside MLflow with a traceback.
_SCHEMES = ("sqlite", "http", "https", "postgresql", "mysql", "mssql", "file")
_BARE_SCHEMES = ("databricks", "databricks-uc", "uc")
_ALLOWED = "sqlite:///PATH, http(s)://HOST:PORT, postgresql://, mysql:// or mssql:// database URLs"


def check_uri_form(uri: str) -> str:
    """``uri`` (stripped) if its form is one evo-ued can use, else a one-line ValueError: a scheme
    evo-ued supports, an sqlite path without ``~`` (a URI is not expanded by a shell) or a query
    string (sqlite options such as ``?mode=ro`` are not passed through to MLflow's store), and no
    file store (which MLflow >= 3.13 refuses). Looks at the text only: nothing is opened or made."""
    uri = uri.strip()
    if not uri:
        raise ValueError(f"tracking URI is empty; use e.g. {DEFAULT_TRACKING_URI}")
    # MLflow reads "databricks" (and "databricks-uc", "uc") alone as a scheme, not as a path.
    scheme = uri.split(":", 1)[0].lower() if ":" in uri or uri.lower() in _BARE_SCHEMES else ""
    if uri.startswith("file:") or not scheme or len(scheme) == 1:  # a bare path, or a Windows drive letter
        if os.environ.get("MLFLOW_ALLOW_FILE_STORE", "").lower() not in ("true", "1"):
            raise ValueError(
                f"tracking URI {uri!r} is a file store, which MLflow >= 3.13 refuses; "
                "use an sqlite store such as 'sqlite:///runs/mlflow.db'"
            )
        return uri
    if scheme.split("+", 1)[0] not in _SCHEMES:
        raise ValueError(f"tracking URI {_redact(uri)!r}: scheme {scheme!r} is not supported by evo-ued; "
                         f"use {_ALLOWED}")
    if scheme == "sqlite":
        body = uri[len("sqlite:"):]
        if "?" in body:
            raise ValueError(f"tracking URI {uri!r} has a query string ({'?' + body.split('?', 1)[1]!r}), which "
                             f"evo-ued does not pass to the store; drop it: sqlite:{body.split('?', 1)[0]}")
        path = sqlite_path(uri)
        if path is not None and "~" in Path(path).parts:
            rest = path.lstrip("/")
            fixed = str(Path.home() / rest[1:].lstrip("/")) if rest.startswith("~") else "/FULL/PATH/mlflow.db"
            raise ValueError(f"tracking URI {uri!r}: '~' is not expanded in a URI (it would make a folder "
                             f"named '~'); write the full path: sqlite:///{fixed}")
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

STORE_WAIT_ENV = "EVO_UED_STORE_WAIT"
DEFAULT_STORE_WAIT_S = 60.0


def connect_timeout() -> float:
    """Seconds a tracking server may take to answer the check before work ($EVO_UED_CONNECT_TIMEOUT, default 10)."""
    return _env_seconds(CONNECT_TIMEOUT_ENV, DEFAULT_CONNECT_TIMEOUT_S)


def store_wait() -> float:
    """Seconds to wait for an sqlite store another process holds locked before saying it is busy
    ($EVO_UED_STORE_WAIT, default 60: long enough for another process to create a fresh store)."""
    return _env_seconds(STORE_WAIT_ENV, DEFAULT_STORE_WAIT_S)


def _env_seconds(name: str, default: float) -> float:
    """The environment variable ``name`` as seconds > 0 (``default`` when unset); ValueError naming it."""
    text = os.environ.get(name, "").strip()
    try:
        value = float(text) if text else default
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name}={text!r} must be a number of seconds > 0")
    return value


def check_tracking_uri(uri: str) -> str:
    """``uri`` if a store can be used there, else a one-line ValueError, in bounded time: an sqlite URI
    names a database file, a database URI has its driver installed and its server accepts a connection,
    an http(s) server answers within :func:`connect_timeout`. MLflow itself would retry a dead server
    for minutes and report a missing driver as a long traceback. Checked once per process and URI."""
    if uri in _checked_uris:
        return uri
    uri = check_uri_form(uri)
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
    if Path(path).is_symlink() and not Path(path).exists():
        # sqlite cannot create the file a dangling link names, and MLflow retries that for good.
        raise ValueError(f"tracking URI {uri!r}: {path} is a symbolic link to {os.readlink(path)!r}, which does "
                         "not exist; fix or remove the link, or give another --tracking-uri")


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


# An MLflow tracking server answers this with JSON (or asks for credentials: 401/403).
_MLFLOW_PROBE = "/api/2.0/mlflow/experiments/search?max_results=1"


def _check_http_uri(uri: str, timeout: float) -> None:
    """The server must answer MLflow's REST API: JSON from its experiments search, or a request for
    credentials (401/403, which MLflow's client then asks for). Anything else (a web page, a 404) is
    another kind of server, where MLflow's client would fail with a traceback at the first write."""
    import json
    import urllib.error
    import urllib.request

    probe = uri.rstrip("/") + _MLFLOW_PROBE
    try:
        with urllib.request.urlopen(urllib.request.Request(probe, method="GET"), timeout=timeout) as resp:
            body = resp.read(1 << 16)
            status = resp.status
    except urllib.error.HTTPError as exc:
        if exc.code in (401, 403):
            return
        status, body = exc.code, b""
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = exc.reason if isinstance(exc, urllib.error.URLError) else exc
        what = (f"no tracking server answered within {timeout:g} s" if isinstance(reason, TimeoutError)
                else f"cannot reach a tracking server ({_reason(reason)})")
        raise ValueError(f"tracking URI {uri!r}: {what}; start it (e.g. mlflow server), give another --tracking-uri, "
                         f"or set {CONNECT_TIMEOUT_ENV} to wait longer") from None
    try:
        answer = json.loads(body.decode("utf-8")) if status == 200 else None
    except (UnicodeDecodeError, ValueError):
        answer = None
    if not isinstance(answer, dict):
        got = f"HTTP {status}" + ("" if status != 200 else ", not JSON")
        raise ValueError(f"tracking URI {uri!r} answers, but it is not an MLflow tracking server (GET {_MLFLOW_PROBE} "
                         f"gave {got}); give the MLflow server's address (mlflow server prints it)")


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
