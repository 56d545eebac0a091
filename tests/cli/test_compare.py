"""``relnet reproduce --check``: a rerun beside the committed results."""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path

import pytest

from relnet_marl.cli import main
from relnet_marl.compare import check, check_experiment, fisher_exact

COMMITTED = Path(__file__).resolve().parents[2] / "results" / "paper" / "runs" / "rc-c"
PORTABLE = {"mode": "portable", "aten": "AVX2", "mkl": "COMPATIBLE", "torch": "2.13.0"}


@pytest.mark.parametrize(
    ("table", "p"),
    [  # scipy.stats.fisher_exact's two-sided p-values
        ((8, 10, 2, 10), 0.023014137565221155),
        ((10, 10, 0, 10), 1.082508822446903e-05),
        ((9, 10, 5, 10), 0.14086687306501547),
        ((10, 10, 8, 10), 0.4736842105263158),
        ((3, 7, 6, 9), 0.6145104895104895),
        ((5, 10, 5, 10), 1.0),
    ],
)
def test_fisher_exact_matches_scipy(table: tuple[int, int, int, int], p: float) -> None:
    assert fisher_exact(*table) == pytest.approx(p, rel=1e-9)
    a, n, b, m = table
    assert fisher_exact(b, m, a, n) == pytest.approx(p, rel=1e-9)  # symmetric


def _run(root: Path, summary: dict, metrics: dict[str, bytes]) -> Path:
    """A reproduce output directory holding rc-c with this summary and these metrics."""
    run = root / "runs" / "rc-c"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps(summary))
    for seed, data in metrics.items():
        (run / f"metrics_seed{seed}.csv").write_bytes(data)
    return run


def _summary(numerics: dict | None, shift: float = 0.0, red_per_seed=None) -> dict:
    summary = copy.deepcopy(json.loads((COMMITTED / "summary.json").read_text()))
    if numerics is not None:
        summary["numerics"] = numerics
    for stats in summary["final"].values():
        stats["per_seed"] = [v + shift for v in stats["per_seed"]]
        stats["mean"] += shift
    if red_per_seed is not None:
        summary["final"]["red"]["per_seed"] = red_per_seed
    return summary


METRICS = {str(s): f"seed {s}\n".encode() for s in range(10)}


def test_same_portable_numerics_are_held_to_the_bytes(tmp_path: Path) -> None:
    theirs = _run(tmp_path / "a", _summary(PORTABLE), METRICS)
    mine = _run(tmp_path / "b", _summary(PORTABLE), METRICS)
    assert check_experiment("rc-c", mine, theirs, {}).verdict == "same bytes"
    (mine / "metrics_seed3.csv").write_bytes(b"other\n")
    result = check_experiment("rc-c", mine, theirs, {})
    assert (result.verdict, result.detail) == (
        "DIFFERS",
        "metrics of seeds ['3'] differ under the same numerics",
    )


def test_digests_are_read_from_curves_where_the_files_are_not_kept(tmp_path: Path) -> None:
    theirs = _run(tmp_path / "a", _summary(PORTABLE), {})
    digests = {s: hashlib.sha256(d).hexdigest() for s, d in METRICS.items()}
    (theirs / "curves.json").write_text(json.dumps({"metrics_sha256": digests}))
    mine = _run(tmp_path / "b", _summary(PORTABLE), METRICS)
    assert check_experiment("rc-c", mine, theirs, {}).verdict == "same bytes"


def test_other_numerics_are_compared_as_samples(tmp_path: Path) -> None:
    native = {**PORTABLE, "mode": "native", "mkl": "OFF"}
    theirs = _run(tmp_path / "a", _summary(PORTABLE), METRICS)
    mine = _run(tmp_path / "b", _summary(native), {"0": b"x"})
    result = check_experiment("rc-c", mine, theirs, {})
    assert result.verdict == "agrees"
    assert "optimum in 10/10 vs 10/10 seeds (Fisher p = 1.00)" in result.detail


def test_a_shifted_mean_differs(tmp_path: Path) -> None:
    theirs = _run(tmp_path / "a", _summary(None), {})
    mine = _run(tmp_path / "b", _summary(None, shift=-1.0), {})
    result = check_experiment("rc-c", mine, theirs, {})
    assert result.verdict == "DIFFERS"
    assert result.detail.startswith("red 8.00 ± 0.00 vs 9.00 ± 0.00; blue -3.00 ± 0.00 vs")


def test_a_lower_success_share_differs_by_fishers_test(tmp_path: Path) -> None:
    """Two seeds of ten off the optimum is within noise; eight is not."""
    theirs = _run(tmp_path / "a", _summary(None), {})
    two = _run(tmp_path / "b", _summary(None, red_per_seed=[9.0] * 8 + [8.0] * 2), {})
    eight = _run(tmp_path / "c", _summary(None, red_per_seed=[9.0] * 2 + [8.0] * 8), {})
    assert "optimum in 8/10 vs 10/10" in check_experiment("rc-c", two, theirs, {}).detail
    result = check_experiment("rc-c", eight, theirs, {})
    assert result.verdict == "DIFFERS"
    assert "optimum in 2/10 vs 10/10 seeds (Fisher p = 0.00)" in result.detail


def test_the_command_exits_1_on_a_difference_and_2_on_nothing_to_compare(
    tmp_path: Path, capsys
) -> None:
    _run(tmp_path / "a", _summary(None), {})
    _run(tmp_path / "b", _summary(None), {})
    _run(tmp_path / "c", _summary(None, shift=-1.0), {})
    base = ["reproduce", "--against", str(tmp_path / "a"), "--check"]
    assert main([*base, str(tmp_path / "b")]) == 0
    assert "| rc-c | agrees |" in capsys.readouterr().out
    assert main([*base, str(tmp_path / "c")]) == 1
    assert "relnet: 1 experiment(s) differ: rc-c" in capsys.readouterr().err
    assert main([*base, str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("relnet: error: ")
    assert "no finished experiment in common" in err
    assert err.count("\n") == 1
    assert [c.id for c in check(tmp_path / "b", tmp_path / "a")] == ["rc-c"]


def test_check_lists_experiments_in_the_papers_order_and_seeds_as_numbers(tmp_path: Path) -> None:
    """Two experiments whose names sort the other way (drc_rm-c before rc-c), twelve seeds
    of which 2 and 10 differ (as text, '10' before '2')."""
    twelve = {str(s): f"seed {s}\n".encode() for s in range(12)}
    for root in ("a", "b"):
        for exp_id in ("drc_rm-c", "rc-c"):
            run = tmp_path / root / "runs" / exp_id
            run.mkdir(parents=True)
            summary = json.loads((COMMITTED.parent / exp_id / "summary.json").read_text())
            (run / "summary.json").write_text(json.dumps(summary | {"numerics": PORTABLE}))
            for seed, data in twelve.items():
                differs = root == "b" and exp_id == "rc-c" and seed in ("2", "10")
                (run / f"metrics_seed{seed}.csv").write_bytes(b"other\n" if differs else data)
    checks = check(tmp_path / "b", tmp_path / "a")
    assert [(c.id, c.verdict) for c in checks] == [("rc-c", "DIFFERS"), ("drc_rm-c", "same bytes")]
    assert checks[0].detail == "metrics of seeds ['2', '10'] differ under the same numerics"
