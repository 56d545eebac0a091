"""Student-t quantiles and intervals against printed t-table values."""

from __future__ import annotations

import math

import pytest

from relnet_marl.stats import mean_ci95, t_cdf, t_quantile

# (p, df, t_p): standard t-table entries (six decimals).
T_TABLE = [
    (0.975, 1, 12.706205),
    (0.975, 2, 4.302653),
    (0.975, 3, 3.182446),
    (0.975, 4, 2.776445),
    (0.975, 9, 2.262157),
    (0.975, 19, 2.093024),
    (0.975, 30, 2.042272),
    (0.95, 5, 2.015048),
    (0.99, 10, 2.763769),
    (0.995, 20, 2.845340),
    (0.9, 1, 3.077684),
    (0.75, 7, 0.711142),
]


@pytest.mark.parametrize(("p", "df", "t"), T_TABLE)
def test_t_quantile_matches_the_table(p: float, df: int, t: float) -> None:
    assert t_quantile(p, df) == pytest.approx(t, abs=2e-6)
    assert t_quantile(1.0 - p, df) == pytest.approx(-t, abs=2e-6)


@pytest.mark.parametrize(("p", "df", "t"), T_TABLE)
def test_t_cdf_inverts_the_table(p: float, df: int, t: float) -> None:
    assert t_cdf(t, df) == pytest.approx(p, abs=1e-6)
    assert t_cdf(-t, df) == pytest.approx(1.0 - p, abs=1e-6)


def test_t_cdf_closed_forms() -> None:
    """df = 1 is Cauchy, df = 2 has ``F(t) = 1/2 + t / (2 sqrt(2 + t^2))``."""
    for t in (-30.0, -3.0, -0.4, 0.0, 0.7, 2.0, 50.0):
        assert t_cdf(t, 1) == pytest.approx(0.5 + math.atan(t) / math.pi, abs=1e-12)
        assert t_cdf(t, 2) == pytest.approx(0.5 + t / (2 * math.sqrt(2 + t * t)), abs=1e-12)


def test_large_df_tends_to_the_normal_quantile() -> None:
    assert t_quantile(0.975, 100_000) == pytest.approx(1.959964, abs=1e-4)


@pytest.mark.parametrize("p", [0.0, 1.0, -0.5, 1.5])
def test_quantile_outside_zero_one_is_refused(p: float) -> None:
    with pytest.raises(ValueError, match="p must be in"):
        t_quantile(p, 3)


def test_mean_ci95_by_hand() -> None:
    # Ten values: mean 5.5, sample sd sqrt(55/6), half-width t_{0.975,9} * sd / sqrt(10).
    values = [float(v) for v in range(1, 11)]
    mean, half = mean_ci95(values)
    assert mean == 5.5
    assert half == pytest.approx(2.262157 * math.sqrt(55 / 6) / math.sqrt(10), rel=1e-6)
    # Two values: t_{0.975,1} * |a - b| / 2 (sd |a - b| / sqrt 2, over sqrt 2).
    mean, half = mean_ci95([9.0, -2.0])
    assert mean == 3.5
    assert half == pytest.approx(12.706205 * 11.0 / 2, rel=1e-6)


def test_mean_ci95_of_constants_and_of_one_run() -> None:
    assert mean_ci95([-5.0] * 4) == (-5.0, 0.0)
    assert mean_ci95([3.25]) == (3.25, 0.0)
    with pytest.raises(ValueError, match=r"^mean_ci95 needs at least one value$"):
        mean_ci95([])


def test_t_cdf_at_the_infinities() -> None:
    """The limits are exact (the incomplete beta's ends, not its continued fraction)."""
    for df in (1, 4, 30):
        assert t_cdf(math.inf, df) == 1.0
        assert t_cdf(-math.inf, df) == 0.0
