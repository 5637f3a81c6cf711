"""Shared fixtures: the built-in implant and its solved ISO cycles are built once per test session."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def implant():
    from warpwear.implant import Implant

    return Implant.builtin()


@pytest.fixture(scope="session")
def contact_params():
    from warpwear.contact.model import ContactParams

    return ContactParams()


@pytest.fixture(scope="session")
def model(implant, contact_params):
    from warpwear.contact.model import ElasticFoundation

    return ElasticFoundation(implant.femur, implant.inlay, contact_params)


@pytest.fixture(scope="session")
def iso1_result(model):
    """ISO 14243-1 force control on the built-in implant, 200 increments."""
    from warpwear.contact.cycle import solve_contact_cycle
    from warpwear.waveforms import iso14243_1

    return solve_contact_cycle(model, iso14243_1().resample(200))


@pytest.fixture(scope="session")
def iso3_result(model):
    """ISO 14243-3 displacement control on the built-in implant, 200 increments."""
    from warpwear.contact.cycle import solve_contact_cycle
    from warpwear.waveforms import iso14243_3

    return solve_contact_cycle(model, iso14243_3().resample(200))


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
