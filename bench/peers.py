"""The registration peers of bench/bench_correspondence.py, all from PyPI (see bench/setup.sh).

A peer given ``budget`` (CPU seconds) checks it after every iteration (through the package's own
callback) and, once spent, raises :class:`BudgetReached` with the registered source of that
iteration, which the harness scores as the peer's result at the budget.

Every peer gets the source Y and the target X already centred and scaled (each side by its own
centroid and RMS radius, :func:`modalmorph.geometry.frame_of`) and returns the registered source
(n1, dim) in the target's normalised frame; the harness maps it back and onto the target surface.
2D contours are given to probreg and open3d with z = 0 (they work in 3D) and read back in (x, y).

Peers (defaults of each package unless said):
- pycpd 2.0.0 rigid (with scale), affine, deformable (alpha = beta = 2), 100 iterations, tol 1e-3;
- probreg 0.3.8 CPD non-rigid (50 iterations), GMMReg rigid (2D: its sigma from the 2D covariance,
  as its 3D estimate is 0 for planar points), GMMTree (rigid), and BCPD twice:
  as shipped, and with its M-step replaced (:class:`HiroseBCPD`) by the update of Hirose, PAMI 2021,
  eqs. for Sigma, v, s and sigma^2: the shipped step divides by sigma^4 where the paper has sigma^2
  (in Sigma and v) and takes the scale from tr(R S_xu) instead of tr(R^T S_xu), which shrinks the
  scale whenever the shapes are turned; our step also maps u to y with the updated similarity;
- open3d point-to-plane ICP (surfaces, target normals from its triangles; contours: point-to-point,
  since in-plane normals leave the out-of-plane motion free), threshold 0.25 RMS radii, 100 iterations;
- the nearest target point after centring and scaling, with no registration (a floor).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np


class BudgetReached(Exception):
    """Raised from a peer's iteration callback once its CPU budget is spent; carries the
    registered source of that iteration (the state the harness then scores)."""

    def __init__(self, state: np.ndarray):
        super().__init__("CPU budget reached")
        self.state = state


def _limit(budget: float | None) -> float:
    return float("inf") if budget is None else time.process_time() + budget


def _pycpd_guard(limit: float) -> Callable:
    def callback(iteration=None, error=None, X=None, Y=None):
        if time.process_time() > limit:
            raise BudgetReached(np.array(Y, dtype=np.float64))
    return callback


def _probreg_guard(limit: float, Y: np.ndarray) -> Callable:
    def callback(tf):
        if time.process_time() > limit:
            raise BudgetReached(_back(tf.transform(_pad3(Y)), Y.shape[1]))
    return callback


def _pad3(p: np.ndarray) -> np.ndarray:
    return p if p.shape[1] == 3 else np.column_stack([p, np.zeros(len(p))])


def _back(p: np.ndarray, dim: int) -> np.ndarray:
    return np.asarray(p, dtype=np.float64)[:, :dim]


def nearest(Y: np.ndarray, X: np.ndarray, **_) -> np.ndarray:
    """No registration: the source as it is after centring and scaling."""
    return Y.copy()


def pycpd_rigid(Y: np.ndarray, X: np.ndarray, budget: float | None = None, **_) -> np.ndarray:
    from pycpd import RigidRegistration

    return RigidRegistration(X=X, Y=Y).register(_pycpd_guard(_limit(budget)))[0]


def pycpd_affine(Y: np.ndarray, X: np.ndarray, budget: float | None = None, **_) -> np.ndarray:
    from pycpd import AffineRegistration

    return AffineRegistration(X=X, Y=Y).register(_pycpd_guard(_limit(budget)))[0]


def pycpd_deformable(Y: np.ndarray, X: np.ndarray, budget: float | None = None, **_) -> np.ndarray:
    from pycpd import DeformableRegistration

    return DeformableRegistration(X=X, Y=Y).register(_pycpd_guard(_limit(budget)))[0]


def probreg_cpd_nonrigid(Y: np.ndarray, X: np.ndarray, budget: float | None = None, **_) -> np.ndarray:
    from probreg import cpd

    res = cpd.registration_cpd(_pad3(Y), _pad3(X), tf_type_name="nonrigid",
                               callbacks=[_probreg_guard(_limit(budget), Y)])
    return _back(res.transformation.transform(_pad3(Y)), Y.shape[1])


def probreg_gmmreg(Y: np.ndarray, X: np.ndarray, budget: float | None = None, **_) -> np.ndarray:
    from probreg import l2dist_regs

    kw = {}
    if Y.shape[1] == 2:
        # its own sigma estimate, det(3D covariance)^(1/6), is 0 for planar input: the 2D analogue
        c = np.cov((Y - Y.mean(axis=0)).T)
        kw = {"use_estimated_sigma": False, "sigma": float(np.linalg.det(c) ** 0.25)}
    tf = l2dist_regs.registration_gmmreg(_pad3(Y), _pad3(X), tf_type_name="rigid",
                                         callbacks=[_probreg_guard(_limit(budget), Y)], **kw)
    return _back(tf.transform(_pad3(Y)), Y.shape[1])


def probreg_gmmtree(Y: np.ndarray, X: np.ndarray, budget: float | None = None, **_) -> np.ndarray:
    from probreg import gmmtree

    res = gmmtree.registration_gmmtree(_pad3(Y), _pad3(X), callbacks=[_probreg_guard(_limit(budget), Y)])
    return _back(res.transformation.transform(_pad3(Y)), Y.shape[1])


def probreg_bcpd_shipped(Y: np.ndarray, X: np.ndarray, budget: float | None = None, **_) -> np.ndarray:
    from probreg import bcpd

    tf = bcpd.registration_bcpd(_pad3(Y), _pad3(X), callbacks=[_probreg_guard(_limit(budget), Y)])
    return _back(tf.transform(_pad3(Y)), Y.shape[1])


def _hirose_class():
    """probreg's CombinedBCPD with the M-step written from Hirose (PAMI 2021), built on first use."""
    import scipy.special as sps
    from probreg import bcpd, transformation

    class HiroseBCPD(bcpd.CombinedBCPD):
        """CombinedBCPD whose M-step follows Hirose's update (E-step, kernel, defaults as shipped)."""

        @staticmethod
        def _maximization_step(source, target, rigid_trans, estep_res, gmat_inv, lmd, k, sigma2_p=None):
            nu_d, nu, n_hat, px, x_hat = estep_res
            m, dim = source.shape
            s, R, t = rigid_trans.scale, rigid_trans.rot, rigid_trans.t
            ratio = s * s / sigma2_p                                     # s^2 / sigma^2
            sigma = np.linalg.inv(lmd * gmat_inv + ratio * np.diag(nu))   # posterior covariance of v
            # x_hat mapped back by the current similarity, minus the source
            back = (x_hat - t) @ R / s - source
            v = ratio * sigma @ (nu[:, None] * back)
            u = source + v
            alpha = np.exp(sps.psi(k + nu) - sps.psi(k * m + n_hat))
            x_bar = nu @ x_hat / n_hat
            u_bar = nu @ u / n_hat
            sig_bar = float(nu @ np.diag(sigma)) / n_hat
            dx, du = x_hat - x_bar, u - u_bar
            s_xu = (nu[:, None] * dx).T @ du / n_hat
            s_uu = (nu[:, None] * du).T @ du / n_hat + sig_bar * np.eye(dim)
            phi, _, psi_t = np.linalg.svd(s_xu)
            c = np.ones(dim)
            c[-1] = np.linalg.det(phi @ psi_t)
            R_new = (phi * c) @ psi_t
            s_new = float(np.trace(R_new.T @ s_xu) / np.trace(s_uu))
            t_new = x_bar - s_new * R_new @ u_bar
            y_hat = s_new * u @ R_new.T + t_new
            sigma2 = (float(nu_d @ (target * target).sum(1)) - 2.0 * float((px * y_hat).sum())
                      + float(nu @ (y_hat * y_hat).sum(1))) / (n_hat * dim) + s_new ** 2 * sig_bar
            return bcpd.MstepResult(transformation.CombinedTransformation(R_new, t_new, s_new, v), u,
                                    sigma, alpha, sigma2)

        def maximization_step(self, target, rigid_trans, estep_res, sigma2_p=None):
            return self._maximization_step(self._source, target, rigid_trans, estep_res, self.gmat_inv,
                                           self.lmd, self.k, sigma2_p)

    return HiroseBCPD


