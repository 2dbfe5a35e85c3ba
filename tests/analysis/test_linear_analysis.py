"""Linear analysis (analysis/linear.py) and ``gimbal analyze`` (cli/analyze.py).

(a) margins against closed-form loops, (b) step metrics against analytic first- and
second-order responses, (c) the thesis's Figs 4.1, 4.3, 4.8 and 4.10 (the reference values
live in analysis.linear.THESIS_FIGURES), (d) the command line.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import optimize, signal

import cli.main
from analysis.linear import (
    ANALYSIS_KEYS,
    STEP_KEYS,
    THESIS_FIGURES,
    analyze,
    closed_loop,
    loop_transfer_function,
    phase_crossovers,
    stability_margins,
    step_metrics,
)
from cli.analyze import to_json
from controllers import make_controller

LOOPS = [("inner", "none"), ("inner", "linear"), ("outer", "none"), ("outer", "linear")]


@pytest.fixture(scope="module")
def results() -> dict[tuple[str, str], dict[str, float | None]]:
    """analyze() of the four loops, computed once."""
    return {loop: analyze(*loop) for loop in LOOPS}


# --- (a) margins against closed forms ------------------------------------------------------

@pytest.mark.parametrize("K", [0.5, 1.5, 3.0, 12.0])
def test_margins_of_k_over_s_s1_s2(K):
    """L = K/(s(s+1)(s+2)): phase -180 deg at sqrt(2) rad/s where |L| = K/6, so GM = 6/K
    (negative in dB for the unstable K = 12); |L| = 1 where u = w^2 solves
    u (u + 1)(u + 4) = K^2, PM = 90 - atan(w) - atan(w/2) deg."""
    m = stability_margins(([K], [1.0, 3.0, 2.0, 0.0]))
    assert m.phase_crossover_rad_s == pytest.approx(math.sqrt(2.0), rel=1e-10)
    assert m.gain_margin_db == pytest.approx(20.0 * math.log10(6.0 / K), rel=1e-10, abs=1e-10)
    u = [r.real for r in np.roots([1.0, 5.0, 4.0, -K**2]) if abs(r.imag) < 1e-12 and r.real > 0]
    w_gc = math.sqrt(u[0])
    assert m.gain_crossover_rad_s == pytest.approx(w_gc, rel=1e-10)
    pm = 90.0 - math.degrees(math.atan(w_gc) + math.atan(w_gc / 2.0))
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize(("K", "tau"), [(1.0, 1.0), (10.0, 0.1), (250.0, 0.02)])
def test_margins_of_integrator_with_first_order_lag(K, tau):
    """L = K/(s(tau s + 1)): the phase only approaches -180 deg, so GM is infinite;
    |L| = 1 at w^2 = (sqrt(1 + 4 tau^2 K^2) - 1)/(2 tau^2), PM = 90 - atan(tau w) deg."""
    m = stability_margins(signal.TransferFunction([K], [tau, 1.0, 0.0]))
    assert m.gain_margin_db == math.inf
    assert m.phase_crossover_rad_s is None
    w_gc = math.sqrt((math.sqrt(1.0 + 4.0 * tau**2 * K**2) - 1.0) / (2.0 * tau**2))
    assert m.gain_crossover_rad_s == pytest.approx(w_gc, rel=1e-10)
    assert m.phase_margin_deg == pytest.approx(90.0 - math.degrees(math.atan(tau * w_gc)),
                                               rel=1e-10)


def test_double_integrator_with_lead_never_crosses_minus_180():
    """L = K (s + 1)/(s^2 (s/10 + 1)): the phase starts at -180 deg and rises above it (a
    wrongly unwrapped phase would report a crossing); |L| = 1 where u = w^2 solves
    u^3/100 + u^2 - K^2 u - K^2 = 0, PM = atan(w) - atan(w/10)."""
    K = 2.0
    m = stability_margins(([K, K], [0.1, 1.0, 0.0, 0.0]))
    assert m.gain_margin_db == math.inf
    assert m.phase_crossover_rad_s is None
    u = max(r.real for r in np.roots([0.01, 1.0, -K**2, -K**2]) if abs(r.imag) < 1e-12)
    w_gc = math.sqrt(u)
    assert m.gain_crossover_rad_s == pytest.approx(w_gc, rel=1e-10)
    pm = math.degrees(math.atan(w_gc) - math.atan(w_gc / 10.0))
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-9)


def test_no_crossing_at_all():
    """A stable lag below unity gain: neither margin exists."""
    m = stability_margins(([0.5], [1.0, 1.0]))
    assert (m.gain_margin_db, m.phase_crossover_rad_s) == (math.inf, None)
    assert (m.phase_margin_deg, m.gain_crossover_rad_s) == (math.inf, None)


def test_several_phase_crossovers_take_the_binding_one():
    """L = K (s+1)^2/(s^3 (s/20+1)^2) is conditionally stable: the phase starts at -270 deg,
    rises above -180 and falls back, crossing twice. The reported GM is the crossing of
    smallest |GM|, checked against a brute-force dense evaluation that needs no phase
    unwrapping: L(jw) is real and negative where Im L changes sign with Re L < 0."""
    K = 3.0
    num, den = K * np.polymul([1.0, 1.0], [1.0, 1.0]), np.polymul([1.0, 0, 0, 0],
                                                                 np.polymul([0.05, 1.0],
                                                                            [0.05, 1.0]))
    w = np.logspace(-3, 4, 2_000_001)
    h = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    idx = np.flatnonzero((np.diff(np.sign(h.imag)) != 0) & (h.real[:-1] < 0.0))
    assert idx.size == 2
    frac = h.imag[idx] / (h.imag[idx] - h.imag[idx + 1])  # linear interpolation of Im L
    w_pc = w[idx] + frac * (w[idx + 1] - w[idx])
    gm = -20.0 * np.log10(np.abs(h[idx]) + frac * (np.abs(h[idx + 1]) - np.abs(h[idx])))
    assert phase_crossovers(num, den, w[::1000]) == pytest.approx(list(w_pc), rel=1e-9)
    m = stability_margins((num, den))
    binding = int(np.argmin(np.abs(gm)))
    assert abs(gm[1 - binding]) > abs(gm[binding]) + 1.0  # the two crossings differ clearly
    assert m.gain_margin_db == pytest.approx(gm[binding], abs=1e-8)
    assert m.phase_crossover_rad_s == pytest.approx(w_pc[binding], rel=1e-9)


def test_margins_accept_tuple_or_transfer_function():
    tf = loop_transfer_function("outer", "linear")
    assert stability_margins(tf) == stability_margins((tf.num, tf.den))


def test_proportional_gain_shifts_the_gain_margin():
    """Inner L = P G: same phase crossover as G, GM lower by 20 log10(P) dB."""
    P = make_controller("inner", "linear", target="design").gain
    plant = stability_margins(loop_transfer_function("inner", "none"))
    loop = stability_margins(loop_transfer_function("inner", "linear"))
    assert loop.phase_crossover_rad_s == pytest.approx(plant.phase_crossover_rad_s, rel=1e-10)
    assert loop.gain_margin_db == pytest.approx(plant.gain_margin_db - 20 * math.log10(P),
                                                rel=1e-10)


def test_unknown_controller_is_rejected():
    with pytest.raises(ValueError, match="unknown controller"):
        loop_transfer_function("inner", "pid")


# --- (b) step metrics against analytic responses -------------------------------------------

def _second_order_step(zeta: float, wn: float):
    """Closed-form unit step of wn^2/(s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta**2)

    def y(t):
        return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
                                               + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    return y


