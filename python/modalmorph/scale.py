"""Which path a problem takes (dense, or the scalable reduced one), from a time and memory estimate,
and the guard that refuses a dense step that would not fit.

Paths
-----
``dense``
    The method as published: Sclaroff's element on every node, or every mode of the bar truss,
    from one dense generalized eigensolve per shape; O(N^2) memory and O(N^3) time in the
    N = nodes x dim degrees of freedom.
``reduced``
    Sclaroff's element on ``nodes`` farthest-point samples of each shape, every vertex carried by
    the element's interpolation (:mod:`modalmorph.fem.reduced`); or the bar truss at full resolution
    with sparse matrices and only its :data:`AXIAL_MODES` lowest modes (shift-invert Lanczos).
``auto``
    ``dense`` when its estimate is within :data:`AUTO_SECONDS` and :data:`AUTO_BYTES`, else
    ``reduced``.

The estimates use constants measured on a 2-core machine (numpy/scipy with OpenBLAS, see
``docs/scale.md``); they are meant to tell seconds from hours, not to predict to the second.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional

from .errors import ModalMorphError

#: Seconds per (degree of freedom)^3 of one dense symmetric generalized eigensolve (3,000 dof took
#: about 5 s on the reference machine).
SECONDS_PER_DOF3 = 1.9e-10
#: Dense matrices of N^2 doubles alive at the peak of one dense model (stiffness, basis change,
#: projected matrix, eigenvectors, eigh workspace).
DENSE_COPIES = 6
#: ``auto`` picks the dense path when both shapes' eigensolves are estimated within these.
AUTO_SECONDS = 30.0
AUTO_BYTES = 2 * 1024 ** 3
#: An explicit ``scale='dense'`` is refused beyond these.
GUARD_SECONDS = 600.0
GUARD_BYTES = 8 * 1024 ** 3
#: Default reduced node count m per dimension (see ``docs/scale.md`` for the measurements).
DEFAULT_NODES = {2: 400, 3: 800}
#: Modes computed by the sparse bar solver on the reduced path (all are used by the dynamics).
AXIAL_MODES = 80


@dataclass(frozen=True)
class Plan:
    """The path chosen for one pair of shapes.

    Attributes
    ----------
    path : {'dense', 'reduced'}
        The path used.
    requested : {'auto', 'dense', 'reduced'}
        The ``scale`` option.
    nodes : int or None
        Model nodes per shape on the reduced Sclaroff path (None otherwise).
    modes : int or None
        Modes computed per shape on the reduced bar path (None otherwise).
    dense_seconds, dense_bytes : float
        Estimated time (s) and peak memory (bytes) of the dense eigensolves of both shapes.
    reason : str
        Why this path.
    """

    path: str
    requested: str
    nodes: Optional[int]
    modes: Optional[int]
    dense_seconds: float
    dense_bytes: float
    reason: str

    def to_dict(self) -> dict:
        """JSON-serialisable form (for reports)."""
        return asdict(self)


def dense_estimate(counts: tuple[int, ...], dim: int) -> tuple[float, float]:
    """Estimated seconds (sum over shapes) and peak bytes (largest shape) of dense eigensolves of
    models with ``counts`` nodes each in ``dim`` dimensions."""
    dofs = [n * dim for n in counts]
    return (sum(SECONDS_PER_DOF3 * float(d) ** 3 for d in dofs),
            max(8.0 * DENSE_COPIES * float(d) ** 2 for d in dofs))


def _fmt_bytes(b: float) -> str:
    return f"{b / 1024 ** 3:.1f} GB" if b >= 1024 ** 3 else f"{b / 1024 ** 2:.0f} MB"


def _fmt_seconds(s: float) -> str:
    return f"{s / 3600:.1f} h" if s >= 3600 else (f"{s / 60:.1f} min" if s >= 60 else f"{s:.1f} s")


def check_dense(counts: tuple[int, ...], dim: int, element: str,
                dof_limit: Optional[int] = None) -> None:
    """Refuse a dense model that would exceed :data:`GUARD_SECONDS` or :data:`GUARD_BYTES`, or
    ``dof_limit`` degrees of freedom per shape.

    Raises
    ------
    ModalMorphError
        Naming the size, the estimate and the option that fits.
    """
    seconds, peak = dense_estimate(counts, dim)
    within = dof_limit is None or max(counts) * dim <= dof_limit
    if seconds <= GUARD_SECONDS and peak <= GUARD_BYTES and within:
        return
    n = max(counts)
    what = "Sclaroff model" if element == "sclaroff" else "dense bar model (all modes)"
    fits = (f"scale='reduced' (the element on nodes={DEFAULT_NODES[dim]} sampled nodes, every "
            "vertex interpolated) or element='axial'" if element == "sclaroff" else
            f"scale='reduced' (sparse solve of the {AXIAL_MODES} lowest modes)")
    raise ModalMorphError(
        f"a dense {what} of {n} nodes has {n * dim} degrees of freedom: estimated "
        f"{_fmt_seconds(seconds)} and {_fmt_bytes(peak)} peak memory, beyond the limits of "
        f"{_fmt_seconds(GUARD_SECONDS)}, {_fmt_bytes(GUARD_BYTES)}"
        + ("" if dof_limit is None else f" and {dof_limit} degrees of freedom") + f"; use {fits}")


def plan(n1: int, n2: int, dim: int, element: str, scale: str, nodes: Optional[int]) -> Plan:
    """The path for shapes of n1 and n2 nodes (see the module docstring); the guard itself
    (:func:`check_dense`) runs when each model is built."""
    m = int(nodes) if nodes is not None else DEFAULT_NODES[dim]
    seconds, peak = dense_estimate((n1, n2), dim)
    if scale == "dense":
        path, reason = "dense", "requested"
    elif scale == "reduced":
        path, reason = "reduced", "requested"
    elif element == "sclaroff" and max(n1, n2) <= m:
        path, reason = "dense", f"no shape has more than nodes={m} nodes"
    elif seconds <= AUTO_SECONDS and peak <= AUTO_BYTES:
        path, reason = "dense", (f"dense estimate {_fmt_seconds(seconds)}, {_fmt_bytes(peak)} within "
                                 f"{_fmt_seconds(AUTO_SECONDS)}, {_fmt_bytes(AUTO_BYTES)}")
    else:
        path, reason = "reduced", (f"dense estimate {_fmt_seconds(seconds)}, {_fmt_bytes(peak)} beyond "
                                   f"{_fmt_seconds(AUTO_SECONDS)}, {_fmt_bytes(AUTO_BYTES)}")
    reduced_sclaroff = path == "reduced" and element == "sclaroff"
    return Plan(path=path, requested=scale, nodes=m if reduced_sclaroff else None,
                modes=AXIAL_MODES if (path == "reduced" and element == "axial") else None,
                dense_seconds=seconds, dense_bytes=peak, reason=reason)
