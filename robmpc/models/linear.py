r"""Linear time-invariant models :math:`x^+ = A x + B u + c + E w` (:class:`LinearModel`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from robmpc._validation import as_square, as_vector
from robmpc.exceptions import ModelError, ValidationError
from robmpc.models.common import (
    FloatArray,
    _check_dt,
    _column_matrix,
    _disturbance,
    _disturbance_matrix,
    _finish,
    _pair,
)


class LinearModel:
    r"""Discrete-time affine model :math:`x^+ = A x + B u + E w + c`.

    Parameters
    ----------
    A : array_like, shape (nx, nx)
        State matrix.
    B : array_like, shape (nx, nu)
        Input matrix (a 1-D array of length nx is taken as one column).
    E : array_like, shape (nx, nw), optional
        Disturbance matrix; defaults to the identity (``nw = nx``): ``w`` adds to the discrete
        state update, so a set ``W`` bounds the one-step state error. :meth:`from_continuous`
        has the same default (its ``Ec`` discretizes a continuous-time disturbance input
        instead).
    c : array_like, shape (nx,), optional
        Constant offset (affine term); defaults to zero.
    dt : float, optional
        Sampling time, for information and simulation; None if unknown.

    Attributes
    ----------
    A, B, E, c, dt, nx, nu, nw
    """

    is_linear = True

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        E: ArrayLike | None = None,
        c: ArrayLike | None = None,
        dt: float | None = None,
    ) -> None:
        self.A: FloatArray = as_square("A", A)
        nx = self.A.shape[0]
        self.B: FloatArray = _column_matrix("B", B, nx)
        self.E: FloatArray = _disturbance_matrix(E, nx)
        self.c: FloatArray = np.zeros(nx) if c is None else as_vector("c", c, nx)
        self.dt: float | None = _check_dt(dt, required=False)
        self.nx: int = nx
        self.nu: int = self.B.shape[1]
        self.nw: int = self.E.shape[1]
        for arr in (self.A, self.B, self.E, self.c):
            arr.setflags(write=False)

    def __repr__(self) -> str:
        return f"LinearModel(nx={self.nx}, nu={self.nu}, nw={self.nw}, dt={self.dt})"

    # -- evaluation ----------------------------------------------------------------------------

    def step(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> FloatArray:
        """Next state ``A x + B u + E w + c``; ``x (k, nx)``, ``u (k, nu)`` give ``(k, nx)``."""
        X, U, single = _pair(x, u, self.nx, self.nu)
        out = X @ self.A.T + U @ self.B.T + self.c
        W = _disturbance(w, X.shape[0], self.nw)
        if W is not None:
            out = out + W @ self.E.T
        return _finish(out, single)

    def jacobians(self, X: ArrayLike, U: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Stacked Jacobians ``(A (k, nx, nx), B (k, nx, nu))`` (constant for a linear model)."""
        Xa, _, _ = _pair(X, U, self.nx, self.nu, "X", "U")
        k = Xa.shape[0]
        return (
            np.broadcast_to(self.A, (k, self.nx, self.nx)).copy(),
            np.broadcast_to(self.B, (k, self.nx, self.nu)).copy(),
        )

    def affine_terms(self, X: ArrayLike, U: ArrayLike) -> FloatArray:
        """Offsets ``F(x_k, u_k) - A x_k - B u_k = c`` per stage, shape ``(k, nx)``."""
        Xa, _, _ = _pair(X, U, self.nx, self.nu, "X", "U")
        return np.broadcast_to(self.c, Xa.shape).copy()

    def linearize(self, x: ArrayLike | None = None, u: ArrayLike | None = None) -> LinearModel:
        """A linear model is its own linearization; returns ``self``."""
        return self

    # -- constructors --------------------------------------------------------------------------

    @classmethod
    def from_continuous(
        cls,
        Ac: ArrayLike,
        Bc: ArrayLike,
        dt: float,
        Ec: ArrayLike | None = None,
        cc: ArrayLike | None = None,
        *,
        E: ArrayLike | None = None,
    ) -> LinearModel:
        r"""Exact zero-order-hold discretization of :math:`\dot x = A_c x + B_c u + c_c`.

        ``u`` and the constant ``c_c`` are held constant over each sample. With the augmented
        matrix

        .. math::

            M = \begin{bmatrix} A_c & B_c & c_c \\ 0 & 0 & 0 \end{bmatrix},\qquad
            e^{M\,dt} = \begin{bmatrix} A & B & c \\ 0 & I & \end{bmatrix},

        so :math:`A = e^{A_c dt}` and :math:`[B, c] = \int_0^{dt} e^{A_c s}\,ds\,[B_c, c_c]`
        (computed with :func:`scipy.linalg.expm`, valid also for singular :math:`A_c`).

        **What the disturbance means.** By default, as in :class:`LinearModel`, ``w`` adds to
        the *discrete* state update, :math:`x^+ = A x + B u + c + w` (``E = I``), so a set ``W``
        bounds the one-step state error in the state's own units whichever constructor built
        the model; pass ``E`` (shape ``(nx, nw)``) for another discrete disturbance matrix.
        For a *continuous-time* disturbance input :math:`\dot x = \dots + E_c w` with ``w``
        held over the sample, pass ``Ec``: it is discretized with ``u``,
        :math:`E = \int_0^{dt} e^{A_c s}\,ds\,E_c` (``W`` then bounds ``w``, for example a
        force, and its effect on the state scales with ``dt``).

        Parameters
        ----------
        Ac : (nx, nx); Bc : (nx, nu); dt : float > 0
        Ec : (nx, nw), optional
            Continuous-time disturbance input, discretized by zero-order hold.
        cc : (nx,), optional, default zero
            Constant term of the vector field.
        E : (nx, nw), optional
            Discrete-time disturbance matrix, used as given; default the identity when ``Ec``
            is not given. Pass ``E`` or ``Ec``, not both.
        """
        A = as_square("Ac", Ac)
        nx = A.shape[0]
        B = _column_matrix("Bc", Bc, nx)
        h = _check_dt(dt, required=True)
        assert h is not None
        if Ec is not None and E is not None:
            raise ValidationError(
                "pass either E (discrete-time disturbance matrix, used as given) or Ec "
                "(continuous-time disturbance input, discretized by zero-order hold), not both"
            )
        Ecm = None if Ec is None else _column_matrix("Ec", Ec, nx)
        c = np.zeros(nx) if cc is None else as_vector("cc", cc, nx)
        nu = B.shape[1]
        nw = 0 if Ecm is None else Ecm.shape[1]
        n = nx + nu + nw + 1
        M = np.zeros((n, n))
        M[:nx, :nx] = A
        M[:nx, nx : nx + nu] = B
        if Ecm is not None:
            M[:nx, nx + nu : nx + nu + nw] = Ecm
        M[:nx, -1] = c
        Phi = scipy.linalg.expm(M * h)
        Ad = Phi[:nx, :nx]
        Bd = Phi[:nx, nx : nx + nu]
        Ed = Phi[:nx, nx + nu : nx + nu + nw] if Ecm is not None else E
        cd = Phi[:nx, -1]
        return cls(Ad, Bd, Ed, cd if cc is not None else None, dt=h)

    @classmethod
    def from_statespace(cls, sys: Any, dt: float | None = None) -> LinearModel:
        """Build from a python-control ``StateSpace`` (``C``, ``D`` are ignored).

        A discrete-time system is taken as is (with its ``dt``; ``dt=True``, i.e. unspecified, maps
        to ``None``). A continuous-time one is discretized by zero-order hold with ``dt``, which
        is then required. The disturbance matrix is the identity (``w`` adds to the discrete
        state update, as in :class:`LinearModel` and :meth:`from_continuous`).

        Raises
        ------
        ImportError
            If python-control is not installed.
        """
        try:
            import control  # optional dependency (python-control)
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "LinearModel.from_statespace needs python-control: pip install control"
            ) from exc
        if not isinstance(sys, control.StateSpace):
            raise ModelError(f"sys must be a control.StateSpace, got {type(sys).__name__}")
        A = np.asarray(sys.A, dtype=float)
        B = np.asarray(sys.B, dtype=float)
        if sys.isdtime(strict=True):
            if dt is not None and sys.dt is not True and not np.isclose(float(sys.dt), dt):
                raise ValidationError(
                    f"dt={dt} disagrees with the discrete system's sampling time {sys.dt}"
                )
            sdt = None if sys.dt is True else float(sys.dt)
            return cls(A, B, dt=sdt if sdt is not None else dt)
        if dt is None:
            raise ValidationError(
                "sys is continuous-time: pass dt to discretize it by zero-order hold"
            )
        return cls.from_continuous(A, B, dt)
