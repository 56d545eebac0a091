"""Portable numerics (``run.numerics``): in force in every process that trains, from the
command line, in worker processes and in Ray tasks, and the same bits as digests recorded
elsewhere.

``data/portable_numerics.json`` holds the metrics files' SHA-256 of four short runs under
``run.numerics=portable``; ``data/shared_reference_amd_epyc.json`` is the shared reference
made on an AMD EPYC with ``MKL_CBWR=AVX2,STRICT ATEN_CPU_CAPABILITY=avx2`` (copied from
the project's shared data; see its ``what``)."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from relnet_marl import numerics
from relnet_marl.compare import metrics_digests
from relnet_marl.config import ConfigError, TrainConfig
from relnet_marl.run.session import new_run, open_or_resume
from relnet_marl.trainer import Trainer

DATA = Path(__file__).parents[1] / "data"
PORTABLE = json.loads((DATA / "portable_numerics.json").read_text())
SHARED = json.loads((DATA / "shared_reference_amd_epyc.json").read_text())


def clean_env(**extra: str) -> dict[str, str]:
    """This process's environment without the two variables portable numerics set."""
    env = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENV}
    return {**env, **extra}


def python(code: str, env: dict[str, str]) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return done.stdout


def relnet_digests(command: str, out: Path, env: dict[str, str], *extra: str) -> dict[str, str]:
    """Run a recorded ``relnet train ... --out DIR`` command in a fresh process; the SHA-256
    of each seed's metrics file."""
    argv = [a if a != "DIR" else str(out) for a in shlex.split(command)]
    assert argv[0] == "relnet"
    argv = [sys.executable, "-m", "relnet_marl.cli", *argv[1:], *extra]
    subprocess.run(argv, env=env, capture_output=True, text=True, check=True)
    return metrics_digests(out)


def portable_here() -> str | None:
    """Why the recorded portable digests cannot be expected here (None: they can), from
    this process, which conftest put in portable numerics."""
    state = numerics.active()
    why = numerics.unavailable(state)
    if why is None and state["torch"] != PORTABLE["torch"]:
        why = f"torch {state['torch']}; the digests were recorded with torch {PORTABLE['torch']}"
    return why


needs_portable = pytest.mark.skipif(
    (why := portable_here()) is not None, reason=f"portable numerics cannot hold here: {why}"
)
RUNS = {run["id"]: run for run in PORTABLE["runs"]}


def test_this_test_process_computes_in_portable_numerics() -> None:
    """conftest pins the suite's arithmetic before torch's first operation."""
    state = numerics.active()
    if numerics.unavailable(state) is None:
        assert (state["aten"], state["mkl"]) == ("AVX2", "COMPATIBLE")


def test_portable_is_set_by_relnet_itself_in_a_fresh_process() -> None:
    code = (
        "import json; from relnet_marl import numerics;"
        " print(json.dumps(numerics.ensure('portable')))"
    )
    state = json.loads(python(code, clean_env(MKL_CBWR="AVX2", ATEN_CPU_CAPABILITY="default")))
    if numerics.unavailable(state) is None:
        assert (state["aten"], state["mkl"]) == ("AVX2", "COMPATIBLE")


def test_a_process_that_already_computed_is_refused_in_one_line() -> None:
    code = (
        "import torch; torch.ones(3, 3) @ torch.ones(3, 3)\n"
        "from relnet_marl import numerics\n"
        "try:\n"
        "    numerics.ensure('portable')\n"
        "except numerics.NumericsError as exc:\n"
        "    print(exc)\n"
    )
    printed = python(code, clean_env())
    if numerics.unavailable(numerics.active()) is None:
        assert printed.startswith("run.numerics=portable: torch in this process already")
        assert "MKL_CBWR=COMPATIBLE ATEN_CPU_CAPABILITY=avx2" in printed
        assert printed.count("\n") == 1


HOLDING = {"aten": "AVX2", "mkl": "COMPATIBLE", "torch": "2.13.0", "machine": "x86_64"}


@pytest.fixture
def machine(monkeypatch: pytest.MonkeyPatch):
    """``ensure("portable")`` on a machine described by the test: ``active()`` reports
    ``state`` and ``/proc/cpuinfo`` says AVX2 or not; the process's own arithmetic is left
    alone, and the once-per-process note is forgotten before and after."""

    def describe(avx2: bool = True, **state: str | None) -> None:
        monkeypatch.setattr(numerics, "request", lambda mode: None)
        monkeypatch.setattr(numerics, "active", lambda: {**HOLDING, **state})
        monkeypatch.setattr(numerics, "_has_avx2", lambda: avx2)

    numerics._note.cache_clear()
    yield describe
    numerics._note.cache_clear()


@pytest.mark.parametrize(
    ("state", "avx2", "why"),
    [
        ({"machine": "aarch64", "aten": "DEFAULT"}, True, "this is not an x86-64 CPU (aarch64)"),
        ({"mkl": None}, True, "this torch build has no MKL"),
        ({"aten": "DEFAULT", "mkl": "AUTO"}, False, "this CPU has no AVX2"),
    ],
)
def test_where_portable_cannot_hold_one_note_says_why_and_what_still_holds(
    machine, capsys, state: dict, avx2: bool, why: str
) -> None:
    """Not refused (the kernels it reports are not the pinned ones, which would refuse on
    a machine where portable holds): one line naming the reason, and what is guaranteed."""
    machine(avx2=avx2, **state)
    assert numerics.ensure("portable") == {**HOLDING, **state}
    numerics.ensure("portable")  # a second run in the process: no second note
    assert capsys.readouterr().err == (
        f"relnet: note: run.numerics=portable cannot hold: {why}; a run's numbers are the"
        " same on this machine for the same config and seeds, not across machines\n"
    )


