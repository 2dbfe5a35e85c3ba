"""docs/calibration_confusion.md's verdict (tools/confusion.py): the cases that pass because
the calibration found the effect, and those that pass only because the rule lets a listed
effect at its smallest size go unseen, are counted apart."""

from __future__ import annotations

import json
from pathlib import Path

from tests.support.independent_rig.cases import case_named
from tools.confusion import NONE, Outcome, markdown


def outcome(name: str, reported: str, passed: bool) -> Outcome:
    """A judged case of the catalogue, as :func:`tools.confusion.judge` would give it."""
    case = case_named(name)
    return Outcome(case.name, case.axis, case.effect or NONE, case.listed, case.size,
                   reported, False, None, None, 1e-3, 1e-4, 1e-5, False, 10.0, passed,
                   "" if passed else f"named {reported}")


def test_the_headline_counts_the_effects_not_seen_apart():
    outcomes = [
        outcome("inner-harness_spring-medium-s0", "harness_spring", True),
        outcome("outer-torque_bias-large-s1", "torque_bias", True),
        outcome("inner-current_offset-small-s0", NONE, True),   # not seen: allowed
        outcome("outer-current_offset-small-s2", NONE, True),
        outcome("inner-cogging-small-s1", NONE, True),
        outcome("outer-cogging-large-s2", NONE, False),          # not seen: wrong
        outcome("inner-none-s0", NONE, True),                    # nothing there: found right
        outcome("outer-backlash-s1", NONE, True),                # outside the list: right
    ]
    page = markdown(outcomes, "python -m tools.confusion")
    assert "**4 of 8 pass** with the effect found" in page
    assert "**3 more pass as not seen**" in page
    assert "(2 `current_offset`, 1 `cogging`)" in page
    assert "**1 fail**" in page
    assert "**7 of 8 pass**" not in page  # the old count, which hid the cases not seen


def test_the_page_is_what_the_generator_writes_from_its_outcomes():
    """docs/calibration_confusion.md is tools/confusion.py's Markdown of the outcomes it
    saved beside it (docs/calibration_confusion.json): a change of the page's rules or
    headline without regenerating it fails here."""
    docs = Path(__file__).resolve().parents[2] / "docs"
    outcomes = [Outcome(**o) for o in
                json.loads((docs / "calibration_confusion.json").read_text(encoding="utf-8"))]
    page = (docs / "calibration_confusion.md").read_text(encoding="utf-8")
    assert page == markdown(outcomes, "python -m tools.confusion")
