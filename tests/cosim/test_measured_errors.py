"""The errors of a run whose positions are measured before their rows (a rig's SAMPLE):
the event engine's streaming form against cosim/report.py's (measures/accuracy.py)."""

from __future__ import annotations

import numpy as np

from measures.accuracy import errors_when_measured


def test_the_event_engines_streaming_errors_are_the_reports():
    """cosim/event_engine.py takes each row's error as it is recorded (the set point of the
    previous row kept); cosim/report.py from all rows at the end: the same errors."""
    from cosim.event_engine import _Watched

    rng = np.random.default_rng(7)
    t = np.arange(40) * 0.01
    sp = np.cumsum(rng.normal(0, 1e-3, t.size))
    pos = sp + rng.normal(0, 1e-4, t.size)
    at = t - rng.uniform(0.0, 0.006, t.size)
    watched = _Watched(0, 1, 2, window=50)
    streamed = []
    for n in range(t.size):
        out = [sp[n], pos[n], at[n]]
        if n > 0:
            streamed.append(watched.error(out, t[n]))
        watched.previous = (sp[n], t[n])
    assert np.array_equal(streamed, errors_when_measured(t, sp, pos, at))
