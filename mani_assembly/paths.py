"""Where the shipped data lives: the repository in an editable install, the package in a wheel."""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_REPO_DIR = _PACKAGE_DIR.parent


def _data_dir(name: str) -> Path:
    packaged = _PACKAGE_DIR / "_data" / name
    if packaged.is_dir():
        return packaged
    return _REPO_DIR / name


def assets_dir() -> Path:
    """Root of the shipped assets (meshes, collision pieces, fixtures), in metres."""
    return _data_dir("assets")


def tasks_dir() -> Path:
    """Root of the shipped task data (plans)."""
    return _data_dir("tasks")


def repo_dir() -> Path | None:
    """The source checkout, if this is an editable install (None inside a wheel install)."""
    return _REPO_DIR if (_REPO_DIR / "pyproject.toml").is_file() else None