def probreg_bcpd_patched(Y: np.ndarray, X: np.ndarray, budget: float | None = None, **_) -> np.ndarray:
    reg = _hirose_class()(_pad3(Y))
    reg.set_callbacks([_probreg_guard(_limit(budget), Y)])
    tf = reg.registration(_pad3(X))
    return _back(tf.transform(_pad3(Y)), Y.shape[1])


def open3d_icp(Y: np.ndarray, X: np.ndarray, target_triangles: np.ndarray | None = None, **_) -> np.ndarray:
    import open3d as o3d

    reg = o3d.pipelines.registration
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(_pad3(Y)))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(_pad3(X)))
    if Y.shape[1] == 3 and target_triangles is not None:
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(X),
                                         o3d.utility.Vector3iVector(np.asarray(target_triangles, np.int32)))
        mesh.compute_vertex_normals()
        tgt.normals = mesh.vertex_normals
        method = reg.TransformationEstimationPointToPlane()
    else:
        method = reg.TransformationEstimationPointToPoint()
    res = reg.registration_icp(src, tgt, 0.25, np.eye(4), method,
                               reg.ICPConvergenceCriteria(max_iteration=100))
    T = np.asarray(res.transformation)
    return _back(_pad3(Y) @ T[:3, :3].T + T[:3, 3], Y.shape[1])


def preimport() -> None:
    """Import the peers' packages once, before the timed calls (open3d alone takes seconds)."""
    import importlib

    for mod in ("pycpd", "probreg.cpd", "probreg.bcpd", "probreg.l2dist_regs", "probreg.gmmtree", "open3d"):
        try:
            importlib.import_module(mod)
        except ImportError:  # that peer's rows will report the error
            pass


#: label -> function(Y, X, target_triangles=...) -> registered Y; table order.
PEERS: dict[str, Callable[..., np.ndarray]] = {
    "nearest point (centred, scaled)": nearest,
    "pycpd rigid": pycpd_rigid,
    "pycpd affine": pycpd_affine,
    "pycpd deformable": pycpd_deformable,
    "probreg CPD non-rigid": probreg_cpd_nonrigid,
    "probreg BCPD as shipped": probreg_bcpd_shipped,
    "probreg BCPD, Hirose M-step": probreg_bcpd_patched,
    "probreg GMMReg rigid": probreg_gmmreg,
    "probreg GMMTree": probreg_gmmtree,
    "open3d ICP point-to-plane": open3d_icp,
}

#: Peers that are linear-time or near it, the only ones tried on the 100,000-vertex pair.
SCALABLE = ("nearest point (centred, scaled)", "open3d ICP point-to-plane")
