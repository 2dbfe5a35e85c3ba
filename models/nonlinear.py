"""Non-linear gimbal models: input filter, dead zone, DC motor (3.1)-(3.2), end stops (3.11)
and a load torque T_LG, (3.16)-(3.19) for the inner gimbal, (3.27)-(3.29) for the outer.

State ``x = [u_f, i_a, omega, theta]``: filter output (V), armature current (A), rate
(rad/s), position (rad). The linear part is (3.2) with the filter in front; the torques of
(3.10) are the scalar forcing of the rate equation.

Sign of T_LG (a reconstruction). (3.10) writes T_L = T_LS + T_LG and (3.1d) subtracts T_L.
With that sign the zero-voltage terms (3.18) and (3.27) would *accelerate* a coasting
gimbal instead of stopping it, and the inner (3.19) would double the motor torque at the
break-away voltage instead of cancelling it. Every sign in (3.17)-(3.19) and (3.27)-(3.29)
is consistent with T_LG acting *with* the motor torque, so we integrate

    J domega/dt = K i_a + T_LG - T_LS - B omega,

with T_LS the restoring end-stop torque (models.functions.limit_stop_torque). Then: with
no voltage the inner (3.18) brakes as omega^2 and the outer t2 > 0, t4 < 0 are Coulomb
braking torques; just above the dead zone the inner load nearly cancels the motor torque
(break-away) and above ~0.4 V it relieves it (Stribeck-like).

Sliding on a rate edge (Filippov). The load torques jump at their rate edges (the bands of
(3.18), the branches of (3.27)). Where the torques on both sides of an edge point into it
the gimbal can neither cross nor stay off it: the solution is Filippov's, the rate held on
the edge and the load torque the convex combination of its two one-sided values that keeps
``domega/dt = 0`` (the *equivalent* torque, ``-T_o`` with ``T_o`` every other torque at the
edge rate). The outer gimbal meets this at ``-0.005 rad/s`` creeping out of its upper end
stop: the reconstructed hold band of (3.27) (models/data/outer.toml, ``hold_torque``) brakes
with 0.001 N.m at the edge, the band below with ``t2`` = 0.018 N.m, and the stop's spring
pushes back with a torque between the two. The plant slides there (``slide.edge`` in the
state) until the equivalent torque reaches one of the two one-sided values, and leaves to
that side. A slide is the rate *pinned* at a value, as the stick-slip friction's stuck state
is (models/friction.py): one mechanism (:class:`NonlinearPlant`) holds both.
"""

from __future__ import annotations

import bisect
import math

from models.effects import Effects
from models.friction import STUCK, StickSlipFriction
from models.functions import Bands, limit_stop_torque
from models.params import ParameterSet
from models.plant import DEFAULT_MAX_STEP, Plant

#: the parameter-file key of the base model's Coulomb friction torque (N.m)
COULOMB_KEY = "friction.coulomb"
#: the rate edge a gimbal slides on when it slides on none (NonlinearPlant._edge)
NO_EDGE = -1


class MemorylessLoadTorque:
    """The memory interface of a load torque without memory (the outer gimbal's schedule
    (3.28) has one): nothing to update, reset or save."""

    has_memory = False

    def update(self, u_a: float, du_dt: float, omega: float) -> None:
        """No memory."""

    def reset(self) -> None:
        """No memory."""

    def get_state(self) -> tuple[float, ...]:
        return ()

    def set_state(self, state: tuple[float, ...]) -> None:
        pass


