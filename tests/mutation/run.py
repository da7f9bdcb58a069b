"""Mutation check: hand-written mutants of the FEM, dynamics and EM code must each be killed by the
tests.

    python tests/mutation/run.py [--jobs 2] [--only NAME ...] [--list]

Each mutant replaces one exact snippet of one module (a flipped sign, a dropped term, one
perturbed matrix entry or constant) in a temporary copy of ``python/modalmorph``, and runs the
tests aimed at that code against the copy (``PYTHONPATH`` points at it; the copy's import path
is checked first).  The check passes only if the unmutated copy passes those tests and every
mutant makes at least one of them fail.  A snippet that no longer occurs exactly once is an
error, so a mutant cannot silently stop applying when its code changes: update it.
Exit status 0 when every mutant is killed, 1 otherwise.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / "python" / "modalmorph"
TESTS = REPO / "tests"


@dataclass(frozen=True)
class Mutant:
    """One change to one module and the tests that must notice it."""

    name: str
    module: str          # path under python/modalmorph
    original: str        # exact snippet, must occur once
    mutated: str
    tests: tuple         # pytest node ids relative to tests/


GAUSSIAN = ("test_gaussian.py::test_closed_forms_match_quadrature_entry_by_entry",)
MODES = ("test_modes.py::test_gaussian_elastic_modes_solve_the_nodal_problem_without_rigid_part",
         "test_modes.py::test_gaussian_rigid_modes_are_exact")
BARS = ("test_axial.py::test_row_assembly_equals_coo_assembly_bit_for_bit",
        "test_axial.py::test_matrices_symmetric_semidefinite_and_mass_conserved",
        "test_axial.py::test_rigid_fields_are_the_truss_null_space_and_its_rigid_modes")
INTERPOLATION = ("test_scale.py::test_interpolation_reproduces_the_modes_at_the_nodes",)
DELAUNAY = ("test_axial.py::test_a_pixel_contour_truss_does_not_depend_on_its_pose",
            "test_axial.py::test_collinear_hull_points_are_not_bridged_and_cocircular_cells_get_both_diagonals")

MUTANTS = (
    # fem/gaussian.py: the closed forms
    Mutant("mass-width", "fem/gaussian.py",
           "* np.exp(-d2 / (4.0 * sigma * sigma))", "* np.exp(-d2 / (2.0 * sigma * sigma))", GAUSSIAN),
    Mutant("stiffness-diagonal-sign", "fem/gaussian.py",
           "(0.5 - diff[a] ** 2 / (4.0 * s2))", "(0.5 + diff[a] ** 2 / (4.0 * s2))", GAUSSIAN),
    Mutant("stiffness-offdiagonal-sign", "fem/gaussian.py",
           "block = -beta * (alpha + xi) * scale", "block = beta * (alpha + xi) * scale", GAUSSIAN),
    Mutant("stiffness-shear-term-dropped", "fem/gaussian.py",
           "block = same[a] + xi * sum(same[c] for c in range(n) if c != a)", "block = same[a]",
           GAUSSIAN),
    Mutant("stiffness-3d-constant", "fem/gaussian.py",
           "scale = np.pi ** (n / 2.0) * sigma ** (n - 2)", "scale = np.pi ** (n / 2.0) * sigma ** (n - 2) * (1.0 if n == 2 else 1.01)",
           GAUSSIAN),
    Mutant("gaussian-width", "fem/gaussian.py",
           "return np.exp(-d2 / (2.0 * sigma * sigma))", "return np.exp(-d2 / (2.2 * sigma * sigma))",
           ("test_gaussian.py::test_gaussian_matrix_is_one_on_diagonal_and_decays",) + MODES),
    # fem/modes.py: basis reduction, rigid part, eigenvalue rounding, truss rigid modes
    Mutant("basis-not-mass-normalised", "fem/modes.py",
           "T = V[:, keep] / np.sqrt(w[keep])", "T = V[:, keep]", MODES),
    Mutant("rigid-constraint-on-coefficients", "fem/modes.py",
           "h, tau, rank = _complement(np.concatenate([R_cm[a * m:(a + 1) * m].T @ GT for a in range(dim)],",
           "h, tau, rank = _complement(np.concatenate([R_cm[a * m:(a + 1) * m].T @ T for a in range(dim)],",
           MODES),
    Mutant("null-space-reflected-back", "fem/modes.py",
           'restricted = _reflect(h, tau, _reflect(h, tau, A.T, "T").T, "T")[rank:, rank:]',
           'restricted = _reflect(h, tau, _reflect(h, tau, A.T, "T").T, "N")[rank:, rank:]', MODES),
    Mutant("projected-stiffness-diagonal-block-only", "fem/modes.py",
           "block = left[:, (b - a) * m:(b - a + 1) * m] @ T", "block = left[:, :m] @ T", MODES),
    Mutant("target-subset-without-rigid", "fem/modes.py",
           "wanted = size if count is None else int(min(max(count - n_r, 1), size))",
           "wanted = size if count is None else int(min(max(count, 1), size))",
           ("test_modes.py::test_lowest_modes_only_are_the_full_solve_s_lowest",)),
    Mutant("negative-eigenvalues-clamped", "fem/modes.py",
           "if np.any(values < -ZERO_RTOL * scale):", "if False:",
           ("test_modes.py::test_negative_eigenvalues_are_refused_and_rounding_is_zeroed",)),
    Mutant("rigid-share-sorted-wrong-way", "fem/modes.py",
           "rigid[np.argsort(-frac, kind=\"stable\")", "rigid[np.argsort(frac, kind=\"stable\")",
           BARS),
    # fem/rigid.py
    Mutant("rotation-field-not-skew", "fem/rigid.py",
           "B[:, p, dim + e] = -c[:, q]", "B[:, p, dim + e] = c[:, q]", BARS),
    # fem/axial.py
    Mutant("bar-stiffness-length", "fem/axial.py",
           "ke = (material.E * BAR_AREA / length)", "ke = (material.E * BAR_AREA * length)", BARS),
    Mutant("consistent-mass-off-diagonal", "fem/axial.py",
           "weighted = np.concatenate([2.0 * bar_mass / 6.0, bar_mass / 6.0])",
           "weighted = np.concatenate([2.0 * bar_mass / 6.0, bar_mass / 5.0])", BARS),
    Mutant("delaunay-cocircular-ties-ignored", "fem/axial.py",
           "tied = gap <= DEGENERATE_RTOL * radius[t]", "tied = gap < 0.0", DELAUNAY),
    Mutant("delaunay-flat-triangles-kept", "fem/axial.py",
           "flat = np.abs(cross) <= DEGENERATE_RTOL * longest", "flat = np.abs(cross) < 0.0", DELAUNAY),
    # fem/reduced.py
    Mutant("farthest-point-ties-by-rounding", "fem/reduced.py",
           "np.greater_equal(d2, (1.0 - TIE_RTOL) * float(d2.max()), out=near)",
           "np.greater_equal(d2, float(d2.max()), out=near)",
           ("test_scale.py::test_farthest_point_sample_of_grid_points_does_not_depend_on_their_pose",)),
    Mutant("interpolation-width", "fem/reduced.py",
           "scale = -1.0 / (2.0 * sigma * sigma)", "scale = -1.0 / (2.1 * sigma * sigma)", INTERPOLATION),
    Mutant("interpolation-rigid-part-sign", "fem/reduced.py",
           "out += (rigid_basis(points, nodes.mean(axis=0)) @ a)",
           "out -= (rigid_basis(points, nodes.mean(axis=0)) @ a)", INTERPOLATION),
    # dynamics/superposition.py: damping and the exact propagators
    Mutant("stiffness-sign-in-propagator", "dynamics/superposition.py",
           "A[:, XI_DOT, XI] = -kappa", "A[:, XI_DOT, XI] = kappa",
           ("test_dynamics.py::test_undamped_free_motion_conserves_energy",
            "test_dynamics.py::test_propagator_is_the_exact_solution_with_the_onset")),
    Mutant("damping-sign-in-propagator", "dynamics/superposition.py",
           "A[:, XI_DOT, XI_DOT] = -c", "A[:, XI_DOT, XI_DOT] = c",
           ("test_dynamics.py::test_propagator_is_the_exact_solution_with_the_onset",
            "test_dynamics.py::test_propagator_stable_for_any_step_with_default_damping")),
    Mutant("rayleigh-high-end-unloaded", "dynamics/superposition.py",
           "c_hi = 2.0 * zeta[1] * np.sqrt(hi + k)", "c_hi = 2.0 * zeta[1] * np.sqrt(hi)",
           ("test_dynamics.py::test_rayleigh_hits_both_target_ratios",)),
    Mutant("no-low-ratio-below-band", "dynamics/superposition.py",
           "return np.where(lam < float(band.min()), low, a + b * lam)", "return a + b * lam",
           ("test_dynamics.py::test_damping_below_the_band_takes_the_low_ratio",)),
    Mutant("spectral-radius-fast-root", "dynamics/superposition.py",
           "slow = -0.5 * c + np.sqrt(np.maximum(0.25 * c * c - kappa, 0.0))",
           "slow = -0.5 * c - np.sqrt(np.maximum(0.25 * c * c - kappa, 0.0))",
           ("test_dynamics.py::test_spectral_radius_is_the_true_bound",)),
    # dynamics/energy.py
    Mutant("modal-energy-half-dropped", "dynamics/energy.py",
           "return 0.5 * (x * x) @ np.maximum(values, 0.0) / young",
           "return (x * x) @ np.maximum(values, 0.0) / young",
           ("test_axial.py::test_modal_energy_equals_the_nodal_energy",)),
    # correspond/refine.py: the EM's extrapolated tail
    Mutant("extrapolation-kept-on-step-alone", "correspond/refine.py",
           "lower = landed.sigma2 < (1.0 - tolerance) * state.sigma2", "lower = False",
           ("test_refine.py::test_a_real_slide_runs_to_convergence_not_to_the_cap",)),
    Mutant("extrapolation-unbounded", "correspond/refine.py",
           "jumped = _extrapolated(history, X, Phi, EXTRAPOLATION_LIMIT)",
           "jumped = _extrapolated(history, X, Phi, math.inf)",
           ("test_refine.py::test_real_slices_keep_their_scanner_orientation",)),
)


#: A pytest plugin loaded into every run: it stops the session unless the package the tests import
#: is the temporary copy (the project's pytest configuration puts python/ on the path itself, so
#: that has to be switched off, and this proves it was).
PROBE = """
import os


