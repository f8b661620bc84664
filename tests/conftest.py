"""The helper modules the tests import (flights.py, mavlink_peer.py) get pytest's assertion
rewriting, so a failed assert in them explains itself as it did in a test module; and no test
may leave `companion run`'s flight folders in the checkout."""

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

pytest.register_assert_rewrite("flights", "mavlink_peer")

# Property tests draw the same examples on every run (Hypothesis's advice for CI): a submission
# is judged by one clean-clone run, and a rare example found there would fail it at random.
# Run with HYPOTHESIS_PROFILE=explore to draw new ones.
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True, scope="session")
def _no_flight_folders_left_in_the_repo() -> Iterator[None]:
    """`companion run` records into ./flights by default: a test that runs it must pass
    --no-record or a tmp dir, or it leaves flights in the checkout."""
    flights = Path(__file__).resolve().parents[1] / "flights"
    there_before = flights.exists()
    yield
    assert there_before or not flights.exists(), f"a test recorded into {flights}"