class InnerLoadTorque(MemorylessLoadTorque):
    """Inner gimbal load torque (3.16): ``T_LG = t0(u_a) omega^2 + t1(u_a) u_a`` (N.m,
    acting with the motor torque, see the module notes).

    ``t0`` is (3.17)/(3.18). ``t1`` is the cubic (3.19), fitted on the step-test voltages;
    beyond that range the product ``t1(u_a) u_a`` is held at its edge value (a friction-like
    load does not keep growing with voltage; the cubic itself would exceed the motor's
    torque above ~0.52 V).
    """

    def __init__(self, params: ParameterSet):
        self.t0_positive = params.value("nonlinear.t0.positive_voltage")
        self.t0_negative = params.value("nonlinear.t0.negative_voltage")
        self.t0_at_rest = Bands(params.value("nonlinear.t0.zero_voltage_rate_edges"),
                                params.value("nonlinear.t0.zero_voltage_values"),
                                lower_inclusive=True)
        self.t1_positive = params.polynomial("nonlinear.t1.positive")
        self.t1_negative = params.polynomial("nonlinear.t1.negative")

    def rate_edges(self, gate_open: bool) -> tuple[float, ...]:
        """Rates where the torque jumps: the bands of (3.18), used with no voltage.

        A gimbal slides on an edge ``e`` (NonlinearPlant) only where the torque falls
        across it upwards, ``w_above e^2 < w_below e^2``; with the thesis values it rises
        at every edge but 0 (where ``w omega^2`` does not jump), so these edges repel and
        the inner gimbal never slides; the rule applies to any other values."""
        return () if gate_open else self.t0_at_rest.edges

    def __call__(self, u_a: float, omega: float, band: int | None = None) -> float:
        """Load torque (N.m) at applied voltage ``u_a`` (V) and rate ``omega`` (rad/s).

        ``band`` freezes the (3.18) rate band (index into ``rate_edges(False)``); by
        default it is the band of ``omega``.
        """
        if u_a > 0.0:
            t1 = self.t1_positive
            u = t1.edge_argument(u_a)
            return self.t0_positive * omega * omega + t1(u) * u
        if u_a < 0.0:
            t1 = self.t1_negative
            u = t1.edge_argument(u_a)
            return self.t0_negative * omega * omega + t1(u) * u
        w = self.t0_at_rest(omega) if band is None else self.t0_at_rest.values[band]
        return w * omega * omega

class OuterLoadTorque:
    """Outer gimbal load torque (3.27) with the schedule (3.28)/(3.29) (N.m, acting with the
    motor torque, see the module notes).

    While the dead zone passes voltage, ``T_LG = t5`` for ``omega < 0`` and ``t6 omega``
    otherwise; with no voltage it is a braking law, ``t1 omega + t2`` below ``-0.005 rad/s``,
    ``t3 omega^2 + t7 omega + t4`` above ``0.005 rad/s`` and, between, a linear brake that
    reaches the printed hold torque (0.001 N.m) at the band edge (reconstruction: a constant
    torque there leaves the gimbal no rest point, it would creep at the band edge for ever).
    ``[t2, t4, t5, t6]`` come from the voltage band (3.29), except while the voltage moves
    against the rate (3.28), when ``t2`` or ``t4`` keeps the value of the previous step:
    this class holds that memory.

    ``du/dt`` is the derivative of the filter output (the text does not say which voltage;
    the gated ``u_a`` has ``du/dt = 0`` in every case where the memory could matter).
    """

    has_memory = True

    def __init__(self, params: ParameterSet):
        self.threshold = params.value("nonlinear.rate_threshold")
        self.hold = params.value("nonlinear.hold_torque")
        self.t1 = params.value("nonlinear.t1")
        self.t3 = params.value("nonlinear.t3")
        self.t7 = params.value("nonlinear.t7")
        self.rising_rate = params.value("nonlinear.schedule.rising_voltage_rate")
        self.rising_row = tuple(params.value("nonlinear.schedule.rising_row"))
        self.falling_rate = params.value("nonlinear.schedule.falling_voltage_rate")
        self.falling_row = tuple(params.value("nonlinear.schedule.falling_row"))
        self.bands = Bands(params.value("nonlinear.bands.upper_edges"),
                           [tuple(r) for r in params.value("nonlinear.bands.rows")],
                           lower_inclusive=False)
        self.voltage_levels = self.bands.edges
        self.hold_damping = self.hold / self.threshold
        self.reset()

    def reset(self) -> None:
        """Forget the schedule memory: the values of the lowest voltage band."""
        self.t2, self.t4, self.t5, self.t6 = self.bands(0.0)

    def update(self, u_a: float, du_dt: float, omega: float) -> None:
        """Choose ``[t2, t4, t5, t6]`` for the next internal step, (3.28)."""
        if du_dt > self.rising_rate and omega < -self.threshold:
            _, self.t4, self.t5, self.t6 = self.rising_row  # t2 keeps its previous value
        elif du_dt < self.falling_rate and omega > self.threshold:
            self.t2, _, self.t5, self.t6 = self.falling_row  # t4 keeps its previous value
        else:
            self.t2, self.t4, self.t5, self.t6 = self.bands(abs(u_a))

    def rate_edges(self, gate_open: bool) -> tuple[float, ...]:
        """Rates where the torque jumps: 0 with voltage, +-0.005 rad/s without.

        The torque falls across each upwards where it can (NonlinearPlant slides there):
        with no voltage from ``t2`` to the hold band's 0.001 N.m at -0.005 rad/s (creeping
        out of the upper end stop) and from -0.001 N.m to ``t4`` at +0.005 rad/s (out of the
        lower one); with voltage from ``t5`` to 0 at 0, a slide where ``t5 > 0`` (the band
        0.2-0.4 V of (3.29)) and every other torque is within ``(-t5, 0)``."""
        return (0.0,) if gate_open else (-self.threshold, self.threshold)

    def __call__(self, u_a: float, omega: float, band: int | None = None) -> float:
        """Load torque (N.m) at applied voltage ``u_a`` (V) and rate ``omega`` (rad/s).

        ``band`` freezes the branch of (3.27) (index into ``rate_edges``); by default it
        is the branch of ``omega``.
        """
        if u_a != 0.0:
            negative = omega < 0.0 if band is None else band == 0
            return self.t5 if negative else self.t6 * omega
        if band is None:
            band = 0 if omega <= -self.threshold else 2 if omega >= self.threshold else 1
        if band == 0:
            return self.t1 * omega + self.t2
        if band == 2:
            return (self.t3 * omega + self.t7) * omega + self.t4
        return -self.hold_damping * omega

    def get_state(self) -> tuple[float, ...]:
        return (self.t2, self.t4, self.t5, self.t6)

    def set_state(self, state: tuple[float, ...]) -> None:
        self.t2, self.t4, self.t5, self.t6 = (float(v) for v in state)


