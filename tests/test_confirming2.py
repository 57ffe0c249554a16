"""Issue 29, the second confirming adversarial pass: the breaks it found, each with the case that broke it.

Every test here failed on the code before its fix (docs/reliability.md, "Adversarial pass of
issue 29, second confirming"). In-process only, except the ones marked integration.
"""

from __future__ import annotations

import pytest

from qcar_lib.studies import explorer


# ---------------------------------------------------------------- the explorer's compute() API

@pytest.mark.parametrize("height", [0.0, -0.1])
def test_confirm2_explorer_refuses_a_bump_that_is_not_a_bump(height):
    # before: a 0 m bump judged C1-C10 on a flat road (C1-C3 "not reproduced", C6 "reproduced"), and a
    # -0.1 m one made C6's limit (a share of the height) negative, so C6 was "not reproduced" whatever the observer
    with pytest.raises(ValueError, match=r"bump_height must be a finite positive number in m; got " + str(height)):
        explorer.compute({"bump_height": height})


@pytest.mark.parametrize("depth, expected", [(float("nan"), "pothole_depth must be finite"),
                                             (-0.05, "pothole_depth must be a finite positive number"),
                                             (1e7, r"pothole_depth must be at most 1e\+06 m")])
def test_confirm2_explorer_names_pothole_depth(depth, expected):
    # before: "depth must be finite (m)", and for 1e7 "height must be at most 1e+06 m ...; got -10000000.0"
    with pytest.raises(ValueError, match=expected):
        explorer.compute({"road": "bump_then_pothole", "pothole_depth": depth})


def test_confirm2_explorer_names_iso_class():
    # before: "road_class must be one of the ISO 8608 classes" (not a name of the explorer)
    with pytest.raises(ValueError, match=r"iso_class must be one of the ISO 8608 classes .*got 'Z'"):
        explorer.compute({"road": "iso8608", "iso_class": "Z"})


@pytest.mark.parametrize("setting, delay", [({"bump_length": 1.5, "road": "bump_then_pothole",
                                              "rp2_second_bump_delay": 2.0}, "POTHOLE_DELAY"),
                                             ({"bump_length": 1.5, "road": "bump_then_pothole"},
                                              "rp2_second_bump_delay"),
                                             ({"bump_length": 1e300}, "rp2_second_bump_delay")])
def test_confirm2_explorer_long_bump_names_bump_length(setting, delay):
    # before: "bumps must not overlap; got Bump(...) and Bump(...)" or "second_bump_delay must be >= the bump
    # duration", naming neither the explorer's bump_length nor what it collides with
    with pytest.raises(ValueError, match=rf"bump_length = .* s is longer than {delay}"):
        explorer.compute(setting)


def test_confirm2_explorer_refusals_leave_the_thesis_setting_buildable():
    # the counter-case: the literal reading and the app's slider ends still pass the new checks
    explorer._check_setting({})
    explorer._check_setting({"bump_height": 0.3, "pothole_depth": 0.005, "iso_class": "c",
                             "bump_length": 0.25, "rp2_second_bump_delay": 0.25})
