"""The helper modules the tests import (flights.py, mavlink_peer.py) get pytest's assertion
rewriting, so a failed assert in them explains itself as it did in a test module."""

import pytest

pytest.register_assert_rewrite("flights", "mavlink_peer")
