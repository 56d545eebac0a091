"""The committed reproduction (`results/paper/`): consistent, and reproducible from scratch."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from relnet_marl.experiments import EXPERIMENTS
from relnet_marl.report import experiment_result, markdown
from relnet_marl.reproduce import reproduce
from relnet_marl.run.directory import RunDir
from relnet_marl.run.session import train

RESULTS = Path(__file__).resolve().parents[2] / "results" / "paper"
pytestmark = pytest.mark.skipif(
    not (RESULTS / "results.json").exists(), reason="no committed results"
)


def _committed() -> dict[str, dict]:
    return {e["id"]: e for e in json.loads((RESULTS / "results.json").read_text())["experiments"]}


@pytest.mark.slow  # solves every experiment's world exactly (~10 s)
def test_results_json_and_md_follow_from_the_committed_runs() -> None:
    committed = _committed()
    assert committed
    cache: dict = {}
    for exp_id, result in committed.items():
        run = RESULTS / "runs" / exp_id
        summary = json.loads((run / "summary.json").read_text())
        assert summary["seeds"] == list(range(10))
        preset = EXPERIMENTS[exp_id].config(tuple(summary["seeds"]))
        # Every committed run is portable: the bytes any x86-64 machine with AVX2 computes.
        assert summary["numerics"]["mode"] == "portable", exp_id
        assert RunDir(run).is_current(preset), f"{exp_id}: made with an older preset or graph"
        assert experiment_result(EXPERIMENTS[exp_id], summary, cache) == result
        assert (RESULTS / "figures" / f"{exp_id}.png").exists()
    assert markdown(committed.values()) in (RESULTS / "results.md").read_text()


@pytest.mark.slow  # two seeds of rc-c's full budget
@pytest.mark.parametrize("exp_id", ["rc-c"])
def test_rerunning_from_scratch_gives_the_committed_numbers(exp_id: str, tmp_path: Path) -> None:
    """The committed run's first and last seeds retrained from scratch as one population:
    their metrics files are the committed bytes and their final rewards the committed ones.
    With VDN a seed's numbers do not depend on which seeds share its population
    (tests/marl/test_trainer.py), so two seeds check what all ten would, at a fifth of
    the cost."""
    if exp_id not in _committed():
        pytest.skip(f"{exp_id} is not in the committed results")
    run = RESULTS / "runs" / exp_id
    digests = json.loads((run / "curves.json").read_text())["metrics_sha256"]
    committed_seeds = json.loads((run / "summary.json").read_text())["seeds"]
    seeds = (committed_seeds[0], committed_seeds[-1])
    summary = train(EXPERIMENTS[exp_id].config(seeds), tmp_path)
    for seed in seeds:
        data = (tmp_path / f"metrics_seed{seed}.csv").read_bytes()
        assert hashlib.sha256(data).hexdigest() == digests[str(seed)], f"seed {seed}"
    committed = json.loads((run / "summary.json").read_text())["final"]
    for agent, stats in summary["final"].items():
        per_seed = committed[agent]["per_seed"]
        assert stats["per_seed"] == [per_seed[committed_seeds.index(s)] for s in seeds]


@pytest.mark.slow  # rc-b and rc-c at their full budget, two seeds each, as one population
def test_a_merged_reproduction_gives_the_committed_bytes(tmp_path: Path) -> None:
    """``relnet reproduce``'s merged population at the committed runs' budget, split into
    runs whose metrics files are the committed runs' (trained alone, ten seeds each). The
    first and last seeds check what all ten would (a VDN member's numbers do not depend
    on the others in its population: tests/marl/test_merge.py), at a fifth of the cost,
    and with seeds 0 and 9 the members are 0, 9, 10 and 19, not 0 to 3."""
    ids = ["rc-b", "rc-c"]
    if any(i not in _committed() for i in ids):
        pytest.skip("rc-b and rc-c are not both in the committed results")
    seeds = (0, 9)
    outcomes = reproduce(ids, seeds=seeds, out=tmp_path, workers=1)
    assert [o.status for o in outcomes] == ["done", "done"]
    assert (tmp_path / "populations" / "rc-b+rc-c").is_dir()
    for exp_id in ids:
        ours = json.loads((tmp_path / "runs" / exp_id / "curves.json").read_text())
        committed = json.loads((RESULTS / "runs" / exp_id / "curves.json").read_text())
        digests = committed["metrics_sha256"]
        assert ours["metrics_sha256"] == {str(s): digests[str(s)] for s in seeds}, exp_id


def test_the_readme_table_is_the_committed_one() -> None:
    readme = (RESULTS.parents[1] / "README.md").read_text()
    block = readme.split("<!-- results:begin -->\n")[1].split("<!-- results:end -->")[0]
    tables = block.replace("### Table", "## Table").strip()
    assert tables
    assert tables in (RESULTS / "results.md").read_text()
