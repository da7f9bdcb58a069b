"""ModalMorph: physics-based morphing of 2D contours and 3D surfaces.

Finite-element models (Sclaroff's isoparametric Gaussian element or grouped linear axial elements),
modal matching, and transitional shapes by Lagrange's equation solved by mode superposition.
The core is numpy/scipy only; :mod:`modalmorph.io.vtkio` and :mod:`modalmorph.frontends.filters` use VTK.
"""
from .errors import ModalMorphError
from .materials import MATERIALS, Material
from .options import DEFAULTS, Options
from .pipeline import match, morph
from .results import Match, Morph
from .shape import Shape, merge_duplicates

__version__ = "0.1.0"
__all__ = ["match", "morph", "Match", "Morph", "Shape", "Options", "DEFAULTS", "Material",
           "MATERIALS", "ModalMorphError", "merge_duplicates", "__version__"]
