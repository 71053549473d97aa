"""Find the suite's executables the way ``ros2 run`` does, or beside the running Python.

``ros2 run PKG EXE`` looks ``PKG`` up in the ament index (the first prefix of
``AMENT_PREFIX_PATH`` that has ``share/ament_index/resource_index/packages/PKG``) and
runs ``PREFIX/lib/PKG/EXE``. A program started from such an install (``colcon build``,
then ``source install/setup.bash``) starts its node processes from the same install;
one started from a virtual environment (``make venv``) starts them from that
environment's ``bin``, where pip put the console scripts.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["INDEX", "ExecutableNotFound", "executable", "find_any", "find_executable",
           "installed_prefix", "package_prefix"]

#: Where a package's marker file lies under an ament prefix.
INDEX = Path("share", "ament_index", "resource_index", "packages")


class ExecutableNotFound(FileNotFoundError):
    """No executable of that name in the package (or the package is not installed)."""


def _prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def package_prefix(package: str, prefixes: list[Path] | None = None) -> Path | None:
    """The first ament prefix that has ``package`` in its index (``ros2 pkg prefix``)."""
    for prefix in _prefixes() if prefixes is None else prefixes:
        if (prefix / INDEX / package).is_file():
            return prefix
    return None


def find_executable(package: str, name: str, prefixes: list[Path] | None = None) -> Path:
    """``PREFIX/lib/PACKAGE/NAME`` as ``ros2 run PACKAGE NAME`` resolves it.

    Raises
    ------
    ExecutableNotFound
        The package is in no prefix of ``AMENT_PREFIX_PATH``, or has no executable file
        of that name.
    """
    prefix = package_prefix(package, prefixes)
    if prefix is None:
        raise ExecutableNotFound(f"package {package!r} not found in AMENT_PREFIX_PATH "
                                 f"({os.environ.get('AMENT_PREFIX_PATH', '')!r})")
    path = prefix / "lib" / package / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise ExecutableNotFound(f"no executable {name!r} in package {package!r} ({path})")
    return path


def installed_prefix(program: str | None = None) -> Path | None:
    """The ament prefix the running program was started from, if it was
    (``PREFIX/lib/PKG/EXE`` with ``PKG`` in that prefix's index), else None."""
    path = Path(sys.argv[0] if program is None else program).absolute()
    prefix, lib = path.parent.parent.parent, path.parent.parent
    if lib.name == "lib" and (prefix / INDEX / path.parent.name).is_file():
        return prefix
    return None


def find_any(name: str, prefixes: list[Path] | None = None) -> Path:
    """The executable ``name`` of whichever indexed package has one (the first in the
    order of ``AMENT_PREFIX_PATH``): for names unique across the suite's packages,
    such as ``trms-plant`` or ``mmtla-ekf``."""
    for prefix in _prefixes() if prefixes is None else prefixes:
        if not (prefix / INDEX).is_dir():
            continue
        for marker in sorted((prefix / INDEX).iterdir()):
            path = prefix / "lib" / marker.name / name
            if path.is_file() and os.access(path, os.X_OK):
                return path
    raise ExecutableNotFound(f"no package in AMENT_PREFIX_PATH has an executable {name!r}")


def executable(name: str, package: str | None = None) -> str:
    """The command for the suite's executable ``name`` (of ``package``, or of whichever
    package has it): from the ament install when this program was started from one
    (``ros2 run``, or an installed script by its path), else the console script beside
    this Python (a venv)."""
    if installed_prefix() is not None:
        return str(find_executable(package, name) if package else find_any(name))
    return str(Path(sys.executable).parent / name)
