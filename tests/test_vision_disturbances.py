"""Pixel noise: statistics, NaN handling, reproducibility, validation."""

import numpy as np
import pytest

from vsrl.vision import PixelNoise


@pytest.mark.parametrize("sigma", [5.0, 10.0])
def test_noise_statistics(sigma):
    uv = np.tile([[320.0, 240.0]], (20000, 1))
    out = PixelNoise(sigma, np.random.default_rng(0)).apply(uv)
    err = out - uv
    # std of a 40000-sample estimate: relative standard error ~ 1/sqrt(2n) = 0.35 %.
    assert abs(err.std() / sigma - 1) < 0.02
    assert np.all(np.abs(err.mean(axis=0)) < 4 * sigma / np.sqrt(len(uv)))
    assert abs(np.corrcoef(err[:, 0], err[:, 1])[0, 1]) < 0.03


def test_nan_rows_stay_nan_and_input_untouched():
    uv = np.array([[1.0, 2.0], [np.nan, np.nan], [3.0, 4.0]])
    before = uv.copy()
    out = PixelNoise(5.0, np.random.default_rng(1)).apply(uv)
    assert np.all(np.isnan(out[1])) and np.all(np.isfinite(out[[0, 2]]))
    assert not np.allclose(out[[0, 2]], uv[[0, 2]])
    np.testing.assert_array_equal(uv, before)


def test_reproducible_with_seed():
    uv = np.random.default_rng(2).uniform(0, 640, (4, 2))
    a = PixelNoise(5.0, np.random.default_rng(42)).apply(uv)
    b = PixelNoise(5.0, np.random.default_rng(42)).apply(uv)
    c = PixelNoise(5.0, np.random.default_rng(43)).apply(uv)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_visibility_does_not_shift_the_noise_stream():
    uv = np.random.default_rng(3).uniform(0, 640, (4, 2))
    hidden = uv.copy()
    hidden[2] = np.nan
    a = PixelNoise(5.0, np.random.default_rng(7)).apply(uv)
    b = PixelNoise(5.0, np.random.default_rng(7)).apply(hidden)
    np.testing.assert_array_equal(a[[0, 1, 3]], b[[0, 1, 3]])


def test_zero_sigma_is_identity_and_consumes_nothing():
    rng = np.random.default_rng(5)
    uv = np.array([[1.0, 2.0], [np.nan, np.nan]])
    np.testing.assert_array_equal(PixelNoise(0.0, rng).apply(uv), uv)
    assert rng.bit_generator.state == np.random.default_rng(5).bit_generator.state


@pytest.mark.parametrize("sigma", [-1.0, np.nan, np.inf])
def test_bad_sigma(sigma):
    with pytest.raises(ValueError, match="sigma"):
        PixelNoise(sigma, np.random.default_rng(0))


def test_bad_arguments():
    with pytest.raises(ValueError, match="Generator"):
        PixelNoise(1.0, np.random.RandomState(0))
    with pytest.raises(ValueError, match="shape"):
        PixelNoise(1.0, np.random.default_rng(0)).apply(np.zeros((3, 3)))