class NoLoadTorque(MemorylessLoadTorque):
    """No T_LG: the calibration base model's load (``load_torque = "coulomb"``), whose only
    friction besides B is the stick-slip Coulomb friction ``friction.coulomb``
    (models/friction.py); the thesis's T_LG sections are then not used."""

    def rate_edges(self, gate_open: bool) -> tuple[float, ...]:
        return ()

    def __call__(self, u_a: float, omega: float, band: int | None = None) -> float:
        return 0.0


LOAD_TORQUES = {"inner": InnerLoadTorque, "outer": OuterLoadTorque}
#: ``load_torque`` metadata of a parameter file -> its T_LG model ("thesis": by axis)
LOAD_TORQUE_MODELS = ("thesis", "coulomb")


def friction_of(params: ParameterSet) -> StickSlipFriction:
    """The stick-slip friction a parameter file describes: Coulomb friction
    ``friction.coulomb`` in the base model (``load_torque = "coulomb"``; the thesis's load
    torques carry their own friction laws and have none), plus the ``stribeck_friction``
    effect when it is switched on."""
    coulomb = params.value(COULOMB_KEY) if params.meta.get("load_torque") == "coulomb" else 0.0
    stribeck = Effects.of(params).values.get("stribeck_friction")
    if stribeck is None:
        return StickSlipFriction(coulomb)
    return StickSlipFriction(coulomb, stribeck["torque"], stribeck["velocity"])


def load_torque_of(params: ParameterSet):
    """The T_LG model a parameter file asks for (metadata ``load_torque``, default the
    thesis model of its axis)."""
    name = params.meta.get("load_torque", "thesis")
    if name == "coulomb":
        return NoLoadTorque()
    if name != "thesis":
        raise ValueError(f"{params.origin}: load_torque = {name!r}; expected one of "
                         f"{', '.join(LOAD_TORQUE_MODELS)}")
    return LOAD_TORQUES[params.meta["axis"]](params)



