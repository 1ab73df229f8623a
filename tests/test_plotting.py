"""The S71 comparison drawn in every EMB run's plot (dpdjax.plotting), on constructed
observables whose answer is known."""

import numpy as np
import pytest

from dpdjax import plotting


def _trajectory(volume_of_dp, n=200, k_a=1.0e4, v0=268.0, a0=201.0):
    """a_ww held for 40 samples, ramped over 40, held for 120; dp follows the ramp."""
    t = np.arange(n) * 0.005
    a_ww = np.concatenate([np.full(40, 25.0), np.linspace(25.0, 60.0, 40), np.full(n - 80, 60.0)])
    dp = 3.0 + (a_ww - 25.0)
    p_in = np.full(n, 17.0)
    obs = {"time": t, "a_ww": a_ww, "pressure_outside": p_in + dp, "pressure_inside": p_in,
           "volume": volume_of_dp(dp)}
    return {"observables": obs, "shell": "emb", "area_modulus": k_a, "V0": v0, "A0": a0}


def test_s71_response_of_a_shell_that_follows_s71_exactly():
    # V = V_ref (1 - 3 R (dp - dp_ref) / (4 K_a)) sample by sample: the measured and the
    # predicted change agree to round-off (1e-12 relative), the slope is S71's with
    # R = 3 V0 / A0, and the loaded window starts half-way into the final hold (a_ww
    # reaches 60 at the ramp's last sample, 79: 121 samples at 60, the last 61 loaded;
    # the ramp's first sample is still 25, so the reference is samples 0-40).
    k_a, v0, a0, v_ref = 1.0e4, 268.0, 201.0, 265.0
    slope = -3.0 * (3.0 * v0 / a0) / (4.0 * k_a)
    res = plotting.s71_response(_trajectory(lambda dp: v_ref * (1.0 + slope * (dp - 3.0)),
                                            k_a=k_a, v0=v0, a0=a0))
    assert res["slope"] == pytest.approx(slope, rel=1e-14)
    assert res["d_dp"] == pytest.approx(35.0, rel=1e-12)
    assert res["dV_over_V"] == pytest.approx(res["dV_over_V_S71"], rel=1e-12)
    assert res["dV_over_V"] == pytest.approx(slope * 35.0, rel=1e-12)
    assert res["loaded"] == slice(139, 200) and res["reference"] == slice(0, 41)
    assert res["dV_over_V_stderr"] < 1e-12 and res["breathing"] == 0.0


def test_s71_response_is_none_without_a_pressure_change_or_a_shell():
    held = _trajectory(lambda dp: np.full_like(dp, 265.0))
    held["observables"]["a_ww"] = np.full(200, 25.0)
    assert plotting.s71_response(held) is None
    gv = _trajectory(lambda dp: np.full_like(dp, 265.0))
    gv["shell"] = "gv"
    assert plotting.s71_response(gv) is None


def test_running_mean_is_exact_on_a_line_away_from_the_ends():
    # a centred mean of a straight line is the line itself (5 samples wide; the ends
    # average fewer samples)
    x = np.arange(20.0)
    assert np.allclose(plotting.running_mean(x, 5)[2:-2], x[2:-2], rtol=0, atol=1e-12)