def pytest_sessionstart(session):
    import modalmorph
    if not modalmorph.__file__.startswith(os.environ["MM_MUTATION_ROOT"]):
        raise SystemExit("mutation check: the tests import " + modalmorph.__file__ + ", not the copy")
"""


def _copy(root: Path) -> Path:
    """A copy of the package under root/python/modalmorph (no caches), and the probe plugin."""
    target = root / "python" / "modalmorph"
    shutil.copytree(PACKAGE, target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "data"))
    # The data folder is large and read-only: link it instead of copying.
    os.symlink(PACKAGE / "data", target / "data")
    (root / "python" / "_mm_mutation_probe.py").write_text(PROBE)
    return target


def _env(root: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root / "python")
    env["MM_MUTATION_ROOT"] = str(root)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.pop("MODALMORPH_REQUIRE_PARAVIEW", None)
    return env


def _pytest(root: Path, tests: tuple, timeout: float) -> tuple[int, str]:
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-p", "_mm_mutation_probe",
           "--no-header", "-o", "addopts=", "-o", "pythonpath="] + [str(TESTS / t) for t in tests]
    try:
        run = subprocess.run(cmd, cwd=str(REPO), env=_env(root), capture_output=True, text=True,
                             timeout=timeout)
    except subprocess.TimeoutExpired:
        return -1, "timed out"
    tail = (run.stdout + run.stderr).strip().splitlines()
    return run.returncode, tail[-1] if tail else ""


def _apply(package: Path, mutant: Mutant) -> None:
    path = package / mutant.module
    text = path.read_text()
    count = text.count(mutant.original)
    if count != 1:
        raise RuntimeError(f"mutant {mutant.name}: its snippet occurs {count} times in "
                           f"{mutant.module}; update the mutant to the current code")
    path.write_text(text.replace(mutant.original, mutant.mutated))


def _run_mutant(mutant: Mutant, timeout: float) -> tuple[Mutant, str, str, float]:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mm-mutant-") as tmp:
        root = Path(tmp)
        package = _copy(root)
        try:
            _apply(package, mutant)
        except RuntimeError as exc:
            return mutant, "stale", str(exc), time.perf_counter() - t0
        code, tail = _pytest(root, mutant.tests, timeout)
    # pytest exits 1 when a test failed: the mutant is killed.  0 means it survived; anything
    # else (collection error, timeout) is reported as an error, not as a kill.
    status = {0: "SURVIVED", 1: "killed"}.get(code, "error")
    return mutant, status, tail, time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--only", nargs="*", default=None, help="mutant names to run")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--timeout", type=float, default=240.0, help="seconds per pytest run")
    args = parser.parse_args()
    mutants = [m for m in MUTANTS if args.only is None or m.name in args.only]
    if args.list:
        for m in mutants:
            print(f"{m.name:36s} {m.module:28s} {', '.join(m.tests)}")
        return 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mm-mutant-base-") as tmp:
        root = Path(tmp)
        _copy(root)
        probe = subprocess.run([sys.executable, "-c", "import modalmorph; print(modalmorph.__file__)"],
                               env=_env(root), capture_output=True, text=True, cwd=str(REPO))
        if not probe.stdout.strip().startswith(str(root)):
            print(f"the copy is not what the tests import ({probe.stdout.strip() or probe.stderr.strip()})")
            return 1
        tests = tuple(dict.fromkeys(t for m in mutants for t in m.tests))
        code, tail = _pytest(root, tests, args.timeout)
        if code != 0:
            print(f"the unmutated code fails the targeted tests ({tail}); fix that first")
            return 1
    print(f"baseline: {len(tests)} targeted tests pass on the unmutated copy "
          f"({time.perf_counter() - t0:.0f} s)")
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(lambda m: _run_mutant(m, args.timeout), mutants))
    failed = 0
    for mutant, status, tail, seconds in results:
        failed += status != "killed"
        print(f"{status:8s} {mutant.name:36s} {mutant.module:28s} {seconds:5.1f} s  {tail}")
    killed = len(results) - failed
    print(f"{killed}/{len(results)} mutants killed in {time.perf_counter() - t0:.0f} s")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
