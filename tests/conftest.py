"""Shared fixtures: the built-in implant and its solved ISO cycles are built once per test session."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# every run draws its own seed unless one is given, so that no test is tuned to one draw; the pytest header
# prints it (rerun a failure with WARPWEAR_TEST_SEED=<seed>)
os.environ.setdefault("WARPWEAR_TEST_SEED", str(int.from_bytes(os.urandom(4), "little") % (1 << 30)))


def pytest_report_header(config):
    return f"WARPWEAR_TEST_SEED={os.environ['WARPWEAR_TEST_SEED']}"


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The seed again at the end, where a CI log's tail keeps it (the header scrolls out of a long log)."""
    failed = terminalreporter.stats.get("failed", []) + terminalreporter.stats.get("error", [])
    why = f"rerun the {len(failed)} failure(s) with it" if failed else "every test passed with it"
    terminalreporter.write_line(f"WARPWEAR_TEST_SEED={os.environ['WARPWEAR_TEST_SEED']} ({why})")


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
    """A generator seeded by this run's WARPWEAR_TEST_SEED (printed in the header)."""
    return np.random.default_rng(int(os.environ["WARPWEAR_TEST_SEED"]))


@pytest.fixture
def same_bits_on_threads(monkeypatch):
    """``check(one_pass)``: runs ``one_pass()`` (a tuple of arrays) with split CPU launches on 1, 2, 3 and
    again 2 threads (``warp_runtime.set_cpu_threads``), asserts that launches were split (the pool took
    parts) and that every pass gave the arrays of one thread to the bit."""
    from concurrent.futures import ThreadPoolExecutor

    import warpwear.warp_runtime as rt

    parts = []

    class Counting(ThreadPoolExecutor):
        def submit(self, fn, *args, **kw):
            parts.append(args)
            return super().submit(fn, *args, **kw)

    pools = {}
    monkeypatch.setattr(rt, "_pool", lambda n: pools.setdefault(n, Counting(n)))

    def check(one_pass) -> None:
        seen = {}
        try:
            for n in (1, 2, 3, 2):
                rt.set_cpu_threads(n)
                seen.setdefault(n, []).append(one_pass())
        finally:
            rt.set_cpu_threads(None)
            for p in pools.values():
                p.shutdown()
        assert len(parts) > 10  # split launches, not whole ones
        one = seen[1][0]
        for n, runs in seen.items():
            for run in runs:
                for a, b in zip(one, run, strict=True):
                    assert np.array_equal(a, b), n

    return check