def test_another_torch_release_is_noted_and_portable_still_applied(machine, capsys) -> None:
    machine(torch="2.14.0")
    assert numerics.ensure("portable")["torch"] == "2.14.0"
    err = capsys.readouterr().err
    assert err.startswith("relnet: note: torch 2.14.0: portable numerics give the same numbers")
    assert "committed with torch 2.13.0" in err
    assert err.count("\n") == 1


def test_where_portable_holds_nothing_is_said(machine, capsys) -> None:
    machine()
    assert numerics.ensure("portable") == HOLDING
    assert capsys.readouterr().err == ""


@needs_portable
@pytest.mark.parametrize(
    "run_id",
    [
        "switch2-b",
        pytest.param("qmix_bounded", marks=pytest.mark.slow),
        pytest.param("gru", marks=pytest.mark.slow),
        pytest.param("rc_bc-b", marks=pytest.mark.slow),
    ],
)
def test_the_recorded_portable_digests_are_reproduced(run_id: str, tmp_path: Path) -> None:
    """From a shell without the variables: relnet sets them, and the bytes are those
    recorded (on another machine, where the record says so)."""
    run = RUNS[run_id]
    assert relnet_digests(run["command"], tmp_path / "run", clean_env()) == run["metrics_sha256"]
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert config["run"]["numerics"] == "portable"
    assert summary["numerics"] == {
        "mode": "portable",
        "aten": "AVX2",
        "mkl": "COMPATIBLE",
        "torch": PORTABLE["torch"],
    }


@pytest.mark.slow  # the reference run over two processes (one fresh process: above)
@needs_portable
def test_worker_processes_compute_in_portable_numerics(tmp_path: Path) -> None:
    run = RUNS["switch2-b"]
    command = run["command"].replace("--workers 1", "--workers 2")
    assert relnet_digests(command, tmp_path / "run", clean_env()) == run["metrics_sha256"]


@pytest.mark.slow  # a fact about this machine's kernels more than a regression guard
@needs_portable
def test_native_numerics_are_other_arithmetic(tmp_path: Path) -> None:
    """The pin is what makes the digests: the same run on the machine's own kernels gives
    other bytes (the test above would fail if relnet left the kernels alone). Seed 0
    alone: a VDN member's bytes do not depend on the population it shares."""
    run = RUNS["switch2-b"]
    native = ["--seeds", "1", "--set", "run.numerics=native"]
    digests = relnet_digests(run["command"], tmp_path / "run", clean_env(), *native)
    (first, recorded), *_ = run["metrics_sha256"].items()
    assert list(digests) == [first]
    assert digests[first] != recorded


def test_a_resumed_run_keeps_its_numerics(tmp_path: Path) -> None:
    config = TrainConfig()
    config.run.seeds, config.run.episodes, config.run.checkpoint_every = (0,), 4, 2
    config.run.numerics, config.run.tensorboard = "portable", False
    new_run(Trainer(config), tmp_path).train()
    assert json.loads((tmp_path / "config.json").read_text())["run"]["numerics"] == "portable"
    config.run.numerics = "native"
    with pytest.raises(ConfigError, match=r"differs in run\.numerics: 'portable' vs 'native'"):
        open_or_resume(config, tmp_path)


def _mkl_branch_for(value: str) -> str | None:
    code = (
        "import json, torch; torch.ones(2, 2) @ torch.ones(2, 2);"
        " from relnet_marl import numerics; print(json.dumps(numerics.active()['mkl']))"
    )
    return json.loads(python(code, clean_env(MKL_CBWR=value)))


@pytest.mark.slow  # four short trainings
def test_the_shared_amd_reference_is_reproduced_under_its_own_variables(tmp_path: Path) -> None:
    """The shared reference ran MKL_CBWR=AVX2,STRICT on an AMD EPYC, where MKL has no AVX2
    branch and runs AUTO instead: its bytes are those of MKL's AUTO branch of that CPU, so
    they can be expected only where MKL resolves AVX2,STRICT to AUTO,STRICT too."""
    branch = _mkl_branch_for(SHARED["environment"]["MKL_CBWR"])
    if branch != "AUTO,STRICT":
        pytest.skip(f"MKL_CBWR=AVX2,STRICT runs MKL's {branch} branch here, not AUTO,STRICT")
    env = clean_env(**SHARED["environment"])
    for k, run in enumerate(SHARED["runs"]):
        digests = relnet_digests(
            run["command"], tmp_path / str(k), env, "--set", "run.numerics=native"
        )
        assert digests == run["metrics_sha256"], run["command"]


def test_native_numerics_put_nothing_into_the_environment(monkeypatch) -> None:
    """``native`` (the default) pins nothing, so the workers a native run starts compute
    with their machine's own kernels, as one process would; ``portable`` pins both."""
    for name in numerics.PORTABLE_ENV:
        monkeypatch.delenv(name, raising=False)
    numerics.request("native")
    assert not set(numerics.PORTABLE_ENV) & set(os.environ)
    numerics.request("portable")
    assert {name: os.environ[name] for name in numerics.PORTABLE_ENV} == numerics.PORTABLE_ENV
