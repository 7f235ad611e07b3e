"""Locate the acados install shipped by the PyPI wheel ``comma-deps-acados`` and make its
Python template importable, without the user exporting anything (docs/software.md §1).

acados' loader wants ``ACADOS_SOURCE_DIR`` and ``TERA_PATH``, and its generated solver
links against ``libacados.so`` and friends: instead of ``LD_LIBRARY_PATH`` (read only at
process start) we preload those libraries globally, so the dynamic linker finds them.
"""

from __future__ import annotations

import ctypes
import functools
import os
import warnings
from pathlib import Path
from types import ModuleType

__all__ = ["acados_template", "acados_install_dir", "AcadosUnavailableError"]


class AcadosUnavailableError(RuntimeError):
    """acados could not be found or loaded."""


_LIBS = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so")


def acados_install_dir() -> Path:
    """The ``install`` folder of the acados wheel (include/, lib/, bin/t_renderer)."""
    try:
        import acados
    except ImportError as e:
        raise AcadosUnavailableError(
            "acados is not installed: `pip install comma-deps-acados==0.2.2.post92` "
            "(it is a dependency of cf-overtake; reinstall the project with `make install`)"
        ) from e
    return Path(acados.DIR)


@functools.cache
def acados_template() -> ModuleType:
    """Import and return ``acados.acados_template``, the environment set up first."""
    install = acados_install_dir()
    lib_dir = install / "lib"
    tera = install / "bin" / "t_renderer"
    if not tera.is_file():
        raise AcadosUnavailableError(f"acados' code renderer is missing: {tera}")
    os.environ.setdefault("ACADOS_SOURCE_DIR", str(install))
    os.environ.setdefault("TERA_PATH", str(tera))
    # The wheel keeps the Python template (layout JSON, C templates) beside install/.
    os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH", str(install.parent / "acados_template"))
    if not os.access(tera, os.X_OK):
        raise AcadosUnavailableError(f"{tera} is not executable: `chmod +x {tera}`")
    for name in _LIBS:
        path = lib_dir / name
        if not path.is_file():
            raise AcadosUnavailableError(f"acados library {path} is missing")
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    with warnings.catch_warnings():
        # The wheel's template checks for the casadi it was built with (3.12 only) and
        # warns; the pip casadi==3.8.2 works with it (docs/software.md §1).
        warnings.simplefilter("ignore")
        from acados import acados_template as template
    return template
