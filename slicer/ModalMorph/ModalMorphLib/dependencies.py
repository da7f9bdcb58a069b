"""Finding the ModalMorph engine and the Python packages it needs, without the Slicer application.

Slicer's Python ships numpy and VTK but not scipy or threadpoolctl (which lets the engine solve a
small pair on one BLAS thread, :mod:`modalmorph.threads`); the module's widget installs what
:func:`missing_requirements` lists with ``slicer.util.pip_install`` once the user agrees.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Optional

#: Import name -> pip requirement of the engine's run-time dependencies (pyproject.toml's).
REQUIREMENTS = {"numpy": "numpy>=1.24", "scipy": "scipy>=1.10", "threadpoolctl": "threadpoolctl>=3.1"}


def missing_requirements() -> list:
    """The pip requirements of :data:`REQUIREMENTS` whose module cannot be imported."""
    return [spec for name, spec in REQUIREMENTS.items() if importlib.util.find_spec(name) is None]


def checkout_python_dir(module_dir: Path) -> Optional[Path]:
    """The repository's ``python/`` folder when the module runs from a source checkout, else None.

    The module lives in ``<repository>/slicer/ModalMorph``; the engine in
    ``<repository>/python/modalmorph``.
    """
    candidate = Path(module_dir).resolve().parents[1] / "python"
    return candidate if (candidate / "modalmorph" / "__init__.py").is_file() else None


def make_engine_importable(module_dir: Path) -> bool:
    """Put a source checkout's engine on ``sys.path`` if ``modalmorph`` is not importable yet.

    An installed extension carries the engine next to the module, where Slicer already looks.

    Returns
    -------
    bool
        Whether ``modalmorph`` can be imported now.
    """
    if importlib.util.find_spec("modalmorph") is None:
        folder = checkout_python_dir(module_dir)
        if folder is not None:
            sys.path.insert(0, str(folder))
            importlib.invalidate_caches()
    return importlib.util.find_spec("modalmorph") is not None
