"""Seeded random manoeuvres: a suite scenario file of random legs, the same for the same seed."""

from __future__ import annotations

import tomllib

import numpy as np

from sim_bridge.scenario import parse_scenario


def random_manoeuvres_toml(seed: int, duration_s: float = 45.0) -> str:
    """A scenario file of seeded random legs (2-5 s, 3-12 m/s, |turn| <= 40 deg/s); deterministic."""
    rng = np.random.default_rng(seed)
    # From 3 to 6 m/s at 1.5 m/s^2 first, as every suite scenario starts.
    legs = ["[[target.segment]]\nduration_s = 6.0\nspeed = 6.0\naccel = 1.5\n"]
    t = 6.0
    while t < duration_s:
        dur = float(np.round(rng.uniform(2.0, 5.0), 1))
        speed = float(np.round(rng.uniform(3.0, 12.0), 1))
        turn = float(np.round(rng.uniform(-40.0, 40.0), 1))
        legs.append(
            f"[[target.segment]]\nduration_s = {dur}\nspeed = {speed}\nyaw_rate_deg = {turn}\naccel = 3.0\n"
        )
        t += dur
    camera = "\n".join(f"{k} = {v!r}" for k, v in _SUITE_CAMERA.items())
    text = (
        f'name = "random-{seed}"\n'
        f'description = "seeded random manoeuvres (seed {seed}): 2-5 s legs, 3-12 m/s, turns <= 40 deg/s"\n'
        f"duration_s = {duration_s}\nsettle_s = 6.0\nseed = {seed}\n\n"
        "[vehicle]\nnorth = 0.0\neast = 0.0\nalt = 10.0\nyaw_deg = 0.0\nmax_speed = 18.0\nmax_accel = 5.0\n\n"
        "[target]\nnorth = 10.0\neast = 0.0\nheading_deg = 0.0\nspeed = 3.0\n\n"
        + "\n".join(legs)
        + f"\n[camera]\n{camera}\n\n[metrics]\nR = 10.0\n"
    )
    parse_scenario(tomllib.loads(text))  # never write a file the loader would refuse
    return text


# The camera of every suite scenario: a real tracker's rate, latency, noise and dropouts.
_SUITE_CAMERA = {
    "source": "image",
    "rate_hz": 15.0,
    "latency_s": 0.08,
    "noise_px": 2.0,
    "noise_m": 0.5,
    "dropout": 0.1,
    "hfov_deg": 80.0,
    "vfov_deg": 50.0,
    "pan_deg": 0.0,
    "tilt_deg": 45.0,
}
