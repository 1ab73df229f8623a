"""Couette flow at an EMB-spaced wall (`dpdjax.couette.QUICK`, the quick run of
experiments/no_slip.py), ~1 min on 2 cores.

The full runs of the experiment (README, ``out/no_slip/``) measured the slip length b
at ``a_ws = 100`` with 30 tau of sampling:

* the dpdjax.config defaults (kernel power k_ws = 1/4, gamma_ws = 50, water k = 1):
  b = -0.06 +- 0.03 r_c (dt = 0.01) and -0.20 +- 0.03 r_c (dt = 0.002), no-slip within
  0.2 r_c of the plane of the wall beads;
* the earlier defaults (k_ws = 1, gamma_ws = 20): tens of r_c, close to perfect slip,
  because the water sits at ~0.8 r_c from the beads, where w_D = (1 - r)^2 ~ 0.04.

The quick runs here (a 5 x 3 r_c wall, 6 tau of sampling) test both ends:

* defaults, started from the no-slip Couette profile: the profile stays there
  (measured b = -0.23 +- 0.04). A slippery wall loses its first layer within ~1 tau,
  so the profile could not stay; the control below shows it does not.
* the earlier parameters, with the experiment's own start: the friction is so small that
  even with the quick run's 3-sigma error bar the slip length exceeds the wall-to-wall
  distance H = 6 r_c.

Both also check what the measurement rests on: no water bead crosses a wall, the wall
beads move ballistically, and the water stays at k_BT = 1.
"""

import math

import numpy as np
import pytest

from dpdjax import couette


# seed 0: the experiment's first run (its --seed default), whose numbers the docstrings
# quote
@pytest.fixture(scope="module")
def default_report():
    spec = couette.QUICK.replace(initial_slip=0.0)
    result, setup = couette.run_couette(couette.GAMMA_WS, spec, seed=0)
    return {"spec": spec, "setup": setup, "runs": [result]}


@pytest.fixture(scope="module")
def earlier_report():
    spec = couette.QUICK.replace(kernel_power_ws=1.0, a_ws=100.0)
    result, setup = couette.run_couette(20.0, spec, seed=0)
    return {"spec": spec, "setup": setup, "runs": [result]}


@pytest.fixture(params=["default_report", "earlier_report"])
def any_report(request):
    return request.getfixturevalue(request.param)


@pytest.mark.slow
def test_walls_impermeable_and_ballistic(any_report):
    run = any_report["runs"][0]
    # Barrier ~330 k_BT at the plane (dpdjax.config): not a single crossing is expected.
    assert run["crossed_max_all_stages"] == 0
    # m = 1e8 against pair forces of O(10-100): the velocity changes by ~1e-7.
    assert run["wall_velocity_drift_max_all_stages"] < 1e-5
    assert run["wall_z_drift_max"] < 1e-4


@pytest.mark.slow
def test_water_temperature(any_report):
    run = any_report["runs"][0]
    # dt = 0.01 heats pure DPD water by ~1 % (experiments/dpd_validation.py) and the
    # thermostat removes most of the shear heating (full runs: 1.01 at the earlier
    # parameters, 1.06 at the defaults, whose wall transmits the full shear stress). The
    # quick run's 425 water beads over 6 tau scatter by ~2 % (measured: 0.976 and 1.052):
    # 10 % is > 3 sigma beyond the full runs' range.
    assert abs(run["temperature_yz"] - 1.0) < 0.10


@pytest.mark.slow
def test_defaults_give_no_slip(default_report):
    run = default_report["runs"][0]
    assert default_report["spec"].kernel_power_ws == 0.25 and run["gamma_ws"] == 50.0
    b, error = run["b_profile"], run["b_profile_error"]
    assert error > 0 and math.isfinite(b)
    # No-slip: the hydrodynamic boundary within 0.5 r_c of the bead plane (the first fluid
    # layer sits ~0.8 r_c from it). Measured -0.23 +- 0.04 (quick), -0.06 +- 0.03 (full,
    # dt = 0.01), -0.20 +- 0.03 (full, dt = 0.002). A slip length of H (the earlier
    # parameters' lower bound below) gives b ~ 1-2 r_c here already (measured 1.21 +-
    # 0.27 from the same no-slip start), so 0.5 separates the two.
    assert abs(b) < 0.5, (b, error)


@pytest.mark.slow
def test_earlier_parameters_are_far_from_no_slip(earlier_report):
    run = earlier_report["runs"][0]
    width = earlier_report["setup"].width
    friction, error = run["friction"], run["friction_error"]
    assert error > 0 and math.isfinite(friction)
    # The viscosity is the kinetic-theory value here (the quick run's bulk shear rate is
    # too small to measure it); the full run's measured viscosity is within ~10 % of it.
    eta = couette.kinetic_theory_viscosity(k=earlier_report["spec"].kernel_power)
    smallest_slip = eta / (friction + 3 * error)
    assert smallest_slip > width, (friction, error, smallest_slip)


def test_profile_analysis_recovers_a_constructed_slip_length():
    # Synthetic samples, no run: each channel's bins hold the Couette profile of slip
    # length b, U_l + (U_u - U_l) (zeta + b) / (H + 2 b), and the walls feel the Navier
    # force -lambda A sum_faces (U_w - v(z_w)). The fits are least squares of an exact
    # line and the friction a ratio of exact means: round-off (1e-9 relative, sums of
    # ~60 bins of O(1) values) is all that separates them from b and lambda.
    spec = couette.QUICK
    setup = couette.build(couette.GAMMA_WS, spec, seed=0)
    n_bins = int(round(setup.box[2] / spec.bin_width))
    centres = (np.arange(n_bins) + 0.5) * setup.box[2] / n_bins
    channel, zeta = couette.channel_coordinate(centres, setup)
    b, lam, width, u = 0.7, 1.3, setup.width, setup.u_walls
    lower = np.where(channel == 0, u[0], u[1])
    upper = np.where(channel == 0, u[1], u[0])
    v = lower + (upper - lower) * (zeta + b) / (width + 2 * b)
    count = np.tile(np.full(n_bins, 10.0), (4, 1))
    samples = {"count": count, "vx": count * v}
    fits, bulk = couette.profile_fits(setup, samples, spec.fit_margin, n_bins)
    assert bulk.sum() > 10 and not bulk[np.abs(zeta) < spec.fit_margin].any()
    for c, (lo, up) in enumerate(((0, 1), (1, 0))):
        v_low, slope, v_up = fits[c, :, 0]
        assert slope == pytest.approx((u[up] - u[lo]) / (width + 2 * b), rel=1e-9)
        # b = n (v_line(z_w) - U_w) / s, n = +1 below the fluid, -1 above
        assert (v_low - u[lo]) / slope == pytest.approx(b, rel=1e-9)
        assert -(v_up - u[up]) / slope == pytest.approx(b, rel=1e-9)
    slip_a = (u[0] - fits[0, 0]) + (u[0] - fits[1, 2])
    slip_b = (u[1] - fits[0, 2]) + (u[1] - fits[1, 0])
    force = np.stack([-lam * setup.area * slip_a, -lam * setup.area * slip_b], 1)
    friction = couette.wall_friction(setup, fits, force)
    np.testing.assert_allclose(friction, lam, rtol=1e-9)
