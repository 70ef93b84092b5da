"""Every effect of the library has its place in the model-gap acceptance set: hidden in a session and named by
exactly one acceptance case, or listed by a session that does not test it with the physical reason why.

The acceptance files and their lists: `test_acceptance.py` (the 75 s identification session: `HIDDEN`,
`NOT_TESTED_HERE`), `test_hold.py` (the 20 min loaded hold: `THERMAL`, `NOT_RUN_HERE`), `test_hidden_effect.py`
(the supply sag) and `test_statics.py` (the payload from a hold's static balance). This checks the lists only: it
runs no analysis.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from lerobot_tear.gap.candidates import PROFILES
from lerobot_tear.servo.effects import LIBRARY_ORDER

from gap import test_acceptance, test_hidden_effect, test_hold, test_statics


def hidden_effects(test: Callable) -> set[str]:
    """The effects a parametrized acceptance test hides: its cases' `effect` argument, wherever it stands."""
    (mark,) = (m for m in test.pytestmark if m.name == "parametrize")
    names, cases = mark.args[0], mark.args[1]
    index = list(names.split(",") if isinstance(names, str) else names).index("effect")
    return {case.values[index] for case in cases}


TESTED = {
    "test_acceptance.py HIDDEN": hidden_effects(
        test_acceptance.test_a_hidden_effect_is_named_alone_fitted_near_the_truth_and_shrinks_the_test_gap
    ),
    "test_hold.py THERMAL": hidden_effects(
        test_hold.test_a_thermal_effect_changed_in_the_model_is_named_alone_and_fitted_near_the_truth
    ),
    "test_hidden_effect.py": {test_hidden_effect.HIDDEN_EFFECT},
    "test_statics.py": {test_statics.HIDDEN_EFFECT},
}
"""Per acceptance list, the effects its cases hide and require named."""
NOT_TESTED = {
    "test_acceptance.py NOT_TESTED_HERE": test_acceptance.NOT_TESTED_HERE,
    "test_hold.py NOT_RUN_HERE": test_hold.NOT_RUN_HERE,
}
"""Per session, the effects it does not test, with the reason."""


def test_every_effect_of_the_library_has_a_profile():
    assert set(LIBRARY_ORDER) <= set(PROFILES), f"no profile: {sorted(set(LIBRARY_ORDER) - set(PROFILES))}"


@pytest.mark.parametrize("effect", LIBRARY_ORDER)
def test_every_effect_is_named_by_exactly_one_acceptance_case_or_a_session_says_why_not(effect):
    homes = [name for name, effects in TESTED.items() if effect in effects]
    assert len(homes) <= 1, f"{effect} is tested by {homes}: one case is its acceptance"
    reasons = [name for name, listed in NOT_TESTED.items() if effect in listed]
    assert homes or reasons, f"{effect} is in no acceptance list: hide it in a session, or say which session would"


def test_the_lists_name_only_effects_of_the_library():
    listed = set().union(*TESTED.values(), *(set(reasons) for reasons in NOT_TESTED.values()))
    assert listed <= set(LIBRARY_ORDER), f"not in the library: {sorted(listed - set(LIBRARY_ORDER))}"


@pytest.mark.parametrize(("tested", "not_tested"), [("test_acceptance.py HIDDEN", "test_acceptance.py NOT_TESTED_HERE"),
                                                    ("test_hold.py THERMAL", "test_hold.py NOT_RUN_HERE")])  # fmt: skip
def test_a_session_does_not_both_test_an_effect_and_say_it_does_not(tested, not_tested):
    assert not TESTED[tested] & set(NOT_TESTED[not_tested])
