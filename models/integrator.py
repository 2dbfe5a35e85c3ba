"""Fixed-step exponential integrator for the gimbal plants.

Every plant here has the form

    dx/dt = A x + b u + e_k f(x),

a linear part ``A`` (input filter, armature circuit, inertia, viscous friction), a
piecewise-constant input ``u`` (the commanded voltage, held over a communication step) and
one scalar non-linear forcing ``f`` that enters state equation ``k`` (the load torque of
(3.10), or the gain function of (3.22)/(3.32)).

Why not a classical Runge-Kutta step: the armature time constant L/R is about 0.1 ms, so an
explicit method would need steps of a few tens of microseconds, hundreds per 10 ms
communication step, in pure Python. An exponential integrator solves the linear part
exactly, whatever its stiffness, and needs small steps only for the slow non-linear torque.
We use ETD2RK (Cox & Matthews, J. Comput. Phys. 176 (2002) 430, eq. (22)):

    a       = e^{hA} x_n + h phi1(hA) (b u + e_k f(x_n))
    x_{n+1} = a + h phi2(hA) e_k (f(a) - f(x_n)),

phi1(z) = (e^z - 1)/z, phi2(z) = (e^z - 1 - z)/z^2, second order in the non-linear part and
exact for f = 0. The matrix functions come from the eigen-decomposition of ``A`` (or
``scipy.linalg.expm`` where that is ill-conditioned) and are cached per (mode, step).

The stepping itself is hand-written over Python lists: for a 4-state system a list
comprehension is several times faster than a numpy call, and the plants run inside FMUs
whose speed is benchmarked against the fmpy/pythonfmu floor (bench/cosim.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import Protocol

import numpy as np
from scipy.linalg import expm

Forcing = Callable[[list[float]], float]


class Coefficients:
    """Discrete ETD2RK coefficients of one mode for one step ``tau``.

    Attributes
    ----------
    transition : list of list of float
        ``e^{tau A}`` row by row.
    input_gain : list of float
        ``tau phi1(tau A) b`` (multiplies the input).
    forcing_gain : list of float
        ``tau phi1(tau A) e_k`` (multiplies the forcing at the step start).
    correction_gain : list of float
        ``tau phi2(tau A) e_k`` (multiplies the forcing difference).
    """

    __slots__ = ("correction_gain", "forcing_gain", "input_gain", "stepper", "transition")

    def __init__(self, transition: np.ndarray, input_gain: np.ndarray,
                 forcing_gain: np.ndarray, correction_gain: np.ndarray):
        self.transition = transition.tolist()
        self.input_gain = input_gain.tolist()
        self.forcing_gain = forcing_gain.tolist()
        self.correction_gain = correction_gain.tolist()
        self.stepper = _STEPPERS.get(len(self.input_gain), _step_any)


def _phi12(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """phi1(z) = (e^z - 1)/z and phi2(z) = (e^z - 1 - z)/z^2, accurate near z = 0."""
    small = np.abs(z) < 1e-4
    zs = np.where(small, 1.0, z)
    phi1 = np.where(small, 1.0 + z / 2.0 + z * z / 6.0, np.expm1(zs) / zs)
    phi2 = np.where(small, 0.5 + z / 6.0 + z * z / 24.0, (np.expm1(zs) - zs) / (zs * zs))
    return phi1, phi2


class LinearPart:
    """The linear part ``A`` of one mode, with ``b`` and ``e_k``: builds coefficients for
    any step length.

    When ``A`` has real, well-separated eigenvalues (every thesis plant: filter,
    armature, mechanical and integrator poles) the matrix functions are assembled from its
    eigen-decomposition, a few microseconds for any ``tau`` (the plants need odd step
    lengths wherever the dead-zone gate switches or a rate band is crossed). Otherwise
    they come from ``scipy.linalg.expm`` of Al-Mohy & Higham's augmented matrix.
    """

    def __init__(self, A: np.ndarray, b: np.ndarray, k: int):
        self.A, self.b, self.k = A, b, k
        self._modal = self._decompose()
        if self._modal is not None:
            lam, V, W, Wb, Wk = self._modal
            self._lists = (lam.tolist(), V.tolist(), W.tolist(), Wb.tolist(), Wk.tolist())

    def _decompose(self):
        lam, V = np.linalg.eig(self.A)
        if np.max(np.abs(lam.imag)) > 0.0 or np.linalg.cond(V) > 1e8:
            return None
        lam, V = lam.real, V.real
        gaps = np.abs(lam[:, None] - lam[None, :]) + np.eye(len(lam))
        if np.min(gaps) < 1e-9 * max(1.0, float(np.max(np.abs(lam)))):
            return None
        W = np.linalg.inv(V)
        return lam, V, W, W @ self.b, W[:, self.k]

    def coefficients(self, tau: float) -> Coefficients:
        """ETD2RK coefficients for a step of ``tau`` seconds."""
        if self._modal is None:
            return self._coefficients_expm(tau)
        lam, V, W, Wb, Wk = self._modal
        z = lam * tau
        phi1, phi2 = _phi12(z)
        return Coefficients((V * np.exp(z)) @ W, V @ (tau * phi1 * Wb), V @ (tau * phi1 * Wk),
                            V @ (tau * phi2 * Wk))

    def step_once(self, x: list[float], u: float, tau: float, forcing: Forcing) -> list[float]:
        """One ETD2RK step of an odd length ``tau``, computed in modal coordinates.

        A step length that does not repeat (the piece of a step before or after a switch)
        would cost a fresh ``coefficients`` (~17 us of numpy); in the eigenbasis the step
        needs three n x n products and 3n scalar exponentials of pure Python (~6 us).
        """
        if self._modal is None:
            c = self._coefficients_expm(tau)
            return c.stepper(c, x, u, forcing)
        lam, V, W, Wb, Wk = self._lists
        e1, p1, p2 = [], [], []
        for lm in lam:
            z = lm * tau
            em1 = math.expm1(z)
            e1.append(em1 + 1.0)
            if abs(z) < 1e-4:
                p1.append(tau * (1.0 + z / 2.0 + z * z / 6.0))
                p2.append(tau * (0.5 + z / 6.0 + z * z / 24.0))
            else:
                p1.append(tau * em1 / z)
                p2.append(tau * (em1 - z) / (z * z))
        f0 = forcing(x)
        zx = _matvec(W, x)
        za = [e * zm + p * (u * bm + f0 * km)
              for e, zm, p, bm, km in zip(e1, zx, p1, Wb, Wk, strict=True)]
        xa = _matvec(V, za)
        df = forcing(xa) - f0
        if not df:
            return xa
        zb = [zm + df * p * km for zm, p, km in zip(za, p2, Wk, strict=True)]
        return _matvec(V, zb)

    def _coefficients_expm(self, tau: float) -> Coefficients:
        n = self.A.shape[0]
        # [[A, C, 0], [0, 0, I], [0, 0, 0]] with C = [b, e_k]: expm(tau*M) holds e^{tau A},
        # tau phi1(tau A) C and tau^2 phi2(tau A) C.
        M = np.zeros((n + 4, n + 4))
        M[:n, :n] = self.A
        M[:n, n] = self.b
        M[self.k, n + 1] = 1.0
        M[n:n + 2, n + 2:] = np.eye(2)
        E = expm(tau * M)
        return Coefficients(E[:n, :n], E[:n, n], E[:n, n + 1], E[:n, n + 3] / tau)


def _matvec(M: list[list[float]], x: list[float]) -> list[float]:
    """M x for small lists; unrolled for 3 and 4 states (several times faster than a
    generator inside sum, and than numpy for such sizes)."""
    n = len(x)
    if n == 4:
        x0, x1, x2, x3 = x
        return [a * x0 + b * x1 + c * x2 + d * x3 for a, b, c, d in M]
    if n == 3:
        x0, x1, x2 = x
        return [a * x0 + b * x1 + c * x2 for a, b, c in M]
    return [sum(m * xj for m, xj in zip(row, x, strict=True)) for row in M]


def _step_any(c: Coefficients, x: list[float], u: float, forcing: Forcing) -> list[float]:
    """ETD2RK step for any state size."""
    f0 = forcing(x)
    a = [p + u * bi + f0 * ki
         for p, bi, ki in zip(_matvec(c.transition, x), c.input_gain, c.forcing_gain,
                              strict=True)]
    df = forcing(a) - f0
    return [ai + df * ci for ai, ci in zip(a, c.correction_gain, strict=True)] if df else a


# Unrolled steps for the state sizes the plants have (3 and 4): about three times faster
# than the generic comprehension above, which dominates the cost of a plant FMU's step.
def _step3(c: Coefficients, x: list[float], u: float, forcing: Forcing) -> list[float]:
    (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = c.transition
    b0, b1, b2 = c.input_gain
    k0, k1, k2 = c.forcing_gain
    x0, x1, x2 = x
    f0 = forcing(x)
    a = [p00 * x0 + p01 * x1 + p02 * x2 + u * b0 + f0 * k0,
         p10 * x0 + p11 * x1 + p12 * x2 + u * b1 + f0 * k1,
         p20 * x0 + p21 * x1 + p22 * x2 + u * b2 + f0 * k2]
    df = forcing(a) - f0
    if not df:
        return a
    c0, c1, c2 = c.correction_gain
    return [a[0] + df * c0, a[1] + df * c1, a[2] + df * c2]


def _step4(c: Coefficients, x: list[float], u: float, forcing: Forcing) -> list[float]:
    (p00, p01, p02, p03), (p10, p11, p12, p13), (p20, p21, p22, p23), \
        (p30, p31, p32, p33) = c.transition
    b0, b1, b2, b3 = c.input_gain
    k0, k1, k2, k3 = c.forcing_gain
    x0, x1, x2, x3 = x
    f0 = forcing(x)
    a = [p00 * x0 + p01 * x1 + p02 * x2 + p03 * x3 + u * b0 + f0 * k0,
         p10 * x0 + p11 * x1 + p12 * x2 + p13 * x3 + u * b1 + f0 * k1,
         p20 * x0 + p21 * x1 + p22 * x2 + p23 * x3 + u * b2 + f0 * k2,
         p30 * x0 + p31 * x1 + p32 * x2 + p33 * x3 + u * b3 + f0 * k3]
    df = forcing(a) - f0
    if not df:
        return a
    c0, c1, c2, c3 = c.correction_gain
    return [a[0] + df * c0, a[1] + df * c1, a[2] + df * c2, a[3] + df * c3]


_STEPPERS = {3: _step3, 4: _step4}


class _Parts(dict):
    """The :class:`LinearPart` of each mode, decomposed on first use."""

    def __init__(self, matrices: Mapping[Hashable, np.ndarray], b: np.ndarray, k: int):
        super().__init__()
        self._matrices, self._b, self._k = dict(matrices), b, k

    def __missing__(self, mode: Hashable) -> LinearPart:
        part = self[mode] = LinearPart(np.asarray(self._matrices[mode], dtype=float),
                                       self._b, self._k)
        return part


class ExponentialIntegrator:
    """ETD2RK for ``dx/dt = A_mode x + b u + e_k f(x)`` with a fixed maximum step.

    Parameters
    ----------
    matrices : mapping of mode to (n, n) array
        The linear part for each discrete mode (e.g. dead zone passing or blocking). Each
        is decomposed when its mode is first stepped (a plant's pinned modes may never be).
    input_vector : sequence of float
        ``b``, how the input enters (same in every mode).
    forcing_index : int
        ``k``, the state equation the scalar forcing enters.
    max_step : float
        Largest internal step (s). An interval is cut into equal steps no longer than this.
    """

    def __init__(self, matrices: Mapping[Hashable, np.ndarray], input_vector: Sequence[float],
                 forcing_index: int, max_step: float):
        if not max_step > 0:
            raise ValueError(f"max_step must be positive, got {max_step!r}")
        b = np.asarray(input_vector, dtype=float)
        self._parts = _Parts(matrices, b, int(forcing_index))
        self.max_step = float(max_step)
        self._cache: dict[tuple[Hashable, float], Coefficients] = {}

    def coefficients(self, mode: Hashable, tau: float) -> Coefficients:
        """Return (and cache, for repeated step lengths) the coefficients of ``mode``."""
        key = (mode, tau)
        coeffs = self._cache.get(key)
        if coeffs is None:
            coeffs = self._parts[mode].coefficients(tau)
            if len(self._cache) < 64:  # standard steps repeat; odd fractions do not
                self._cache[key] = coeffs
        return coeffs

    def substeps(self, duration: float) -> tuple[int, float]:
        """Number and length of the equal internal steps covering ``duration``."""
        n = max(1, math.ceil(duration / self.max_step - 1e-9))
        return n, duration / n

    def advance(self, system: SteppedSystem, x: list[float], u: float, duration: float,
                tau: float | None = None) -> list[float]:
        """Advance ``x`` by ``duration`` with input ``u`` held.

        The interval is covered by steps of ``tau`` (default: equal steps no longer than
        ``max_step``) and, if ``duration`` is not a multiple of ``tau``, one shorter last
        step. Each step uses the linear part of the system's current ``mode`` and
        evaluates the forcing in a frozen *region* (the branch of a piecewise law, e.g. a
        rate band of (3.18), an engaged end stop, a friction state). When the state
        leaves the region during a step, the step is redone in parts split where the
        first switching variable crosses its edge (:meth:`_locate`); at the split the system decides
        the region (and mode) of the rest (:meth:`SteppedSystem.cross`), and may change the
        state there (friction stopping the gimbal, a gimbal pinned on a rate edge). The
        integrator never steps across a jump of the forcing, which keeps it second order.
        A crossing may also change the system's hooks (``forcing``, ``on_substep``,
        ``constrain``: a plant swaps in the ones that honour a pinned rate): they are
        taken up again after every split, so that the common path calls the bare ones.

        Parameters
        ----------
        system : SteppedSystem
            Supplies the mode, the forcing, its regions and optional hooks.
        x : list of float
            State at the start (not modified, but for the system's ``on_substep``, which
            may change it in place: a pin let go at the start of a step).
        u : float
            Input, constant over the interval.
        duration : float
            Interval length (s), > 0.
        tau : float, optional
            Standard step length (s); the caller passes the step of the whole
            communication interval so that partial intervals reuse its coefficients.

        Returns
        -------
        list of float
            The state at the end of the interval.
        """
        if tau is None:
            n, tau = self.substeps(duration)
            rest = 0.0
        else:
            n = int(duration / tau + 1e-9)
            rest = duration - n * tau
            if rest <= 1e-9 * tau:
                rest = 0.0
        forcing, region_of = system.forcing, system.region
        on_substep, constrain = system.on_substep, system.constrain
        last_mode = c = part = None  # the mode of the previous step, its coefficients
        for step in range(n + (rest > 0.0)):
            length = tau if step < n else rest
            if on_substep is not None:
                on_substep(x)
            mode = system.mode
            if mode != last_mode or part is None:  # a mode mostly holds for many steps
                last_mode, part, c = mode, self._parts[mode], self.coefficients(mode, tau)
            r0 = region_of(x)
            system.enter_region(r0)
            if step < n:
                x1 = c.stepper(c, x, u, forcing)
            else:
                x1 = part.step_once(x, u, length, forcing)
            if region_of(x1) != r0:  # the rare case, kept out of the common path
                x1 = self._split_at_events(system, part, x, x1, u, length, r0)
                last_mode = None  # a crossing may have changed the mode, and the hooks
                forcing, on_substep = system.forcing, system.on_substep
                constrain = system.constrain
            x = constrain(x1) if constrain is not None else x1
        return x

    def _split_at_events(self, system: SteppedSystem, part: LinearPart, x: list[float],
                         x1: list[float], u: float, length: float, r0: Hashable
                         ) -> list[float]:
        """The step ``x -> x1`` (length ``length``) that left the region ``r0``, redone in
        parts split at each switching instant (up to :data:`MAX_EVENTS`): the state at
        its end."""
        forcing, region_of = system.forcing, system.region
        for _ in range(MAX_EVENTS):
            if region_of(x1) == r0:
                break
            s, xm = self._locate(system, part, x, x1, u, length, r0)
            if s is None:
                break
            xm, r0 = system.cross(xm, x1)
            part, forcing = self._parts[system.mode], system.forcing
            x, length = xm, (1.0 - s) * length
            x1 = part.step_once(x, u, length, forcing)
        return x1

    @staticmethod
    def _locate(system: SteppedSystem, part: LinearPart, x: list[float], x1: list[float],
                u: float, length: float, r0: Hashable
                ) -> tuple[float | None, list[float]]:
        """Fraction of the step ``x -> x1`` (length ``length``) where the region ``r0``
        is first left, and the state just past it; ``(None, x1)`` when it is left within
        1e-9 of the end (no split).

        Regula falsi with the Illinois modification on the bracket [inside, outside]: the
        system's :meth:`~SteppedSystem.switch_fraction` interpolates the switching
        variable linearly between the bracket's states, and an end kept twice has its
        weight halved, so the bracket closes superlinearly even on a curved crossing (a
        current rising with the armature's 0.1 ms time constant, say). It ends when the
        bracket is shorter than :data:`EVENT_TOLERANCE`.
        """
        forcing, region_of = system.forcing, system.region
        lo, hi = 0.0, 1.0
        x_lo, x_hi = x, x1
        weight_lo = weight_hi = 1.0
        kept = 0  # +1: the inside end was kept last time, -1: the outside end
        for _ in range(MAX_REFINEMENTS):
            if (hi - lo) * length <= EVENT_TOLERANCE:
                break
            f = system.switch_fraction(x_lo, x_hi)
            if f == 0.0 and lo == 0.0:
                # the step starts exactly on an edge and leaves at once: the crossing is
                # at the start, no split (a search there would only chase rounding)
                break
            if 0.0 < f < 1.0 and (weight_lo != 1.0 or weight_hi != 1.0):
                ratio = 1.0 - 1.0 / f  # the switching variable's value at hi over lo
                f = weight_lo / (weight_lo - weight_hi * ratio)
            if not 0.0 < f < 1.0:
                f = 0.5
            s = lo + (hi - lo) * f
            system.enter_region(r0)
            xs = part.step_once(x, u, s * length, forcing)
            if region_of(xs) == r0:
                lo, x_lo = s, xs
                weight_lo = 1.0
                if kept == -1:
                    weight_hi *= 0.5
                kept = -1
            else:
                hi, x_hi = s, xs
                weight_hi = 1.0
                if kept == 1:
                    weight_lo *= 0.5
                kept = 1
        system.enter_region(r0)
        if hi >= 1.0 - 1e-9 or hi <= 1e-9:
            return None, x1
        return hi, x_hi


#: a switching instant is located to within this (s): far below the integrator's error,
#: and tight enough that where the search ends does not show at 1e-9 (a forcing jump of
#: the end stop's damper or a (3.18) band times the bracket), so that the C plants
#: (fmus/c/plants/) equal these to 1e-9
EVENT_TOLERANCE = 1e-13
#: most partial steps spent locating one switching instant
MAX_REFINEMENTS = 40
#: region changes handled within one internal step (a friction stop and a break-away in
#: the same step, say); any further change waits for the next step
MAX_EVENTS = 4


class SteppedSystem(Protocol):
    """What :meth:`ExponentialIntegrator.advance` needs from a model."""

    #: the key of the linear part that applies now (e.g. the dead-zone gate's state)
    mode: Hashable

    #: ``h(x)`` called at the start of each internal step (it may change ``x`` in place),
    #: or None
    on_substep: Callable[[list[float]], None] | None
    #: ``g(x) -> x`` applied after each internal step (hard end stops), or None
    constrain: Callable[[list[float]], list[float]] | None

    def forcing(self, x: list[float]) -> float:
        """The scalar forcing at ``x``, in the region last entered."""

    def region(self, x: list[float]) -> Hashable:
        """The branch of the piecewise forcing that holds at ``x``."""

    def enter_region(self, region: Hashable) -> None:
        """Freeze the forcing to ``region`` until the next call."""

    def switch_fraction(self, x0: list[float], x1: list[float]) -> float:
        """Fraction of the step from ``x0`` to ``x1`` at which the region first changes."""

    def cross(self, x: list[float], x1: list[float]) -> tuple[list[float], Hashable]:
        """At a region change located at ``x`` (the unsplit step would have ended at
        ``x1``): the state to go on from and the region entered for the rest of the
        step (the system enters it, and may change its ``mode``)."""
