"""Exploration strategies (``relnet_marl.exploration``): what each does with the same
Q-values, masks and uniforms, and that the trainer acts through the configured one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from relnet_marl.cli import main
from relnet_marl.exploration import EXPLORATIONS, boltzmann, epsilon_greedy


def test_epsilon_greedy_takes_the_best_allowed_action() -> None:
    q = np.array([[[1.0, 5.0, 3.0], [-4.0, -1.0, -2.0]]])
    mask = np.array([[[True, False, True], [True, True, True]]])
    assert epsilon_greedy(q, mask, None, 1.0).tolist() == [[2, 1]]  # None: greedy at any eps
    u = np.array([[[0.99, 0.9, 0.95, 0.2], [0.7, 0.1, 0.2, 0.3]]])
    assert epsilon_greedy(q, mask, u, 0.5).tolist() == [[2, 1]]  # u[..., 0] >= eps: greedy


def test_epsilon_greedy_explores_with_the_largest_allowed_uniform() -> None:
    q = np.array([[[1.0, 5.0, 3.0], [-4.0, -1.0, -2.0]]])
    mask = np.array([[[True, False, True], [True, True, False]]])
    # agent 0: u = 0.95 is on a refused action, so 0.9 (action 0) wins; agent 1: 0.3 is
    # refused, 0.2 (action 1) wins, and its greedy action is also 1.
    u = np.array([[[0.1, 0.9, 0.95, 0.2], [0.0, 0.1, 0.2, 0.3]]])
    assert epsilon_greedy(q, mask, u, 0.5).tolist() == [[0, 1]]
    u[0, 1, 1:] = [0.6, 0.05, 0.0]  # agent 1 now explores to action 0
    assert epsilon_greedy(q, mask, u, 0.5).tolist() == [[0, 0]]
    # u[..., 0] == epsilon is not below it: no exploration (and epsilon 0 never explores)
    u[0, :, 0] = 0.5
    assert epsilon_greedy(q, mask, u, 0.5).tolist() == [[2, 1]]
    u[0, :, 0] = 0.0
    assert epsilon_greedy(q, mask, u, 0.0).tolist() == [[2, 1]]


def test_greedy_agents_never_explore() -> None:
    q = np.zeros((2, 3, 2))
    q[..., 1] = 1.0  # everybody's best action is 1
    mask = np.ones((2, 3, 2), bool)
    u = np.zeros((2, 3, 3))
    u[..., 1] = 0.9  # exploring picks action 0
    assert epsilon_greedy(q, mask, u, 1.0).tolist() == [[0, 0, 0]] * 2
    assert epsilon_greedy(q, mask, u, 1.0, [1]).tolist() == [[0, 1, 0]] * 2
    assert epsilon_greedy(q, mask, u, 1.0, (0, 2)).tolist() == [[1, 0, 1]] * 2


def _softmax(q_K: np.ndarray, level: float) -> np.ndarray:
    e_K = np.exp((q_K - q_K.max()) / level)
    return e_K / e_K.sum()


@pytest.mark.parametrize("level", [0.05, 0.5, 2.0])
def test_boltzmann_samples_the_softmax_of_the_allowed_q_values(level: float) -> None:
    """100,000 draws of one agent: each allowed action's share is its softmax probability
    (within 5 standard errors); the refused action is never taken."""
    q_K = np.array([0.3, 0.25, 0.0, 2.0])
    mask_K = np.array([True, True, True, False])
    n = 100_000
    u_N1K1 = np.random.default_rng(0).random((n, 1, 5))
    q_N1K = np.broadcast_to(q_K, (n, 1, 4))
    mask_N1K = np.broadcast_to(mask_K, (n, 1, 4))
    action_N = boltzmann(q_N1K, mask_N1K, u_N1K1, level)[:, 0]
    share_K = np.bincount(action_N, minlength=4) / n
    p_K = np.append(_softmax(q_K[:3], level), 0.0)
    assert np.all(np.abs(share_K - p_K) <= 5 * np.sqrt(p_K * (1 - p_K) / n) + 1e-12), share_K


def test_boltzmann_is_greedy_at_level_zero_in_tests_and_for_greedy_agents() -> None:
    q = np.array([[[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]])
    mask = np.ones((1, 3, 2), bool)
    u = np.full((1, 3, 3), 0.5)
    u[..., 1] = 0.999999  # its noise is far the larger: a sample at level 1 takes action 0
    assert boltzmann(q, mask, u, 1.0).tolist() == [[0, 0, 0]]
    assert boltzmann(q, mask, u, 1.0, [1]).tolist() == [[0, 1, 0]]
    assert boltzmann(q, mask, u, 0.0).tolist() == [[1, 1, 1]]
    assert boltzmann(q, mask, None, 1.0).tolist() == [[1, 1, 1]]


def test_the_registry_holds_both_and_names_the_known_ones() -> None:
    assert EXPLORATIONS.get("boltzmann") is boltzmann
    assert EXPLORATIONS.get("epsilon_greedy") is epsilon_greedy
    with pytest.raises(ValueError, match=r"unknown exploration 'softmax' \(known: boltzmann,"):
        EXPLORATIONS.get("softmax")


ARGS = ["train", "--env", "switch", "--graph", "b", "--episodes", "20", "--no-progress"]
ARGS += ["--set", "network.hidden=16,16", "--workers", "1"]


def test_the_run_acts_through_the_configured_strategy(tmp_path) -> None:
    """Same seed and uniforms, other behaviour policy: other training episodes; the
    strategy is recorded in config.json."""
    runs = {}
    for kind in ("epsilon_greedy", "boltzmann"):
        out = tmp_path / kind
        assert main([*ARGS, "--set", f"exploration.kind={kind}", "--out", str(out)]) == 0
        runs[kind] = (out / "metrics_seed0.csv").read_text()
        assert json.loads((out / "config.json").read_text())["exploration"]["kind"] == kind
    assert runs["epsilon_greedy"] != runs["boltzmann"]


def test_an_unknown_strategy_is_one_line(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main([*ARGS, "--set", "exploration.kind=softmax", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("relnet: error: unknown exploration 'softmax' (known: boltzmann,"), err
    assert len(err.strip().splitlines()) == 1
    assert not (out / "summary.json").exists()
