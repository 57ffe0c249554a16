"""The reference solution: ``solve_ivp`` (DOP853) on the loop built from the objects themselves.

The right-hand side calls the plant matrices, ``observer.rate`` and the
controller's ``force``/``internal_rate`` directly, not :class:`~qcar_lib.sim.loop.Loop`,
so that it checks the loop assembly as well as the integrator. It is the
variant of :func:`qcar_lib.sim.simulate.simulate` that the tests and the
work-precision benchmark hold the fast core to, and the one that models an
actuator force limit.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from . import budget as _budget
from ..model._validate import require_finite_positive
from .integrator import grid
from .loop import disturbance_terms
from ..model.quarter_car import QuarterCarParams, active_matrices
from ..model.options import OPTIONS

__all__ = ["simulate_reference"]


def simulate_reference(controller, road, plant: QuarterCarParams = QuarterCarParams(), observer=None,
                       disturbance_estimate: str = "observer", t_end: float = OPTIONS["t_end"][1],
                       dt: float = OPTIONS["dt"][1], rtol: float = 1e-10, atol: float = 1e-12,
                       B_plant=None, force_limit: float | None = None) -> dict:
    """Reference solution by ``solve_ivp`` (DOP853), built from the objects, not from :class:`Loop`.

    The right-hand side calls the plant matrices, ``observer.rate`` and
    ``controller.force``/``internal_rate`` directly, so it checks the loop
    assembly as well as the integrator. Integration restarts at each road
    edge. Returns ``t``, ``x``, ``x_hat``, ``s``, ``u``, ``sigma`` and ``criteria``.

    ``force_limit`` (N) saturates the actuator, ``|u| <= force_limit``: a second
    nonlinearity that the fast core does not model, so studies of actuator
    limits (appendix A2) run here. The estimator is given the applied force.

    Examples
    --------
    The fast core against this reference on the passive car (relative to the peak):

    >>> import numpy as np
    >>> from qcar_lib.sim.controllers import Passive
    >>> from qcar_lib.sim.loop import build_loop
    >>> from qcar_lib.model.road import rp1
    >>> from qcar_lib.sim.simulate import simulate
    >>> ref = simulate_reference(Passive(), rp1(), disturbance_estimate="none", t_end=3.0)
    >>> fast = simulate(build_loop(Passive(), disturbance_estimate="none"), rp1(), t_end=3.0)
    >>> a, b = fast.criteria["body_acceleration"], ref["criteria"]["body_acceleration"]
    >>> bool(np.max(np.abs(a - b)) < 1e-8 * np.max(np.abs(b)))
    True
    """
    _budget.preflight_reference(controller, road, t_end, dt, 5 + (5 if observer is not None else 0))
    if force_limit is not None:
        force_limit = require_finite_positive("force_limit", force_limit, "N")
    A, B, D = active_matrices(plant)
    if B_plant is not None:
        B = np.asarray(B_plant, float).reshape(5, 1)
    n_int = controller.n_internal
    n_obs = 5 if observer is not None else 0
    if n_obs:  # the sensors read the true plant (build_loop's notes); the reference keeps dDy = 0
        from .observer import sensor_matrices

        Cy_t, Dy_t = sensor_matrices(plant, observer.sensors, B)
        if not np.allclose(Dy_t, observer.Dy, rtol=1e-12, atol=0):
            raise ValueError("simulate_reference needs the plant's sensor feedthrough equal to the observer's "
                             f"(Dy {Dy_t[:, 0]} against {observer.Dy[:, 0]}); expected the same B in both")

    fx, Fnu, Fr = disturbance_terms(observer, disturbance_estimate)

    def signals(t, z):
        x = z[:5]
        xh = z[5:5 + n_obs] if n_obs else x
        s = z[5 + n_obs:]
        rt = float(road.rate(t))
        f_hat = float(fx @ xh) + Fr * rt
        if n_obs and Fnu.size:
            f_hat += float(Fnu @ (Cy_t @ x - observer.Cy @ xh))  # Dy u cancels in the innovation (same feedthrough)
        u = float(controller.force(t, xh, f_hat, s))
        if force_limit is not None:
            u = min(max(u, -force_limit), force_limit)
        return x, xh, s, rt, f_hat, u

    def rhs(t, z):
        x, xh, s, rt, f_hat, u = signals(t, z)
        dx = A @ x + B[:, 0] * u + D[:, 0] * rt
        parts = [dx]
        if n_obs:
            y = Cy_t @ x + Dy_t[:, 0] * u
            parts.append(observer.rate(t, xh, u, y))
        if n_int:
            parts.append(np.atleast_1d(controller.internal_rate(t, xh, f_hat, s)))
        return np.concatenate(parts)

    edges = [e for e in getattr(road, "edges", ()) if 0 < e < t_end]
    t = grid(t_end, dt, edges)
    knots = [0.0] + edges + [t[-1]]
    z = np.zeros(5 + n_obs + n_int)
    Z = np.empty((t.size, z.size))
    for a, b in zip(knots[:-1], knots[1:]):
        sol = solve_ivp(rhs, (a, b), z, method="DOP853", rtol=rtol, atol=atol, dense_output=True)
        if not sol.success:
            raise RuntimeError(f"reference solver failed on [{a}, {b}] s: {sol.message}")
        sel = (t >= a - 1e-12) & (t <= b + 1e-12)
        Z[sel] = sol.sol(t[sel]).T
        z = sol.y[:, -1]
    us, sig = [], []
    for k in range(t.size):
        x, xh, s, rt, f_hat, u = signals(t[k], Z[k])
        us.append(u)
        sig.append(float(controller.sigma(xh, s)) if hasattr(controller, "sigma") else 0.0)
    u = np.array(us)
    X = Z[:, :5]
    crit = {
        "body_acceleration": X @ A[0] + B[0, 0] * u,
        "suspension_travel": X[:, 2] - X[:, 3],
        "wheel_deflection": X[:, 3] - X[:, 4],
    }
    return {"t": t, "x": X, "x_hat": Z[:, 5:5 + n_obs] if n_obs else None, "s": Z[:, 5 + n_obs:],
            "u": u, "sigma": np.array(sig), "criteria": crit}
