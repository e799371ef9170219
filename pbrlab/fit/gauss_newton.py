"""The gradient and Gauss-Newton Hessian of the profiled negative log-likelihood, for IPOPT.

With sigma profiled out the NLL is (N/2)(ln(Q/N) + 1 + ln 2 pi) of Q = rho^T rho, rho = G (y/X - 1) at the
samples (:mod:`pbrlab.fit.estimate`). Its gradient is (N/Q) J^T rho and its Gauss-Newton Hessian (N/Q) J^T J,
J = d rho / d w, both from one evaluation of (rho, J) (exact: CasADi through the predictor); IPOPT takes them
as its ``grad_f`` and ``hess_lag`` (:class:`GaussNewton`), the Hessian of the whole trajectory being ten
times dearer per iteration for the same optimum.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np


def profiled_nll(Q, N: int, log: Callable = math.log, floor: float = 0.0, fmax: Callable = max):
    """The NLL with sigma profiled out, (N/2)(ln(Q/N) + 1 + ln 2 pi), of Q = sum of rho^2 (the module docstring);
    with a noise floor, sigma^2 held at floor/N where Q < floor: (N/2)(ln(Qf/N) + Q/Qf + ln 2 pi), Qf = max(Q,
    floor), the same where Q >= floor and with a continuous gradient across.

    Parameters
    ----------
    Q : float or casadi.MX
        Sum of the squared residuals G (y/X - 1) [kg^2 m^-6].
    N : int
        Samples (a count).
    log : callable
        The logarithm to use (math.log, or casadi.log for a symbolic Q).
    floor : float
        The least Q of the profiled sigma, >= 0 [kg^2 m^-6] (:class:`pbrlab.fit.estimate.Likelihood`), 0: none.
    fmax : callable
        The maximum to use (max, or casadi.fmax for a symbolic Q).
    """
    if floor == 0.0:
        return 0.5 * N * (log(Q / N) + 1.0 + math.log(2.0 * math.pi))
    Qf = fmax(Q, floor)
    return 0.5 * N * (log(Qf / N) + Q / Qf + math.log(2.0 * math.pi))


class Callback(ca.Callback):
    """A CasADi function of (x, p[, lam_f, lam_g]) evaluated by a Python method (the Gauss-Newton terms).

    Parameters
    ----------
    name : str
        The function's name (what IPOPT asks for: ``nlp_grad_f``, ``nlp_hess_l``).
    n_in : int
        Its inputs, a count.
    sizes : list of int
        The length of each dense column input (a count each).
    out : list of casadi.Sparsity
        The sparsity of each output.
    fn : callable
        Maps the inputs (flat ndarrays) to the outputs.
    """

    def __init__(self, name: str, n_in: int, sizes: list[int], out: list[ca.Sparsity],
                 fn: Callable[[list[np.ndarray]], list[np.ndarray]]) -> None:
        ca.Callback.__init__(self)
        self._sizes, self._out, self._fn = sizes, out, fn
        self._nin = n_in
        self.construct(name, {})

    def get_n_in(self) -> int:
        """Inputs, a count (CasADi's hook)."""
        return self._nin

    def get_n_out(self) -> int:
        """Outputs, a count (CasADi's hook)."""
        return len(self._out)

    def get_sparsity_in(self, k: int) -> ca.Sparsity:
        """Input k's sparsity, dense (CasADi's hook).

        Parameters
        ----------
        k : int
            The input, a count (its index).
        """
        return ca.Sparsity.dense(self._sizes[k], 1)

    def get_sparsity_out(self, k: int) -> ca.Sparsity:
        """Output k's sparsity (CasADi's hook).

        Parameters
        ----------
        k : int
            The output, a count (its index).
        """
        return self._out[k]

    def eval(self, args: Any) -> list:  # CasADi passes DMs or arrays
        """The outputs at numeric inputs (CasADi's hook).

        Parameters
        ----------
        args : list of casadi.DM
            The inputs.
        """
        return self._fn([np.array(a, dtype=float).ravel() for a in args])


class GaussNewton:
    """The NLL's gradient N/Q J^T rho and Gauss-Newton Hessian N/Q J^T J (Q = rho^T rho) from one evaluation of
    (rho, J) per point: IPOPT asks for both at each iterate, so the last point's are kept.

    Parameters
    ----------
    rho : casadi.Function
        w -> (rho (N,) [kg m^-3], J = d rho / d w (N, nw)).
    N : int
        Samples, a count.
    nw : int
        Variables w, a count.
    i : int or None
        The entry of w a profile holds (the NLP's parameter; a count, its index), None for the fit.
    floor : float
        The least Q of the profiled sigma, >= 0 [kg^2 m^-6] (:func:`profiled_nll`), 0 for none.
    """

    def __init__(self, rho: ca.Function, N: int, nw: int, i: int | None, floor: float = 0.0) -> None:
        self.rho, self.N, self.i, self.floor = rho, N, i, float(floor)
        self.keep = np.arange(nw) != (-1 if i is None else i)
        self.x: np.ndarray | None = None
        nx = nw - (i is not None)
        npar = int(i is not None)
        dense = ca.Sparsity.dense
        self.grad_f = Callback("nlp_grad_f", 2, [nx, npar], [dense(1, 1), dense(nx, 1)], self._grad)
        self.hess_lag = Callback("nlp_hess_l", 4, [nx, npar, 1, 0], [ca.Sparsity.upper(nx)], self._hess)

    def _at(self, x: np.ndarray, par: np.ndarray) -> None:
        z = np.concatenate([x, par]) if self.i is None else np.insert(x, self.i, par[0])
        if self.x is None or not np.array_equal(self.x, z):
            r, J = self.rho(z)
            r, J = np.array(r).ravel(), np.array(J)[:, self.keep]
            Q = float(r @ r)
            Qf = max(Q, self.floor)  # below the floor sigma is held: the gradient's factor N/Q is N/floor
            self.x, self.f = z, profiled_nll(Q, self.N, math.log, self.floor)
            self.g, self.H = (self.N / Qf) * (J.T @ r), (self.N / Qf) * (J.T @ J)

    def _grad(self, args: list[np.ndarray]) -> list[np.ndarray]:
        self._at(args[0], args[1])
        return [np.array([[self.f]]), self.g]

    def _hess(self, args: list[np.ndarray]) -> list[Any]:
        self._at(args[0], args[1])
        n = self.H.shape[0]  # the upper triangle, column by column (CasADi's order of its nonzeros)
        return [ca.DM(ca.Sparsity.upper(n), args[2][0] * self.H.T[np.tril_indices(n)])]


def decrement(r: np.ndarray, J: np.ndarray, N: int, floor: float = 0.0) -> float:
    """The NLL's Gauss-Newton decrement g^T H^+ g / 2 at a point: what a full Gauss-Newton step would still gain.

    With g = (N/Q) J^T r and H = (N/Q) J^T J (Q = r^T r) it is (N / 2Q) |P r|^2, P the projection onto the
    columns of J (least squares, so a direction the data carry no information on adds nothing).

    Parameters
    ----------
    r : ndarray, shape (N,)
        Residuals rho = G (y/X - 1) at the samples [kg m^-3].
    J : ndarray, shape (N, v)
        Their derivatives by the free variables [kg m^-3 per unit of the fit coordinates].
    N : int
        Samples (a count).
    floor : float
        The least Q of the profiled sigma, >= 0 [kg^2 m^-6] (:func:`profiled_nll`), 0 for none: Q is max(r^T r,
        floor) above.

    Returns
    -------
    float
        The decrement (dimensionless, NLL units), >= 0.
    """
    dx = np.linalg.lstsq(J, r, rcond=None)[0]
    Pr = J @ dx
    return float(0.5 * N * (Pr @ Pr) / max(float(r @ r), floor))


__all__ = ["Callback", "GaussNewton", "decrement", "profiled_nll"]
