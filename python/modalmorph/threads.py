"""How many threads BLAS and LAPACK use while a small model is solved.

A paper-size model's matrices are a few hundred rows: OpenBLAS's threads cost more to wake and
synchronise than they save, so the whole ``morph`` of such a pair runs faster on one thread.
Measured on the 2-core development machine (pip numpy 2.4 / scipy 1.17 on OpenBLAS 0.3.31 / 0.3.30,
2 threads by default; a synthetic surface pair of n -> 0.85 n vertices, least of 3 runs): 1.84 x
faster at 300 vertices, 1.59 x at 600, 1.16 x at 1,000; 1.04-1.07 x at 2,000-20,000, where more
cores may pay, so the limit stops at :data:`SINGLE_THREAD_VERTICES`.  Debian's OpenBLAS 0.3.21
(ParaView 5.11's stack) keeps such small products on one thread itself: there the limit saves
about 3 % (synthetic surface 120 -> 100: 0.071 against 0.073 s).

The limit is set through threadpoolctl (a dependency of the pip package; Debian:
``python3-threadpoolctl``) for the BLAS libraries only, and undone on leaving.  A blocked
product's sums are ordered by its threads, so under the limit a small pair gives the same result
whatever the machine's thread setting; without threadpoolctl nothing is limited, and the frames
differ from the one-thread ones by rounding only (synthetic pairs of 60-400 vertices, coordinates
of order 100: 1e-13 to 2e-7 in the input unit).
"""
from __future__ import annotations

import contextlib
from typing import Iterator

#: Largest shape (vertices, the larger of source and target) solved with one BLAS thread.
SINGLE_THREAD_VERTICES = 1000

#: threadpoolctl's controller once made; False once its import failed; None before the first use.
_controller = None


def _blas_controller():
    """threadpoolctl's controller of the loaded BLAS libraries, made once (its search of the
    loaded libraries takes about 0.8 ms; a limit through a kept controller 0.02 ms); None
    without threadpoolctl."""
    global _controller
    if _controller is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _controller = False
        else:
            _controller = ThreadpoolController()
    return None if _controller is False else _controller


@contextlib.contextmanager
def blas_threads_for(vertices: int) -> Iterator[None]:
    """One BLAS thread inside the block when the larger shape has at most
    :data:`SINGLE_THREAD_VERTICES` vertices (``vertices``); otherwise, or without threadpoolctl,
    the libraries' own setting."""
    controller = _blas_controller() if vertices <= SINGLE_THREAD_VERTICES else None
    if controller is None:
        yield
        return
    with controller.limit(limits=1, user_api="blas"):
        yield
