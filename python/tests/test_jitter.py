"""Jitter: against a brute-force sliding window, vectorised over leading axes."""

import numpy as np
import pytest

import mmcsim


def brute(x, dt, window_s):
    """Largest peak-to-peak and RMS (about the window mean) over every full window of
    round(w/dt)+1 samples; the whole record when it is shorter (docs/jitter.md)."""
    n = min(int(np.floor(window_s / dt + 0.5)) + 1, len(x))
    pp = max(np.ptp(x[i : i + n]) for i in range(len(x) - n + 1))
    rms = max(np.std(x[i : i + n]) for i in range(len(x) - n + 1))
    return pp, rms


def test_matches_a_brute_force_sliding_window():
    rng = np.random.default_rng(3)
    dt = 0.01
    t = np.arange(700) * dt
    x = np.sin(2 * np.pi * 0.7 * t) + 0.1 * rng.normal(size=t.size) + 0.2 * t
    windows = [0.05, 1.0, 2.5, 100.0]
    j = mmcsim.jitter(x, dt, windows)
    np.testing.assert_array_equal(j["window_s"], windows)
    for i, w in enumerate(windows):
        pp, rms = brute(x, dt, w)
        assert j["peak_to_peak"][i] == pytest.approx(pp, rel=1e-12)
        assert j["rms"][i] == pytest.approx(rms, rel=1e-9)
    np.testing.assert_array_equal(j["clamped"], [False, False, False, True])
    np.testing.assert_array_equal(j["peak_to_peak_bounds"][:, 0], j["peak_to_peak"])


def test_is_vectorised_over_leading_axes():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(2, 3, 500))
    windows = [0.1, 1.0]
    j = mmcsim.jitter(x, 0.01, windows)
    assert j["peak_to_peak"].shape == (2, 3, 2)
    assert j["rms_bounds"].shape == (2, 3, 2, 2)
    assert j["clamped"].dtype == bool
    for a in range(2):
        for b in range(3):
            one = mmcsim.jitter(x[a, b], 0.01, windows)
            np.testing.assert_array_equal(j["peak_to_peak"][a, b], one["peak_to_peak"])
            np.testing.assert_array_equal(j["rms"][a, b], one["rms"])
    # the time axis may be any view
    xt = np.ascontiguousarray(x.transpose(2, 0, 1)).transpose(1, 2, 0)
    assert not xt.flags.c_contiguous
    np.testing.assert_array_equal(mmcsim.jitter(xt, 0.01, windows)["peak_to_peak"], j["peak_to_peak"])
    xf = np.asfortranarray(x)
    np.testing.assert_array_equal(mmcsim.jitter(xf, 0.01, windows)["rms"], j["rms"])


@pytest.mark.parametrize(
    "args, field",
    [
        ((np.ones(10), 0.0, [1.0]), "dt"),
        ((np.ones(10), 0.1, [-1.0]), "windows"),
        ((np.ones(10), 0.1, []), "windows"),
        ((np.float64(1.0), 0.1, [1.0]), "signal"),
        ((np.ones(10, dtype=complex), 0.1, [1.0]), "signal"),
    ],
)
def test_bad_arguments_name_the_field(args, field):
    with pytest.raises(mmcsim.MmcError) as e:
        mmcsim.jitter(*args)
    assert e.value.field == field, (e.value.field, str(e.value))
