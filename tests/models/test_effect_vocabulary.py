"""The effect vocabulary is written once (models/effects.py): the calibration's candidates,
its simulator's coefficients and the parameter files all follow it."""

from __future__ import annotations

import pytest

from calibration.variables import (
    BASE_COEFFICIENTS,
    CANDIDATES,
    COEFFICIENTS,
    TORQUE_SCALED,
    Candidate,
    FitVariable,
)
from models.effects import EFFECTS, TORQUE_EFFECTS


@pytest.mark.parametrize("name", sorted(CANDIDATES))
def test_each_candidate_writes_exactly_its_effects_parameters(name):
    candidate = CANDIDATES[name]
    values = {v.name: 0.5 * (v.lower + v.upper) for v in candidate.variables}
    assert set(candidate.to_effect(values, 0.0)) == set(EFFECTS[name])
    assert set(candidate.size_variables) <= {v.name for v in candidate.variables}


def test_every_listed_effect_but_the_test_only_one_is_a_candidate():
    assert set(EFFECTS) - set(CANDIDATES) == {"vibration"}


def test_the_simulators_coefficients_are_the_base_and_the_candidates_variables():
    names = [v.name for c in CANDIDATES.values() for v in c.variables]
    assert COEFFICIENTS == (*BASE_COEFFICIENTS, *names)
    assert len(set(COEFFICIENTS)) == len(COEFFICIENTS)


def test_the_torque_similarity_scales_the_torques_of_the_torque_effects():
    torque_candidates = {c.name for c in CANDIDATES.values()
                         if any(v.name in TORQUE_SCALED for v in c.variables)}
    assert torque_candidates == set(TORQUE_EFFECTS) & set(CANDIDATES)
    assert "delay" not in TORQUE_SCALED and "current_offset" not in TORQUE_SCALED


def test_a_candidate_that_is_not_an_effect_is_refused():
    with pytest.raises(ValueError, match="not an effect"):
        Candidate("backlash", (FitVariable("gap", "", "rad", 0.0, 0.1),), "", "gap", (),
                  lambda v, m: {})
