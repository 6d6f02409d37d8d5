"""Where the shipped defaults live: the data package ``smactl_data`` (the repository's config/).

Decision: the defaults stay where the lab edits them and where docs, configs and users already
point, in the repository's ``config/`` folder. ``smactl_data`` is a symbolic link to that folder
at the repository root (tracked by git) and ``config/__init__.py`` makes it a package, so
setuptools' package discovery ships config/*.yaml and config/*.json as the package
``smactl_data`` and a normal (non-editable) ``pip install .`` carries them. Code finds them
through importlib.resources, never through ``__file__``; in a checkout that resolves to the
same files in config/. (Rejected: moving the defaults into a package and keeping copies in
config/ — two copies drift; mapping config/ with ``package-dir`` — setuptools ignores such a
mapping while it discovers the other packages automatically.)

An editable install made before ``smactl_data`` existed does not know that package; then the
checkout's config/ is used directly (the same files).

pip installs smactl unzipped, so the resources are real files and are handed out as paths
(a config file names the model by path, and the daemon reads it by path).

Things that exist only in a source checkout (firmware sources and test vectors, the simavr
harness build) are found through ``source_root``; callers give a clear error when it is None.
"""

from __future__ import annotations

import importlib.resources
import os
import pathlib

DATA_PACKAGE = "smactl_data"
_CHECKOUT = pathlib.Path(__file__).resolve().parent.parent.parent


def data_dir() -> pathlib.Path:
    """The folder holding the shipped defaults (installed package data, or config/)."""
    try:
        root = importlib.resources.files(DATA_PACKAGE)
    except ModuleNotFoundError:
        return _CHECKOUT / "config"
    return pathlib.Path(str(root)).resolve()  # in a checkout: config/, not the link


def data_file(name: str) -> pathlib.Path:
    """A shipped default by file name, e.g. ``data_file("plant.yaml")``."""
    return data_dir() / name


def source_root() -> pathlib.Path | None:
    """The repository checkout this code runs from, or None for an installed smactl."""
    return _CHECKOUT if (_CHECKOUT / "firmware" / "Makefile").is_file() else None


# --- where logs go ------------------------------------------------------------------------
# The rule (docs/commissioning.md, "Installing smactl"): a relative path in a config resolves
# against the config file's folder. A shipped default is not a user's file, though: relative
# to it means inside the installed package (site-packages), which is no place for logs and is
# often read-only. So a config read from the shipped package data puts its logs in
# $SMACTL_LOG_DIR, or else ./logs in the current directory, and no log folder may lie inside
# the installed package at all. `smactl init DIR` copies the configs out to DIR, where the
# relative ``log.folder: logs`` means DIR/logs.

LOG_DIR_ENV = "SMACTL_LOG_DIR"
_PACKAGES = ("controller", "drivers", "sim")


def is_shipped(config_path: pathlib.Path) -> bool:
    """Whether this config file is one of the shipped defaults (not a user's copy)."""
    try:
        return config_path.resolve().parent == data_dir()
    except OSError:
        return False


def shipped_log_folder() -> pathlib.Path:
    """Where a shipped config's relative log folder goes: $SMACTL_LOG_DIR or ./logs."""
    env = os.environ.get(LOG_DIR_ENV)
    folder = pathlib.Path(env).expanduser() if env else pathlib.Path("logs")
    return pathlib.Path(os.path.abspath(folder))


def package_folders() -> tuple[pathlib.Path, ...]:
    """The installed package folders (and the shipped data): nothing may write below them."""
    return (data_dir(), *(_CHECKOUT / name for name in _PACKAGES))


def inside_package(path: pathlib.Path) -> pathlib.Path | None:
    """The package folder `path` lies in (or is), or None."""
    p = pathlib.Path(os.path.abspath(path))
    for root in package_folders():
        if p.is_relative_to(root):
            return root
    return None