def _first_time(y, level: float, t: np.ndarray) -> float:
    i = int(np.argmax(y(t) >= level))
    return optimize.brentq(lambda x: y(x) - level, t[i - 1], t[i], xtol=1e-15)


def _last_outside(y, band: float, t: np.ndarray) -> float:
    err = y(t) - 1.0
    i = int(np.flatnonzero(np.abs(err) > band)[-1])
    edge = math.copysign(band, err[i])
    return optimize.brentq(lambda x: y(x) - 1.0 - edge, t[i], t[i + 1], xtol=1e-15)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7, 0.9])
def test_step_metrics_of_second_order_system(zeta):
    """Overshoot exp(-zeta pi/sqrt(1 - zeta^2)) exactly; rise and 2 % settling times from a
    dense evaluation of the closed-form response refined by brentq."""
    wn = 3.0
    y = _second_order_step(zeta, wn)
    t = np.linspace(0.0, 40.0 / (zeta * wn), 1_000_001)
    m = step_metrics(signal.TransferFunction([wn**2], [1.0, 2 * zeta * wn, wn**2]))
    overshoot = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    assert m.overshoot_pct == pytest.approx(overshoot, abs=1e-4)
    assert m.rise_time_s == pytest.approx(_first_time(y, 0.9, t) - _first_time(y, 0.1, t),
                                          abs=1e-7)
    assert m.settling_time_s == pytest.approx(_last_outside(y, 0.02, t), abs=1e-7)


