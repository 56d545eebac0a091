"""Student-t quantiles and intervals against printed t-table values.

The warning that a run's budget was too short: greedy test returns still rising."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relnet_marl.cli import main
from relnet_marl.report import rising_at_end
from relnet_marl.stats import mean_ci95, still_rising, t_cdf, t_quantile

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


def _curves(shape, seeds: int = 3, tests: int = 20, noise: float = 0.05):
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 1.0, tests)
    return [(shape(x) + noise * rng.standard_normal(tests)).tolist() for _ in range(seeds)]


def test_a_curve_rising_to_its_end_is_rising() -> None:
    before, last = still_rising(_curves(lambda x: x))
    assert 0.6 < before < last < 1.0


@pytest.mark.parametrize(
    "shape",
    [lambda x: np.minimum(x, 0.5), lambda x: 0.0 * x, lambda x: 1.0 - x],
    ids=["plateaued", "flat", "falling"],
)
def test_a_curve_that_stopped_rising_is_not(shape) -> None:
    assert still_rising(_curves(shape)) is None


def test_noise_alone_is_not_a_rise_and_ten_tests_are_needed() -> None:
    assert still_rising(_curves(lambda x: 0.0 * x, noise=0.5)) is None
    assert still_rising(_curves(lambda x: x, tests=9)) is None
    assert still_rising(_curves(lambda x: x, tests=10)) is not None  # ten are enough


def test_three_rising_seeds_of_four_are_a_rise_two_are_not() -> None:
    x = np.linspace(0.0, 1.0, 20)
    rising, falling = x.tolist(), (0.5 - 0.1 * x).tolist()
    assert still_rising([rising] * 3 + [falling]) is not None
    assert still_rising([rising] * 2 + [falling] * 2) is None
    assert still_rising(_curves(lambda x: x, seeds=1, noise=0.0)) is not None  # one seed


def test_the_run_directory_check_reads_every_seeds_team_return(tmp_path) -> None:
    agents = ["a", "b"]
    header = "episode,train_a,train_b,test_a,test_b,epsilon,loss\n"
    for seed, slope in enumerate([1.0, 0.8]):
        rows = [
            f"{e},0,0,{slope * e / 200:.4f},{slope * e / 400:.4f},0.1,0.5"
            if e % 10 == 0
            else f"{e},0,0,,,0.1,0.5"
            for e in range(1, 201)
        ]
        (tmp_path / f"metrics_seed{seed}.csv").write_text(header + "\n".join(rows) + "\n")
    warning = rising_at_end(tmp_path, agents)
    assert warning is not None
    # team = a + b = 0.0075 e (seed 0), 0.006 e (seed 1); tests at e = 10, 20, ... 200:
    # fifths of four tests, e = 130..160 and 170..200
    assert "at the end (0.979 over the second-last fifth of the tests, 1.25 over the last)" in (
        warning
    )
    for seed in (0, 1):  # the last half of the tests flat: no warning
        path = tmp_path / f"metrics_seed{seed}.csv"
        flat = []
        for line in path.read_text().splitlines():
            cells = line.split(",")
            if cells[0].isdigit() and cells[3] and int(cells[0]) > 100:
                cells[3:5] = ["0.3", "0.3"]
            flat.append(",".join(cells))
        path.write_text("\n".join(flat) + "\n")
    assert rising_at_end(tmp_path, agents) is None


def _split_in_process(config, run_dir, *args, **kwargs) -> dict:
    """``train_split`` without its worker processes (their start-up is the test's cost;
    the split itself is ``test_workers``'): the whole population here, as the split's
    top level would hold it."""
    from relnet_marl.run.session import train

    return train(config, run_dir)


@pytest.mark.parametrize("workers", ["1", "2"])
def test_relnet_train_prints_the_warning_for_its_run(tmp_path, capsys, monkeypatch, workers):
    """The CLI asks about the run it just wrote (one process or split over workers: each
    path has its own call)."""
    import relnet_marl.report
    import relnet_marl.workers

    asked = []

    def rising(run_dir, agents):
        asked.append((run_dir, list(agents)))
        return "still rising (a test)"

    monkeypatch.setattr(relnet_marl.report, "rising_at_end", rising)
    monkeypatch.setattr(relnet_marl.workers, "train_split", _split_in_process)
    out = tmp_path / "run"
    argv = ["train", "--seeds", "2", "--episodes", "2", "--workers", workers, "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    assert asked == [(out, ["red", "blue"])]
    assert "relnet: warning: still rising (a test)" in capsys.readouterr().err
