"""Angle conventions: conversion and plausibility checks."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enclosed_mass.physics.angles import CONVENTIONS, check_convention, from_internal, to_internal


@pytest.mark.parametrize(
    "deg, convention, rad",
    [
        (0.0, "tdc0", 0.0),
        (-360.0, "tdc0", -2 * np.pi),
        (539.8, "tdc0", np.deg2rad(539.8)),  # shifted windows are kept, not wrapped
        (360.0, "paper", 0.0),
        (0.0, "paper", -2 * np.pi),
        (720.0, "paper", 2 * np.pi),
        (180.0, "paper", -np.pi),  # intake BDC
    ],
)
def test_to_internal_known_values(deg, convention, rad):
    assert to_internal(deg, convention) == pytest.approx(rad, abs=1e-15)
    assert from_internal(rad, convention) == pytest.approx(deg, abs=1e-12)


def test_arrays_keep_shape():
    a = np.array([[0.0, 360.0], [540.0, 720.0]])
    out = to_internal(a, "paper")
    assert out.shape == a.shape
    np.testing.assert_allclose(out, np.deg2rad(a - 360.0))


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-1e4, 1e4, allow_nan=False),
    st.sampled_from(CONVENTIONS),
)
def test_round_trip(deg, convention):
    assert from_internal(to_internal(deg, convention), convention) == pytest.approx(deg, abs=1e-9)


def test_paper_and_tdc0_differ_by_360_deg():
    theta = np.linspace(-2 * np.pi, 2 * np.pi, 11)
    np.testing.assert_allclose(from_internal(theta, "paper") - from_internal(theta, "tdc0"), 360.0)


@pytest.mark.parametrize("func", [to_internal, from_internal, check_convention])
@pytest.mark.parametrize("bad", ["TDC0", "Paper", "", None, "crank"])
def test_unknown_convention_is_rejected(func, bad):
    with pytest.raises(ValueError, match="unknown angle convention"):
        func(np.array([0.0, 1.0]), bad)


@pytest.mark.parametrize(
    "angles, convention",
    [
        (np.arange(-360, 360, 0.5), "tdc0"),
        (np.arange(-180, 540, 0.2), "tdc0"),  # Yanmar window
        (np.arange(-360, 1080, 1.0), "tdc0"),  # consecutive cycles
        (np.arange(-30, 90, 0.1), "tdc0"),  # high-pressure part only
        (np.arange(0, 720, 0.5), "paper"),
        (np.arange(-0.5, 720, 0.5), "paper"),  # within the 1 deg slack
        (np.arange(0, 1440, 1.0), "paper"),
        (np.arange(100, 300, 1.0), "paper"),  # fits both, accepted
        (np.arange(100, 300, 1.0), "tdc0"),
    ],
)
def test_consistent_angles_pass(angles, convention):
    check_convention(angles, convention)


def test_tdc0_angles_read_as_paper_are_rejected():
    with pytest.raises(ValueError, match="suggest 'tdc0'"):
        check_convention(np.arange(-360, 360, 1.0), "paper")


@pytest.mark.parametrize(
    "angles", [np.arange(0, 720, 0.5), np.arange(300, 420, 0.1), np.arange(0, 1440, 1.0)]
)
def test_paper_angles_read_as_tdc0_are_rejected(angles):
    with pytest.raises(ValueError, match="convention='paper'"):
        check_convention(angles, "tdc0")


@pytest.mark.parametrize("angles", [np.array([]), np.array([0.0, np.nan]), np.array([np.inf, 1.0])])
def test_check_rejects_empty_or_non_finite(angles):
    with pytest.raises(ValueError):
        check_convention(angles, "tdc0")