def test_step_metrics_of_first_order_system():
    """1/(tau s + 1): rise tau ln 9, settling tau ln 50, no overshoot; DC gain 2 scales it."""
    tau = 0.3
    m = step_metrics(signal.TransferFunction([2.0], [tau, 1.0]))
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), abs=1e-7)
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), abs=1e-7)
    assert m.overshoot_pct == 0.0


def test_step_metrics_reject_an_unstable_system():
    with pytest.raises(ValueError, match="not asymptotically stable"):
        step_metrics(signal.TransferFunction([1.0], [1.0, -1.0]))


# --- (c) the thesis's figures --------------------------------------------------------------

BODE_FIGURES = [(loop, key) for loop, figs in THESIS_FIGURES.items() for key, fig in figs.items()
                if fig.read_from == "bode"]


@pytest.mark.parametrize(("loop", "key"), BODE_FIGURES)
def test_plant_margins_match_figs_4_1_and_4_8(results, loop, key):
    """Figs 4.1/4.8 print Matlab's margins to three digits: ours must round to them."""
    fig = THESIS_FIGURES[loop][key]
    assert abs(results[loop][key] - fig.value) <= fig.rounding, fig.figure


def test_inner_rise_time_matches_fig_4_3(results):
    """Fig. 4.3 (P = 2.4 V/rad): the thesis gives 0.182 s; the loop has no free design
    choice (pure P on (4.1)), and we reproduce it to its printed rounding (0.18194 s), so
    the thesis's step figures are computed values, not eye readings: rounding tolerance."""
    fig = THESIS_FIGURES[("inner", "linear")]["rise_time_s"]
    assert abs(results[("inner", "linear")]["rise_time_s"] - fig.value) <= fig.rounding


def test_outer_rise_time_near_fig_4_10(results):
    """Fig. 4.10 gives 0.268 s; (4.5) as printed gives 0.2656 s, outside the rounding.

    Tolerance 1 %: the thesis's own zero placement is ambiguous. The text places a zero
    "equal" to the dominant pole (2 pi 0.6 = 3.77 rad/s) and names it -3.74 rad/s, while
    (4.5) prints 0.27 s (3.70 rad/s); over that range the rise time runs 0.2655-0.2681 s,
    i.e. within 1 % of 0.268 s. A tighter match is not defensible from the text.
    """
    fig = THESIS_FIGURES[("outer", "linear")]["rise_time_s"]
    assert results[("outer", "linear")]["rise_time_s"] == pytest.approx(fig.value, rel=0.01)


