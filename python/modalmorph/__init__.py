"""ModalMorph: physics-based morphing of 2D contours and 3D surfaces.

Finite-element models (Sclaroff's isoparametric Gaussian element or grouped linear axial elements),
modal matching, and transitional shapes by Lagrange's equation solved by mode superposition.
The core is numpy/scipy only; :mod:`modalmorph.io.vtkio` and :mod:`modalmorph.frontends.filters` use VTK,
as does :func:`surface_from_labels` (label images in, :mod:`modalmorph.io.labels`), loaded on first use.
"""
from .errors import ModalMorphError, ModalMorphWarning
from .materials import MATERIALS, Material
from .options import DEFAULTS, Options
from .pipeline import Morpher, match, morph
from .results import Match, Morph
from .sequence import Sequence, sequence
from .shape import Shape, merge_duplicates

__version__ = "0.1.0"
__all__ = ["match", "morph", "Morpher", "sequence", "Match", "Morph", "Sequence", "Shape", "Options", "DEFAULTS",
           "Material", "MATERIALS", "ModalMorphError", "ModalMorphWarning", "merge_duplicates",
           "surface_from_labels", "__version__"]


def __getattr__(name: str):
    # surface_from_labels needs VTK: imported on first use so that the core never imports VTK.
    if name == "surface_from_labels":
        from .io.labels import surface_from_labels
        return surface_from_labels
    raise AttributeError(f"module 'modalmorph' has no attribute {name!r}")
