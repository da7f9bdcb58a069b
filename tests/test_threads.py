"""One BLAS thread while a small model is solved (modalmorph.threads)."""
import numpy as np
import pytest

import modalmorph as mm
from modalmorph import pipeline, synthetic, threads

threadpoolctl = pytest.importorskip("threadpoolctl")


def blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas"]


@pytest.fixture
def two_threads():
    """BLAS at two threads outside the block, so that a limit to one is seen."""
    if not blas_threads():
        pytest.skip("no BLAS library that threadpoolctl can control")
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        yield


def test_small_shapes_run_on_one_thread_and_the_setting_comes_back(two_threads):
    before = blas_threads()
    with threads.blas_threads_for(threads.SINGLE_THREAD_VERTICES):
        assert set(blas_threads()) == {1}
    assert blas_threads() == before


def test_large_shapes_keep_the_libraries_setting(two_threads):
    before = blas_threads()
    with threads.blas_threads_for(threads.SINGLE_THREAD_VERTICES + 1):
        assert blas_threads() == before


def test_morph_solves_a_paper_size_pair_on_one_thread(two_threads, monkeypatch):
    seen = []
    build = pipeline._build

    def spy(*args, **kwargs):
        seen.append(set(blas_threads()))
        return build(*args, **kwargs)

    monkeypatch.setattr(pipeline, "_build", spy)
    c = synthetic.contour_pair(32, 28, seed=1)
    mm.morph(c.source, c.target)
    assert seen == [{1}]
    assert set(blas_threads()) == {2}


def test_without_threadpoolctl_nothing_is_limited(two_threads, monkeypatch):
    monkeypatch.setattr(threads, "_controller", False)
    before = blas_threads()
    with threads.blas_threads_for(10):
        assert blas_threads() == before
    c = synthetic.contour_pair(32, 28, seed=1)
    assert np.all(np.isfinite(mm.morph(c.source, c.target).frames))