def test_outer_settling_time_is_first_entry_into_the_band(results):
    """What is defensible for Fig. 4.10's settling time: (4.5) gives 1.89 % overshoot, just
    inside the 2 % band, so the settling time is the first entry into the band on the way
    up (0.430 s). Any change that lifts the peak above 2 % (e.g. the exact pole-zero
    cancellation the text describes, or the 10 ms Tustin controller) moves it past the
    peak, to about 0.64-0.66 s: the 2 % settling time of this loop is ill-conditioned."""
    r = results[("outer", "linear")]
    assert 1.8 < r["overshoot_pct"] < 2.0
    loop = closed_loop(loop_transfer_function("outer", "linear"))
    t = np.linspace(0.0, 1.0, 100_001)
    _, y = signal.step(loop, T=t)
    first_in_band = t[np.argmax(y >= 0.98)]
    assert r["settling_time_s"] == pytest.approx(first_in_band, abs=2e-5)


def test_outer_settling_time_of_fig_4_10_needs_the_exact_cancellation():
    """Fig. 4.10's 0.656 s is not what (4.5) as printed gives (0.430 s, see above). The text
    says the zero is placed *equal* to the dominant plant pole, 2 pi 0.6 = 3.77 rad/s; with
    the zero exactly there the overshoot rises past 2 % and the loop settles at 0.638 s,
    within 3 % of the thesis, with the rise time 0.268 s of the same figure to 0.5 %."""
    from controllers.laws import lead_lag_continuous
    from models import load_builtin, make_plant

    pole = 2 * np.pi * load_builtin("outer").value("linear.lowpass_hz")
    num_c, den_c = lead_lag_continuous(8.0, 1.0 / pole, [0.05, 0.025])
    num_g, den_g = make_plant("outer", "linear").transfer_function()
    loop = signal.TransferFunction(np.polymul(num_c, num_g), np.polymul(den_c, den_g))
    metrics = step_metrics(closed_loop(loop))
    fig = THESIS_FIGURES[("outer", "linear")]
    assert metrics.overshoot_pct > 2.0
    assert metrics.settling_time_s == pytest.approx(fig["settling_time_s"].value, rel=0.03)
    assert metrics.rise_time_s == pytest.approx(fig["rise_time_s"].value, rel=0.005)


@pytest.mark.parametrize("loop", LOOPS)
def test_analyze_keys(results, loop):
    r = results[loop]
    assert tuple(r) == ANALYSIS_KEYS
    step = [r[k] for k in STEP_KEYS]
    if loop[1] == "none":
        assert step == [None, None, None]
    else:
        assert all(isinstance(v, float) and v > 0.0 for v in step)


# --- (d) the command line ------------------------------------------------------------------

def test_cli_json(capsys):
    assert cli.main.main(["analyze", "--axis", "inner", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert tuple(out) == ANALYSIS_KEYS
    assert all(isinstance(v, float) for v in out.values())


def test_cli_json_without_controller_has_null_step_keys(capsys):
    assert cli.main.main(["analyze", "--axis", "outer", "--controller", "none", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert tuple(out) == ANALYSIS_KEYS
    assert [out[k] for k in STEP_KEYS] == [None, None, None]
    assert out["gain_margin_db"] == pytest.approx(40.85, abs=0.01)


def test_cli_table_shows_thesis_figures(capsys):
    assert cli.main.main(["analyze", "--axis", "inner", "--controller", "none"]) == 0
    out = capsys.readouterr().out
    for fig in THESIS_FIGURES[("inner", "none")].values():
        assert f"{fig.text} ({fig.figure})" in out
    assert "dB" in out and "rad/s" in out and "deg" in out


def test_cli_unknown_axis_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main.main(["analyze", "--axis", "middle"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice" in err and "Traceback" not in err


def test_infinite_margin_is_null_in_json():
    result = dict.fromkeys(ANALYSIS_KEYS, 1.0) | {"gain_margin_db": math.inf,
                                                  "gain_margin_freq_rad_s": None}
    out = json.loads(to_json(result))
    assert out["gain_margin_db"] is None and out["gain_margin_freq_rad_s"] is None
