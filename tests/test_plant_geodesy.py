"""sim_bridge.geodesy.LocalFrame gives pymap3d.ned2geodetic's answer (what the plant used before)
within 1e-12 deg and 1e-6 m, over homes from the equator to 80 deg and points 5 km around."""

from __future__ import annotations

import numpy as np
import pymap3d

from sim_bridge.geodesy import LocalFrame


def test_local_frame_matches_pymap3d() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        home = (rng.uniform(-80.0, 80.0), rng.uniform(-180.0, 180.0), rng.uniform(-50.0, 3000.0))
        ned = rng.uniform(-5000.0, 5000.0, 3) * (1.0, 1.0, 0.1)
        want = pymap3d.ned2geodetic(*ned, *home)
        got = LocalFrame(*home).geodetic(*ned)
        assert abs(got[0] - want[0]) < 1e-12 and abs(got[1] - want[1]) < 1e-12, (home, ned)
        assert abs(got[2] - want[2]) < 1e-6, (home, ned)
