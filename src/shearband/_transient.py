"""The transient scene: dilatancy building up after shearing starts, and its own result type."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ._case import Case
from ._result import Stats, Status, _readonly
from .errors import CaseFileError, ConvergenceError
from .numerics._output import band_radius
from .numerics._relaxation import RadialGrid, domain_radius, make_pde

__all__ = ["Transient", "relax"]

#: solve_ivp (BDF) tolerances of the time integration: phi is a packing fraction of order 0.5
#: that varies by delta_phi ~ 1e-2, so these keep the time error near 1e-8 of delta_phi.
TIME_RTOL, TIME_ATOL = 1e-8, 1e-11
#: Limits checked before a run starts. Beyond a million relaxation times the state has been
#: steady to round-off for ages, and py-pde's stepper fails there (t_end = 1e10 tau0 with
#: relaxation_time = 10: an AttributeError from inside py-pde).
MAX_RELAXATION_TIMES = 1e6
#: The recorded snapshots (phi, V on the faces, and the cell values) at 8 bytes a number.
MAX_SNAPSHOT_BYTES = 2**30


@dataclass(frozen=True, eq=False)
class Transient:
    """phi(r, t), V(r, t) and r_half(t) of the transient dilatancy scene.

    ``t`` (n_t,) in tau0; ``r`` (n_r,) the cell faces of the grid, 0..R, in grain diameters;
    ``phi`` and ``V`` (n_t, n_r); ``A`` and ``r_half`` (n_t,). ``residual`` is max |d phi/dt|
    (1/tau0) at the last snapshot: small when the scene has reached its steady state.
    """

    t: np.ndarray
    r: np.ndarray
    phi: np.ndarray
    V: np.ndarray
    A: np.ndarray
    r_half: np.ndarray
    status: Status
    message: str
    residual: float
    stats: Stats
    source: str
    method: str = "pypde"

    def __post_init__(self) -> None:
        for name in ("t", "r", "phi", "V", "A", "r_half"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))

    @property
    def success(self) -> bool:
        return self.status is Status.success


def check_limits(case: Case) -> None:
    """CaseFileError, with the estimate, when the transient run exceeds a limit (see relax)."""
    settings = case.transient
    assert settings is not None
    spans = settings.t_end / settings.relaxation_time
    if spans > MAX_RELAXATION_TIMES:
        raise CaseFileError(
            f"{case.source}: transient.t_end = {settings.t_end:g}: {spans:.3g} relaxation times "
            f"(relaxation_time = {settings.relaxation_time:g} tau0): expected at most "
            f"{MAX_RELAXATION_TIMES:g} (t_end <= {MAX_RELAXATION_TIMES * settings.relaxation_time:g} "
            "tau0); the state is steady long before", file=case.source, key="transient.t_end")
    size = 8.0 * len(settings.snapshots) * (3 * (settings.cells + 1) + 2)
    if size > MAX_SNAPSHOT_BYTES:
        raise CaseFileError(
            f"{case.source}: transient.snapshots: {len(settings.snapshots)} snapshots of "
            f"{settings.cells} cells need {size / 2**30:.3g} GiB: expected at most "
            f"{MAX_SNAPSHOT_BYTES / 2**30:g} GiB", file=case.source, key="transient.snapshots")


def relax(case: Case, *, throw: bool = True) -> Transient:
    """Run the transient scene of ``case`` (its ``[transient]`` table) and return a Transient.

    Solves, from phi(r, 0) = phi_inf,

        relaxation_time d(phi)/dt = smoothing^2 phi'' - (phi - phi_ss(P[phi](r))),
        phi'(0) = 0,   phi(R) = phi_inf,

    with P[phi] recomputed at every evaluation (the machinery of the ``pypde`` solver,
    :mod:`~shearband.numerics._relaxation`: ``cells`` cells on [0, R], R the quadrature bound,
    second order in space) and py-pde's ``scipy`` solver (BDF, rtol 1e-8) in time, recording
    the snapshots. Failure policy as :func:`shearband.solve`: with ``throw=True`` a failed run
    raises ConvergenceError; a case without ``[transient]`` is a CaseFileError, and so is a run
    beyond the limits checked before it starts (``t_end`` over MAX_RELAXATION_TIMES relaxation
    times, snapshots over MAX_SNAPSHOT_BYTES). The last snapshot is t_end itself: py-pde can
    reach t_end without recording it, and then the final state is that snapshot.
    """
    import pde
    settings = case.transient
    if settings is None:
        raise CaseFileError(f"{case.source}: transient: missing table [transient] "
                            "(relax runs the transient scene)", file=case.source, key="transient")
    check_limits(case)
    start = time.perf_counter()
    grid = RadialGrid(case.model, settings.cells, domain_radius(case.model))
    eq, state = make_pde(grid, settings.relaxation_time)
    storage = pde.MemoryStorage()
    tracker = storage.tracker(interrupts=pde.FixedInterrupts(list(settings.snapshots)))
    status, message = Status.success, Status.success.value
    final = None
    try:
        final, info = eq.solve(state, t_range=settings.t_end, tracker=[tracker], backend="scipy",
                               solver="scipy", method="BDF", jac=eq.jac, rtol=TIME_RTOL,
                               atol=TIME_ATOL, ret_info=True)
        nfev = int(info.get("solver", {}).get("steps", 0))
        reached = info.get("controller", {}).get("t_final") == settings.t_end
    except (RuntimeError, FloatingPointError) as exc:  # py-pde's solver errors, NaN in the rate
        status, nfev, reached = Status.solver_failed, 0, False
        message = f"py-pde scipy solver (BDF) failed: {exc}. {status.value}"
    times = [float(v) for v in storage.times]
    data = [np.asarray(d) for d in storage.data]
    if reached and len(times) == len(settings.snapshots) - 1 and final is not None:
        times.append(settings.t_end)
        data.append(np.asarray(final.data))
    if status is Status.success and len(times) != len(settings.snapshots):
        status = Status.solver_failed
        message = (f"py-pde recorded {len(times)} of the {len(settings.snapshots)} snapshots "
                   f"(to t = {times[-1] if times else 0.0:.4g} of t_end = {settings.t_end:.4g} "
                   f"tau0). {status.value}")
    t = np.array(times, dtype=float)
    phis = np.array(data).reshape(len(t), grid.cells)
    faces = grid.faces
    n = len(t)
    phi_f, V, A, r_half = (np.empty((n, faces.size)), np.empty((n, faces.size)),
                           np.empty(n), np.empty(n))
    scale = domain_radius(case.model, 1.0)
    for k, phi in enumerate(phis):
        A[k], V[k] = grid.velocity_faces(phi)
        phi_f[k] = grid.phi_at(phi, faces)
        r_half[k] = band_radius(grid.dense(phi)[1], 0.5, scale)
    residual = float(np.max(np.abs(eq.rate_data(phis[-1])))) if n else np.inf
    if status is Status.success and not (np.all(np.isfinite(V)) and np.all(np.isfinite(phi_f))):
        status, message = Status.nonfinite, Status.nonfinite.value
    if status is Status.success:
        message = (f"{n} snapshots to t = {t[-1]:.4g} tau0; max |d phi/dt| at the last one "
                   f"{residual:.3g} /tau0")
    result = Transient(
        t=t, r=faces, phi=phi_f, V=V, A=A, r_half=r_half, status=status, message=message,
        residual=residual,
        stats=Stats(evaluations=nfev * grid.cells, nodes=grid.cells, iterations=n,
                    residual=residual, wall_time_s=time.perf_counter() - start),
        source=case.source,
    )
    if throw and not result.success:
        raise ConvergenceError(result)
    return result