class NonlinearPlant(Plant):
    """Non-linear model of one gimbal, Figs 3.6 (inner) and 3.17 (outer).

    Parameters
    ----------
    params : ParameterSet
        Parameter file of the gimbal.
    max_step : float
        Largest internal step (s).
    load_torque : object, optional
        The T_LG model; by default the thesis model of the file's axis.

    Notes
    -----
    With stick-slip friction (models/friction.py: the base model's Coulomb friction, the
    Stribeck effect) the plant has a friction state: stuck (rate and position held
    exactly, the mechanical rows of the linear part switched off) or sliding up or down.
    The integrator splits its steps where the gimbal breaks away (the static torque
    reaches the break-away torque) and where a sliding gimbal's rate passes zero; there it
    sticks or slides on the other way (:meth:`cross`).

    **Pinned rate.** Stuck is one case of a rate *pinned* at a value ``omega_p`` by a law
    whose torque jumps there; the other is the Filippov slide on a rate edge of the load
    torque (the module notes). While pinned, the rate row of the linear part is
    ``domega/dt = omega_p - omega`` (a row that keeps the eigenvalues distinct and holds
    the rate; its forcing is ``omega_p``), :meth:`_constrain` restores the rate exactly
    after each step (and, stuck, the position; on an edge the position advances at
    ``omega_p``), and :meth:`pinned_torque` ``T_o`` (every torque but the pinning law's, at
    ``omega_p``) is watched against the interval ``[lo, hi]`` of torques the law can hold
    (:meth:`_pin_limits`): ``+-F_break`` stuck, ``(-L_below, -L_above)`` on an edge, the
    negated one-sided load torques just below and just above it. Where ``T_o`` reaches
    ``hi`` (``lo``) the pin lets go upwards (downwards), located as an event by linear
    interpolation of ``T_o`` (:meth:`switch_fraction`, refined by Illinois in
    ``ExponentialIntegrator._locate``), or at once at the start of a step when a torque
    jumped between steps (:meth:`_on_substep`).

    A slide begins at a located crossing of a rate edge (:meth:`cross`) when at the edge
    rate both one-sided torques point into the edge, ``lo < T_o < hi`` (strictly): the
    side the gimbal came from pushes it on (which is why it crossed) and the side it
    entered pushes it back. Without this the integrator would cross the edge back and forth
    (chattering, at a rate set by its step). A gimbal that leaves an edge downwards starts
    one ulp below it, so that the band it leaves into is the one its rate is in.
    """

    kind = "nonlinear"
    has_torque_balance = True

    def __init__(self, params: ParameterSet, max_step: float = DEFAULT_MAX_STEP,
                 load_torque=None):
        m = params.section("motor")
        self.R, self.L, self.K, self.J, self.B = m["R"], m["L"], m["K"], m["J"], m["B"]
        self.stop_stiffness = params.value("limit_stop.stiffness")
        self.stop_damping = params.value("limit_stop.damping")
        self.load = load_torque if load_torque is not None else load_torque_of(params)
        self.friction = friction_of(params)
        self.sticks = self.friction.active
        # whether the load torque has rate edges the gimbal can slide on
        self.slides = bool(self.load.rate_edges(False) or self.load.rate_edges(True))
        effects = Effects.of(params)  # Plant.__init__ keeps them too; reset() needs these
        self.torque_effects = effects.torque if effects.has_torque else None
        self.current_offset = effects.current_offset
        self._slip = STUCK   # friction state: STUCK, or the sliding direction +1 / -1
        self._stuck_at = 0.0  # position held while stuck (rad)
        self._edge = NO_EDGE  # the rate edge slid on (index into the rate edges), or NO_EDGE
        self._pin_rate = 0.0  # the pinned rate (rad/s): 0 stuck, the edge's on an edge
        self._pinned = False  # stuck, or sliding on a rate edge
        self._bare = True     # no friction state and no pin: the hooks of the common path
        self._event_is_friction = False
        memory = tuple(f"load.{n}" for n in ("t2", "t4", "t5", "t6")) if self.load.has_memory \
            else ()
        friction = ("friction.state",) if self.sticks else ()
        slide = ("slide.edge",) if self.slides else ()
        self.state_names = ("u_f", "i_a", "omega", "theta", "u_i", *memory, *friction, *slide)
        super().__init__(params, max_step)

    def stable_step(self) -> float:
        # keep |lambda h| <= 1 for the explicit Stribeck slope and 0.2 rad per step of the
        # oscillation a position-dependent torque adds
        slope = self.friction.slope()
        stiffness = self.effects.stiffness()
        step = math.inf if slope <= 0 else self.J / slope
        return step if stiffness <= 0 else min(step, 0.2 * math.sqrt(self.J / stiffness))

    def _linear_parts(self) -> dict:
        a, R, L, K, J, B = self.filter_pole, self.R, self.L, self.K, self.J, self.B
        parts = {}
        for gate_open in (False, True):
            parts[gate_open] = [
                [-a, 0.0, 0.0, 0.0],                           # (3.13)/(3.24)
                [1.0 / L if gate_open else 0.0, -R / L, -K / L, 0.0],  # (3.1c), u_a = u_f
                [0.0, K / J, -B / J, 0.0],                      # (3.1d) without T_L
                [0.0, 0.0, 1.0, 0.0],                           # (3.3)
            ]
        if not (self.sticks or self.slides):
            return parts
        # pinned (mode 2 + gate): the rate row is domega/dt = omega_p - omega, its forcing
        # omega_p (the row keeps the eigenvalues distinct, which keeps the fast modal
        # coefficients; _constrain restores the rate exactly after each step), the
        # armature still follows the voltage and the pinned rate
        for g in (False, True):
            parts[2 + g] = [row[:] for row in parts[g][:2]] + [[0.0, 0.0, -1.0, 0.0],
                                                                [0.0, 0.0, 1.0, 0.0]]
        return parts

    @property
    def mode(self):
        return self._gate_open + 2 if self._pinned else self._gate_open

    def _input_vector(self) -> list[float]:
        return [self.filter_pole, 0.0, 0.0, 0.0]

    def _forcing_index(self) -> int:
        return 2

    def _switch_edges(self, gate_open: bool) -> tuple[tuple[int, tuple[float, ...]], ...]:
        return ((2, self.load.rate_edges(gate_open)),)

    def _travel_fraction(self, x0: list[float], x1: list[float]) -> float:
        """First fraction where an end of the travel is met. The stop bands are theta <
        lower and theta > upper: the lower end is left downwards from theta = lower, the
        upper end upwards from theta = upper."""
        first = 1.0
        v0, v1 = x0[3], x1[3]
        if v0 != v1:
            low, high = (v0, v1) if v0 < v1 else (v1, v0)
            if low < self.lower <= high:
                first = min(first, (self.lower - v0) / (v1 - v0))
            if low <= self.upper < high:
                first = min(first, (self.upper - v0) / (v1 - v0))
        return first

    def _edge_fraction(self, x0: list[float], x1: list[float]) -> float:
        """First fraction where a rate band edge or an end of the travel is met."""
        return min(super().switch_fraction(x0, x1), self._travel_fraction(x0, x1))

    def region(self, x: list[float]) -> tuple[int, ...]:
        # Plant.region specialised (it runs twice per internal step): rate band, stop band
        # and, with stick-slip friction or a pinned rate, the friction or pin state x
        # would be in
        theta = x[3]
        bands = (bisect.bisect_right(self._edges[0][1], x[2]),
                 0 if theta < self.lower else 2 if theta > self.upper else 1)
        if self._bare:
            return bands
        if self._pinned:
            torque = self.pinned_torque(x)
            lo, hi = self._pin_limits()
            held = 0 if self._pin_holds(torque, lo, hi) else \
                2 if torque > 0.5 * (lo + hi) else -2
            if self._edge == NO_EDGE:  # stuck
                return (*bands, held)
            return (self._edge + 1, bands[1], held)  # on an edge: the band above it
        slip = self._slip
        return (*bands, slip if slip * x[2] >= 0.0 else -slip)

    def _held_torque(self, x: list[float], omega: float, with_load: bool) -> float:
        """Every torque on the gimbal but friction's and, ``with_load`` False, the load's,
        at the state ``x`` with the rate ``omega`` (N.m), in the stop band of ``x``."""
        u_a = x[0] if self._gate_open else 0.0
        theta = x[3]
        torque = self.K * x[1] - self.B * omega
        if with_load:
            torque += self.load(u_a, omega)
        if not self.lower <= theta <= self.upper:
            torque -= limit_stop_torque(theta, omega, self.lower, self.upper,
                                        self.stop_stiffness, self.stop_damping)
        if self.torque_effects is not None:
            torque += self.torque_effects(theta, omega) + self._time_torque
        return torque

    def static_torque(self, x: list[float]) -> float:
        """Every torque on the gimbal but friction, at rest at the state ``x`` (N.m): the
        motor's, the load's, the effects' and the end stop's at ``omega = 0``."""
        return self._held_torque(x, 0.0, True)

    def pinned_torque(self, x: list[float]) -> float:
        """``T_o``: every torque on the pinned gimbal but the pinning law's, at the pinned
        rate (N.m). Stuck: :meth:`static_torque`. On a rate edge: every torque but the
        load's (and with it sliding friction); its negative is the load's equivalent
        (Filippov) torque, the one that keeps ``domega/dt = 0``."""
        if self._edge == NO_EDGE:
            return self.static_torque(x)
        return self._torque_on_edge(x, self._pin_rate)

    def _torque_on_edge(self, x: list[float], rate: float) -> float:
        """``T_o`` of a gimbal on a rate edge at ``rate`` (rad/s): every torque but the
        load's, sliding friction included (N.m)."""
        torque = self._held_torque(x, rate, False)
        if self.sticks:
            torque -= self._slip * self.friction.sliding(rate)
        return torque

    def _pin_limits(self) -> tuple[float, float]:
        """The interval ``[lo, hi]`` of :meth:`pinned_torque` the pinning law holds:
        ``+-F_break`` stuck; on a rate edge the negated load torques just below and just
        above the edge (a slide needs ``lo < hi``: the load brakes harder above)."""
        if self._edge == NO_EDGE:
            return -self.friction.breakaway, self.friction.breakaway
        return self._edge_limits(self._edge, self._pin_rate)

    def _edge_limits(self, edge: int, rate: float) -> tuple[float, float]:
        u_a = self._segment_u_a if self._gate_open else 0.0
        return -self.load(u_a, rate, edge), -self.load(u_a, rate, edge + 1)

    def _pin_holds(self, torque: float, lo: float, hi: float) -> bool:
        """Whether the pinning law holds ``torque``: friction up to and including
        ``F_break`` (Karnopp), the load on an edge strictly inside its interval (on its
        ends the one-sided torque of that side no longer points into the edge)."""
        if self._edge == NO_EDGE:
            return self.friction.holds(torque)
        return lo < torque < hi

    def switch_fraction(self, x0: list[float], x1: list[float]) -> float:
        if self._bare:
            return self._edge_fraction(x0, x1)
        if self._pinned:
            # the pinned torque reaches an end of its interval (linear in between); on an
            # edge the position moves and may also meet an end of the travel
            self._event_is_friction = True
            t0, t1 = self.pinned_torque(x0), self.pinned_torque(x1)
            lo, hi = self._pin_limits()
            limit = hi if t1 > 0.5 * (lo + hi) else lo
            if self._edge == NO_EDGE:
                return (limit - t0) / (t1 - t0) if t1 != t0 else 1.0
            first = self._travel_fraction(x0, x1)
            if self._pin_holds(t1, lo, hi) or t1 == t0:
                return first
            return min(first, (limit - t0) / (t1 - t0))
        slip = self._slip
        first = self._edge_fraction(x0, x1)
        w0, w1 = x0[2], x1[2]
        stop = w0 / (w0 - w1) if slip * w1 < 0.0 else 1.0
        # a stop only where the rate passes zero (not when the bracket's end sits exactly
        # on a band or stop edge, first = stop = 1)
        self._event_is_friction = slip * w1 < 0.0 and stop <= first
        return min(first, stop)

    def cross(self, x: list[float], x1: list[float]) -> tuple[list[float], tuple[int, ...]]:
        if self._pinned:
            return self._cross_pinned(x)
        if not (self.sticks and self._event_is_friction):
            if self.slides:
                slid = self._slide_onto_edge(x)
                if slid is not None:
                    return slid
            if self.sticks:  # a band or an end stop: the friction state goes on
                region = (*self.region(x1)[:2], self._slip)
                self.enter_region(region)
                return x, region
            return super().cross(x, x1)
        x = list(x)
        self._stop_sliding(x)  # the rate passes zero at x
        region = self._region_from_rest(x)
        self.enter_region(region)
        return x, region

    def _cross_pinned(self, x: list[float]) -> tuple[list[float], tuple[int, ...]]:
        """An event of the pinned gimbal at ``x``: stuck, the break-away; on an edge, the
        pinned torque leaving its interval (the gimbal leaves the edge) or an end of the
        travel met (it slides on if the load still holds the torque there)."""
        x = list(x)
        x[2] = self._pin_rate
        if self._edge == NO_EDGE:  # break-away at x
            x[3] = self._stuck_at
            self._release(x, self.static_torque(x))
            region = self._region_from_rest(x)
        else:
            self._release_unless_held(x)
            region = self.region(x)
            if self.sticks and not self._pinned:  # the friction state goes on
                region = (*region[:2], self._slip)
        self.enter_region(region)
        return x, region

    def _slide_onto_edge(self, x: list[float]):
        """At a located crossing of a rate edge (``x`` just past it): whether the gimbal
        slides on the edge, both one-sided torques pointing into it. If so the gimbal is
        pinned there (``x``'s rate set to the edge's) and the state and region to go on
        from are returned; otherwise None."""
        edges = self._edges[0][1]
        old, new = self._region[0], bisect.bisect_right(edges, x[2])
        if abs(new - old) != 1:
            return None
        edge = min(old, new)
        rate = edges[edge]
        if self.sticks and rate == 0.0:
            # friction's own rest state owns the rate 0 (it stops the gimbal there and
            # takes the load's value from the band above, as static_torque does); the
            # two set-valued laws at one rate are not combined
            return None
        y = list(x)
        y[2] = rate
        lo, hi = self._edge_limits(edge, rate)
        if not lo < self._torque_on_edge(y, rate) < hi:
            return None
        self._edge, self._pin_rate = edge, rate
        self._pin_changed()
        region = self.region(y)
        self.enter_region(region)
        return y, region

    def _release_unless_held(self, x: list[float]) -> None:
        """The pinned gimbal at ``x`` let go (:meth:`_release`) if the pinning law no
        longer holds its pinned torque there."""
        torque = self.pinned_torque(x)
        lo, hi = self._pin_limits()
        if not self._pin_holds(torque, lo, hi):
            self._release(x, torque)

    def _region_from_rest(self, x: list[float]) -> tuple[int, ...]:
        """The region a gimbal at rest at ``x`` enters as it slides in its friction
        state's direction (after a stop or a break-away)."""
        return (self._band_at_rest(self._slip),
                0 if x[3] < self.lower else 2 if x[3] > self.upper else 1, self._slip)

    def _release(self, x: list[float], torque: float) -> None:
        """The pinning law lets go of the gimbal at ``x`` under the pinned torque
        ``torque``: it moves the way the torque pushes, up if above the middle of the
        interval. Stuck: friction's break-away, sliding that way. On an edge: the gimbal
        leaves it that way (downwards from one ulp below the edge, ``x`` changed in place,
        so that its rate is in the band below)."""
        lo, hi = self._pin_limits()
        up = torque > 0.5 * (lo + hi)
        if self._edge == NO_EDGE:
            self._slip = 1 if up else -1
        else:
            if not up:
                x[2] = math.nextafter(self._pin_rate, -math.inf)
            self._edge = NO_EDGE
        self._pin_changed()

    def _pin_changed(self) -> None:
        """After the friction state or the edge changed: the pin and the hooks the
        integrator calls. A free gimbal without friction gets the bare ones (the common
        path, no test for a pin); the others honour a pin and friction, so that one the
        integrator still holds after a pin let go stays right (ExponentialIntegrator.advance
        takes the hooks up again after every split)."""
        stuck = self.sticks and self._slip == STUCK
        if self._edge == NO_EDGE:
            self._pin_rate = 0.0
        self._pinned = stuck or self._edge != NO_EDGE
        self._bare = not (self.sticks or self._pinned)
        if self._bare:
            self.forcing = self._forcing_without_friction
            self.on_substep = self._update_load_memory if self.load.has_memory else None
            self.constrain = None
        else:
            self.forcing = self._forcing_held
            self.on_substep = self._on_substep
            self.constrain = self._constrain

    def _band_at_rest(self, slip: int) -> int:
        """The rate band a gimbal at rest enters when it slides in direction ``slip``
        (at an edge at 0, the band above for upwards, below for downwards)."""
        edges = self._edges[0][1]
        return bisect.bisect_left(edges, 0.0) if slip < 0 else bisect.bisect_right(edges, 0.0)

    def _on_substep(self, x: list[float]) -> None:
        if self.load.has_memory:
            self._update_load_memory(x)
        if not self._pinned:
            return
        if self._edge != NO_EDGE:
            edges = self._edges[0][1]
            if not (self._edge < len(edges) and edges[self._edge] == self._pin_rate):
                # the edge is gone (the dead-zone gate switched the law): free again
                self._edge = NO_EDGE
                self._pin_changed()
                return
        # a torque that jumped between steps (a new step of a time-dependent effect, a
        # load branch switched by the voltage) lets go of the pinned gimbal at once
        self._release_unless_held(x)

    def _stop_sliding(self, x: list[float]) -> None:
        """The sliding gimbal's rate passes zero at ``x`` (changed in place: rate 0): it
        sticks if friction holds the torque there, else slides on the other way."""
        x[2] = 0.0
        torque = self.static_torque(x)
        if self.friction.holds(torque):
            self._slip, self._stuck_at = STUCK, x[3]
        else:
            self._slip = 1 if torque > 0 else -1
        self._pin_changed()

    def _constrain(self, x: list[float]) -> list[float]:
        """The end of an internal step: a pinned gimbal has its pinned rate, a stuck one
        its position where it stuck (on an edge the position advances at the pinned
        rate); a sliding one whose rate has passed zero unsplit (within the event search's
        1e-9 of the step's end or start, where :meth:`switch_fraction`'s stop is not split
        off: a gimbal pressed into an end stop, its rate decaying to rounding size) stops
        there, as :meth:`cross` would have it. Without this its friction state would stay
        opposite to its rate for good (the region of such a state is entered as it is)."""
        if self._pinned:
            x[2] = self._pin_rate
            if self._edge == NO_EDGE:
                x[3] = self._stuck_at
        elif self.sticks and self._slip * x[2] < 0.0:
            self._stop_sliding(x)
        return x

    def _torque_without_friction(self, x: list[float]) -> float:
        """Every torque on the gimbal at the state ``x`` but friction's (N.m), in the
        entered region: the load's, the end stop's and the effects'."""
        u_a = x[0] if self._gate_open else 0.0
        omega, theta = x[2], x[3]
        rate_band, stop_band = self._region[0], self._region[1]
        stop = 0.0
        if stop_band != 1:  # beyond a limit switch
            stop = limit_stop_torque(theta, omega, self.lower, self.upper,
                                     self.stop_stiffness, self.stop_damping,
                                     engaged_below=stop_band == 0)
        torque = self.load(u_a, omega, rate_band) - stop
        if self.torque_effects is not None:
            torque += self.torque_effects(theta, omega) + self._time_torque
        return torque

    def _forcing_without_friction(self, x: list[float]) -> float:
        # forcing() of a free gimbal without stick-slip friction (the thesis models),
        # without its tests: it runs twice per internal step
        return self._torque_without_friction(x) / self.J

    def forcing(self, x: list[float]) -> float:
        if self._pinned:  # the pinned rate row: domega/dt = omega_p - omega
            return self._pin_rate
        torque = self._torque_without_friction(x)
        if self.sticks:
            torque -= self._slip * self.friction.sliding(x[2])
        return torque / self.J

    _forcing_held = forcing  # the hook of a gimbal with friction or a pin (_pin_changed)

    def _update_load_memory(self, x: list[float]) -> None:
        # The band is that of the segment (its voltage range is fixed, see Plant.step); the
        # memory conditions of (3.28) use the state at the start of the internal step.
        self.load.update(self._segment_u_a, self.filter_pole * (self._u - x[0]), x[2])

    def _voltage_levels(self) -> tuple[float, ...]:
        return (*super()._voltage_levels(), *getattr(self.load, "voltage_levels", ()))

    def _check_model_parameters(self) -> list[str]:
        problems = [f"motor.{name} = {value!r} must be positive"
                    for name, value in (("R", self.R), ("L", self.L), ("K", self.K),
                                        ("J", self.J)) if not value > 0]
        problems += [f"{name} = {value!r} must be >= 0"
                     for name, value in (("motor.B", self.B),
                                         ("limit_stop.stiffness", self.stop_stiffness),
                                         ("limit_stop.damping", self.stop_damping))
                     if not value >= 0]
        return problems + self.friction.problems()

    def _reset_state(self, position: float) -> None:
        self.x = [0.0, 0.0, 0.0, position]
        self._u = 0.0
        self.load.reset()
        self._slip, self._stuck_at = STUCK, position
        self._edge = NO_EDGE
        if self.sticks:
            self._gate_open = False
            self._slip = STUCK if self.friction.holds(self.static_torque(self.x)) else \
                (1 if self.static_torque(self.x) > 0 else -1)
        self._pin_changed()

    @property
    def position(self) -> float:
        return self.x[3]

    @property
    def rate(self) -> float:
        return self.x[2]

    @property
    def current(self) -> float:
        """Armature current (A) as the current sensor reports it (with the current_offset
        effect, offset)."""
        return self.x[1] + self.current_offset

    @property
    def stuck(self) -> bool:
        """Whether friction holds the gimbal at rest."""
        return self.sticks and self._slip == STUCK

    @property
    def sliding_edge(self) -> float | None:
        """The rate edge (rad/s) the gimbal slides on (Filippov), or None."""
        return self._pin_rate if self._edge != NO_EDGE else None

    def equivalent_torque(self) -> float:
        """The load's equivalent (Filippov) torque while the gimbal slides on a rate edge
        (N.m): the value between its two one-sided ones that keeps the rate on the edge."""
        if self._edge == NO_EDGE:
            raise ValueError("the gimbal does not slide on a rate edge")
        return -self.pinned_torque(self.x)

    def _extra_state(self) -> tuple[float, ...]:
        friction = (float(self._slip),) if self.sticks else ()
        slide = (float(self._edge),) if self.slides else ()
        return (*self.load.get_state(), *friction, *slide)

    def _set_extra_state(self, state: tuple[float, ...]) -> None:
        if self.slides:
            *state, edge = state
            self._edge = int(edge)
            # the edge's rate is the rate the state holds (the gate that chose the edges
            # is decided again by the next step; _on_substep lets go if the edge is gone)
            self._pin_rate = self.x[2]
        if self.sticks:
            *state, slip = state
            self._slip = int(slip)
            self._stuck_at = self.x[3]
        self.load.set_state(tuple(state))
        self._pin_changed()
