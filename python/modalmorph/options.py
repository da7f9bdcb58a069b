"""Every engine option, its default, its unit and its check, in one place.

The CLI, the VTK filters, the ParaView XML and the Slicer module all take their defaults from
:data:`DEFAULTS`, so the engine's defaults are the only ones.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields
from typing import Optional, Tuple

from .errors import ModalMorphError
from .materials import MATERIALS, Material, material_from

ELEMENTS = ("sclaroff", "axial")
ASSIGNMENTS = ("global", "mutual")
MASSES = ("lumped", "consistent")
SCALES = ("auto", "dense", "reduced")
REFINEMENTS = ("modal-cpd", "none")


@dataclass(frozen=True)
class Options:
    """Engine parameters.

    Units: ``sigma`` and ``radius`` are lengths in the input's unit (applied to both shapes alike);
    ``sigma_factor`` is relative to the mean nearest-neighbour spacing; ``dt`` is in units of
    1/omega_1 and ``k`` of omega_1^2 (omega_1 the first elastic mode's angular frequency); ``tol``
    is relative to the target's bounding-box diagonal.

    Attributes
    ----------
    element : {'sclaroff', 'axial'}
        Sclaroff's isoparametric Gaussian element, or grouped linear axial (bar) elements.
    sigma : float or None
        Gaussian width for the Sclaroff element, in the input's length unit, the same for both
        shapes; None picks ``sigma_factor`` times the mean nearest-neighbour spacing of the
        normalised shapes (the same multiple of each shape's size).
    sigma_factor : float
        Default sigma over the mean nearest-neighbour spacing, dimensionless.
    material : str
        Preset name (see :data:`modalmorph.MATERIALS`); ``E``, ``nu``, ``rho`` override it.
    E, nu, rho : float or None
        Young's modulus (Pa), Poisson's ratio, density (kg/m^3).
    mass : {'consistent', 'lumped'}
        Mass matrix of the axial elements; the Sclaroff element's mass is always its own
        (consistent), so 'lumped' with it is refused.
        Consistent is the default: it matched better on the synthetic pairs (3D precision 0.75
        against 0.65 lumped) and the sparse solver handles it as cheaply.
    match_modes : int or None
        Number of low-order non-rigid modes compared in matching; None picks 32 (24 for the 3D
        Sclaroff element), at most the elastic modes both models have.
    assignment : {'global', 'mutual'}
        One-to-one assignment (Hungarian) or the paper's mutual-best rule.
    max_affinity : float
        Matches whose affinity exceeds this multiple of the median matched affinity are rejected.
    radius : float or None
        Neighbourhood radius for unmatched nodes, input length unit; None: 2 x target spacing.
    refine : {'modal-cpd', 'none'}
        'modal-cpd' refines the modal matching by an EM registration in which the source moves by
        a similarity plus its own low-order modes, penalised by their elastic energy, and gives
        every vertex a point on the target; 'none' is the paper's modal matching alone.
    min_confidence : float
        Vertices whose match confidence (posterior, 0-1) is below this are left unmatched (-1);
        0 matches every vertex.
    modes_fraction : float
        Fraction of the source model's computed modes kept in mode superposition, in (0, 1]: of
        all its modes on the dense paths, of the lowest 80 on the reduced bar path (which then
        adds the target's residual vector).
    damping : (float, float)
        Critical-damping ratios at the low and high end of the retained band (the paper's
        0.005-0.03 rings for hundreds of steps around the target; see the README).
    k : float
        Load stiffness, in units of the fundamental elastic eigenvalue (dimensionless), > 0: it
        is what moves the rigid part (which has no elastic stiffness).
    cx, cv : float
        Initial modal displacement as a fraction of the expected one (paper eq. 3), and initial
        modal velocity as a multiple of the initial displacement (eq. 4), per time unit.
    dt : float
        Time step of the stop test, in units of 1/omega_1 (the fundamental elastic angular
        frequency): the settling time is found on the grid 0, dt, 2 dt, ... (the frames do not
        depend on it beyond that).
    steps : int
        Largest number of time steps of the stop test: the morph spans at most steps x dt.
    frames : int
        Number of frames, evenly spaced in time from the source (time 0) to the settled shape
        (or steps x dt when it does not settle), each the exact solution at its time.
    tol : float
        The morph has settled once the stop test proves every vertex within tol x the target's
        size of the final shape for all later times (position and velocity of every mode); the
        size is 2 sqrt(dim) x the target's RMS distance from its centroid, the bounding-box
        diagonal of a circle or sphere of that RMS radius (the box's own diagonal changes as the
        shape turns, and turned pairs settled a step apart); 0 runs all the steps.
    dim : int or None
        Force 2 or 3; None infers it (3D input with constant z is a 2D contour; a 3D pair on one
        oblique plane is matched and morphed in that plane, its results in world coordinates,
        :mod:`modalmorph.plane`).  2 on 3D input: that plane when the pair shares one, else the
        projection onto x, y.
    scale : {'auto', 'dense', 'reduced'}
        'dense' is the method as published (one dense eigensolve over every node, or every bar
        mode); 'reduced' builds Sclaroff's element on ``nodes`` sampled nodes and carries every
        vertex by its interpolation, or solves the bar truss sparsely for its lowest modes; 'auto'
        takes 'dense' while its time and memory estimate fits (see :mod:`modalmorph.scale`).
    nodes : int or None
        Model nodes per shape on the reduced Sclaroff path (farthest-point samples); None picks
        800 in 3D and 400 in 2D.
    """

    element: str = "sclaroff"
    sigma: Optional[float] = None
    sigma_factor: float = 3.0
    material: str = "polyethylene"
    E: Optional[float] = None
    nu: Optional[float] = None
    rho: Optional[float] = None
    mass: str = "consistent"
    match_modes: Optional[int] = None
    assignment: str = "global"
    max_affinity: float = 4.0
    radius: Optional[float] = None
    refine: str = "modal-cpd"
    min_confidence: float = 0.0
    modes_fraction: float = 0.75
    damping: Tuple[float, float] = (0.7, 1.0)
    k: float = 2.0
    cx: float = 0.0
    cv: float = 0.0
    dt: float = 1.0
    steps: int = 200
    frames: int = 30
    tol: float = 1e-3
    dim: Optional[int] = None
    scale: str = "auto"
    nodes: Optional[int] = None

    def __post_init__(self) -> None:
        # numpy scalars (np.int64(50) steps, np.float32(2) k) are numbers like any other: stored as
        # Python ones, so every check below and the JSON report see int and float.
        for f in fields(self):
            value = getattr(self, f.name)
            plain = (tuple(_plain_number(v) for v in value) if isinstance(value, (tuple, list))
                     else _plain_number(value))
            if plain is not value:
                object.__setattr__(self, f.name, plain)
        _one_of("element", self.element, ELEMENTS)
        _one_of("assignment", self.assignment, ASSIGNMENTS)
        _one_of("mass", self.mass, MASSES)
        if self.element == "sclaroff" and self.mass != "consistent":
            raise ModalMorphError("mass='lumped' applies to the axial element only (the Sclaroff "
                                  "element's mass is its own); use element='axial' or drop mass")
        _one_of("refine", self.refine, REFINEMENTS)
        if not (_finite(self.min_confidence) and 0.0 <= self.min_confidence <= 1.0):
            raise ModalMorphError(f"min_confidence must lie in [0, 1], got {self.min_confidence!r}")
        if self.material not in MATERIALS:
            _one_of("material", self.material, tuple(sorted(MATERIALS)))
        self.material_value  # validates E, nu, rho
        _positive("sigma", self.sigma, allow_none=True)
        _positive("sigma_factor", self.sigma_factor, upper=20.0)
        _positive("radius", self.radius, allow_none=True)
        _positive("max_affinity", self.max_affinity, upper=1e6)
        if self.match_modes is not None and (not _is_int(self.match_modes) or self.match_modes < 1):
            raise ModalMorphError(f"match_modes must be a whole number >= 1, got {self.match_modes!r}")
        if not (_finite(self.modes_fraction) and 0.0 < self.modes_fraction <= 1.0):
            raise ModalMorphError(f"modes_fraction must lie in (0, 1], got {self.modes_fraction!r}")
        if len(tuple(self.damping)) != 2:
            raise ModalMorphError("damping takes two critical-damping ratios (low, high)")
        for z in self.damping:
            if not (_finite(z) and 0.0 <= z <= 10.0):
                raise ModalMorphError(f"damping ratios must lie in [0, 10], got {tuple(self.damping)}")
        _positive("k", self.k, upper=1e6)
        for name in ("cx", "cv"):
            v = getattr(self, name)
            if not (_finite(v) and abs(v) <= 100.0):
                raise ModalMorphError(f"{name} must be a finite number in [-100, 100], got {v!r}")
        _positive("dt", self.dt, upper=1e4)
        if not _is_int(self.steps) or not 1 <= self.steps <= 100000:
            raise ModalMorphError(f"steps must be a whole number in [1, 100000], got {self.steps!r}")
        if not _is_int(self.frames) or not 2 <= self.frames <= 10000:
            raise ModalMorphError(f"frames must be a whole number in [2, 10000], got {self.frames!r}")
        if not (_finite(self.tol) and 0.0 <= self.tol < 1.0):
            raise ModalMorphError(f"tol must lie in [0, 1), got {self.tol!r}")
        if self.dim not in (None, 2, 3):
            raise ModalMorphError(f"dim must be 2, 3 or None, got {self.dim!r}")
        _one_of("scale", self.scale, SCALES)
        if self.nodes is not None and (not _is_int(self.nodes) or not 10 <= self.nodes <= 3000):
            raise ModalMorphError(f"nodes must be a whole number in [10, 3000], got {self.nodes!r}")

    @property
    def material_value(self) -> Material:
        """The :class:`Material` these options describe."""
        return material_from(self.material, self.E, self.nu, self.rho)

    def to_dict(self) -> dict:
        """JSON-serialisable parameters, with the material's resolved E, nu, rho."""
        d = asdict(self)
        d["damping"] = list(d["damping"])
        m = self.material_value
        d.update(E=m.E, nu=m.nu, rho=m.rho)
        return d


OPTION_NAMES = tuple(f.name for f in fields(Options))

#: The options that take one of a fixed set of words (for the CLI, the XML and the Slicer panel).
CHOICES = {"element": ELEMENTS, "assignment": ASSIGNMENTS, "mass": MASSES,
           "material": tuple(MATERIALS), "scale": SCALES, "refine": REFINEMENTS}


def option_help() -> dict[str, str]:
    """One help sentence per option, read from the Attributes section of :class:`Options`."""
    text = (Options.__doc__ or "").split("Attributes", 1)[-1].splitlines()
    out: dict[str, str] = {}
    names: list[str] = []
    for line in text[2:]:
        if line.startswith("    ") and not line.startswith("        ") and ":" in line:
            names = [n.strip() for n in line.split(":", 1)[0].split(",")]
            for n in names:
                out[n] = ""
        elif line.strip() and names:
            for n in names:
                out[n] = (out[n] + " " + line.strip()).strip()
    return out


def make_options(**kwargs) -> Options:
    """Options from keyword arguments; an unknown name is an error naming the valid ones."""
    unknown = sorted(set(kwargs) - set(OPTION_NAMES))
    if unknown:
        raise ModalMorphError(f"unknown option{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
                              f"valid options: {', '.join(OPTION_NAMES)}")
    if "damping" in kwargs and kwargs["damping"] is not None:
        try:
            kwargs["damping"] = tuple(float(z) for z in kwargs["damping"])
        except (TypeError, ValueError):
            raise ModalMorphError("damping takes two critical-damping ratios (low, high)") from None
    return Options(**{k: v for k, v in kwargs.items() if v is not None or k in ("sigma", "radius")})


def _plain_number(v):
    """A real number as a Python int or float (numpy's included); anything else unchanged."""
    if isinstance(v, (bool, int, float, str)) or v is None:
        return v
    if isinstance(v, numbers.Integral):
        return int(v)
    if isinstance(v, numbers.Real):
        return float(v)
    return v


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _positive(name: str, v, upper: float = math.inf, allow_none: bool = False,
              allow_zero: bool = False) -> None:
    if v is None and allow_none:
        return
    ok = _finite(v) and (v >= 0 if allow_zero else v > 0) and v <= upper
    if not ok:
        bound = "[0" if allow_zero else "(0"
        raise ModalMorphError(f"{name} must be a finite number in {bound}, {upper:g}], got {v!r}")


def _one_of(name: str, v, choices: tuple) -> None:
    if v not in choices:
        raise ModalMorphError(f"{name} must be one of {', '.join(choices)}, got {v!r}")


DEFAULTS = Options()

#: The options each stage reads, by stage (the names of ``Morph.timings``; "confidence" is timed
#: with "matching"):
#: :class:`modalmorph.pipeline.Morpher` re-solves only the stages whose options or shapes changed.
#: "model" builds both models and their modes (``match_modes`` is its option: the target's modes
#: are needed up to those the matching compares), "matching" the correspondence (modal matching,
#: refinement, the paper's unmatched-node rule), "confidence" the threshold that undoes the least
#: confident matches (cheap: a dragged threshold does not solve the matching again), "dynamics"
#: the transition and its frames.
STAGE_OPTIONS = {
    "model": ("element", "sigma", "sigma_factor", "material", "E", "nu", "rho", "mass", "dim",
              "scale", "nodes", "match_modes"),
    "matching": ("assignment", "max_affinity", "radius", "refine"),
    "confidence": ("min_confidence",),
    "dynamics": ("modes_fraction", "damping", "k", "cx", "cv", "dt", "steps", "frames", "tol"),
}


def stage_key(opts: Options, stage: str) -> tuple:
    """The values of the options the stage ``stage`` reads (:data:`STAGE_OPTIONS`), comparable."""
    return tuple(getattr(opts, name) for name in STAGE_OPTIONS[stage])
