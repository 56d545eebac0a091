"""``relnet design`` on every paper experiment: designed weights beside the paper's graph.

For each experiment, the wanted outcome is the solver's optimum under the experiment's own
graph (every agent's exact return; the outcome the reproduction judges seeds against).
``relnet_marl.design`` then finds the weights with the largest margin for it, and both
weightings are assessed against the same policies the solver reported: the distance to
the nearest weights where another outcome becomes optimal (in the plane ``sum c = A``,
the paper's graph scaled onto it), the radius design maximises (that distance, or to a
zero weight if nearer) and the team-value margin over the best other policy.
A graph at the edge of its region is one a learner's small errors can push across.

    python benchmarks/design_paper.py                 # writes results/design/
    python benchmarks/design_paper.py --ids switch3-g
    python benchmarks/design_paper.py --verified      # results/design/verified/verified.md
    python benchmarks/design_paper.py --equilibria runs/rep   # the paper's graphs' misses
    python benchmarks/design_paper.py --ids switch4-vdn --curves runs/rep runs/designs

``--verified`` tabulates the designed graphs trained so far (``relnet design --experiment
ID --verify --seeds 10``, its design.json and run summary copied into
``results/design/verified/ID.json`` and ``ID_summary.json``) beside the paper's graph's
share in ``results/paper``, each with its radius. ``--equilibria DIR`` reads a finished
``relnet reproduce --out DIR`` (its checkpoints) and records, for the paper's graphs, which
seeds miss their optimum at an equilibrium of the team game (no agent's exact best
response to the others gains: ``relnet eval --best-response``), as ``design --verify``
records for the designed ones; the table counts them beside each share. A design away
from those traps (``relnet design --experiment ID --avoid DIR/runs/ID --verify --seeds
10``, its design.json and summary as ``results/design/avoid/ID.json`` and
``ID_summary.json``) gets a column of its own, and so does a design in the want's order
(``relnet design --experiment ID --ranked --verify --seeds 10``, as
``results/design/ranked/ID.json`` and ``ID_summary.json``). ``--curves REP DESIGN_RUNS``
draws, test by test, the share of each weighting's seeds at the want
(``results/design/curves/ID.png`` and ``.json``): the reproduction's run, and
``DESIGN_RUNS/ID``, ``ID-avoid`` and ``ID-ranked``, each a ``relnet design --verify --out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from relnet_envs.solver import enumerate_states, solve
from relnet_marl import design
from relnet_marl.envs import make_core, resolve_config
from relnet_marl.experiments import EXPERIMENTS
from relnet_marl.graphs import graph_for

ROOT = Path(__file__).resolve().parents[1]


def assess(exp_id: str, models: dict) -> dict:
    """The design for one experiment's wanted outcome, and its paper graph's margins."""
    config = resolve_config(EXPERIMENTS[exp_id].config(seeds=(0,)))
    world = json.dumps([config.env.name, config.env.kwargs], sort_keys=True)
    if world not in models:
        models[world] = enumerate_states(make_core(config.env))
    model, gamma = models[world], config.learner.gamma
    agents = tuple(model.core.agents)
    paper_A = graph_for(config.reward.graph, agents).for_agents(agents).weights()
    outcomes = solve(model, paper_A.tolist(), gamma=gamma).outcomes
    row = {"id": exp_id, "graph": config.reward.graph, "gamma": gamma, "agents": list(agents)}
    if len(outcomes) != 1:
        return row | {"skipped": f"{len(outcomes)} tied optima under the paper's graph"}
    want = design.exactly(outcomes[0])
    policies = design.Policies(agents, want)
    start = time.perf_counter()
    result = design.design(model, want, gamma, policies=policies, name=f"{exp_id}-designed")
    seconds = time.perf_counter() - start
    paper_c = paper_A * len(agents) / paper_A.sum()
    policies.add(model, paper_c, gamma)
    designed_c = np.array(list(result.weights.values()))
    return row | {
        "want": str(want),
        "paper": {
            "weights": dict(zip(agents, np.round(paper_c, 4).tolist(), strict=True)),
            "radius": design._finite(policies.radius(paper_c)),
            "boundary": design._finite(policies.boundary_distance(paper_c)),
            "value_margin": design._finite(policies.value_margin(paper_c)),
        },
        "designed": {
            "weights": result.weights,
            "radius": design._finite(policies.radius(designed_c)),
            "boundary": design._finite(policies.boundary_distance(designed_c)),
            "value_margin": design._finite(policies.value_margin(designed_c)),
            "graph": result.graph.to_dict(),
        },
        "solves": policies.solves,
        "seconds": round(seconds, 1),
    }


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def markdown(rows: list[dict]) -> str:
    lines = [
        "| experiment | wanted outcome | paper's weights (radius, boundary, value margin) |"
        " designed weights (radius, boundary, value margin) |",
        "|---|---|---|---|",
    ]
    for r in rows:
        if "skipped" in r:
            lines.append(f"| {r['id']} | {r['skipped']} | | |")
            continue
        cells = []
        for side in ("paper", "designed"):
            w = " / ".join(f"{v:.3g}" for v in r[side]["weights"].values())
            m = r[side]
            cells.append(
                f"{w} ({_fmt(m['radius'])}, {_fmt(m['boundary'])}, {_fmt(m['value_margin'])})"
            )
        lines.append(f"| {r['id']} | {r['want']} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def _margins(weighting: dict) -> str:
    return f"{_fmt(weighting['radius'])}, {_fmt(weighting['value_margin'])}"


EQUILIBRIA = "paper_equilibria.json"
"""Under ``results/design/verified/``: ``--equilibria``'s record of the paper's graphs."""


def paper_equilibria(reproduction: Path) -> dict[str, dict]:
    """Per experiment of a finished reproduction: each seed at its optimum (as the report
    judges it), and at an equilibrium of its team game."""
    from relnet_marl import best_response
    from relnet_marl.report import at_optimum, load_summary, optimal_outcomes
    from relnet_marl.run.directory import RunDir
    from relnet_marl.run.session import load_trainers

    cache: dict = {}
    found = {}
    for exp_id, exp in EXPERIMENTS.items():
        run_dir = reproduction / "runs" / exp_id
        if not (run_dir / RunDir.SUMMARY).exists():
            continue
        trainers = load_trainers(run_dir)
        if any(best_response.unsupported(t) for t in trainers):
            continue  # recurrent or clocked policies: no best responses
        responses = best_response.of_trainers(trainers)
        final = load_summary(run_dir)["final"]
        hits = at_optimum(
            exp, {a: v["per_seed"] for a, v in final.items()}, optimal_outcomes(exp, cache)
        )
        found[exp_id] = {
            "seeds": [r.seed for r in responses],
            "holds_per_seed": hits.tolist(),
            "equilibrium_per_seed": [r.equilibrium for r in responses],
            "gains_per_seed": [{a: round(g, 6) for a, g in r.gains.items()} for r in responses],
        }
        print(f"{exp_id}: {sum(hits)} of {len(hits)} at the optimum{misses(found[exp_id])}")
    return found


def _variant(path: Path) -> str:
    """A variant design's trained share (``--avoid``: and the traps it was made to free)."""
    if not path.exists():
        return "-"
    record = json.loads(path.read_text())
    v = record["verified"]
    freed = f"; {record['escaped']} of {record['traps']} traps freed" if "traps" in record else ""
    return f"{v['holds']} of {v['seeds']} ({_margins(record)}{freed}){misses(v)}"


def misses(share: dict) -> str:
    """``k of m misses at an equilibrium`` ("" when every seed holds or it was not asked)."""
    at = design.misses_at_equilibrium(share)
    return f"; misses at an equilibrium: {sum(at)} of {len(at)}" if at else ""


def verified_markdown(design_dir: Path, paper_results: Path) -> str:
    """The trained designs beside the paper's graphs: seeds at the wanted outcome."""
    margins = {r["id"]: r for r in json.loads((design_dir / "designs.json").read_text())}
    paper = {e["id"]: e for e in json.loads(paper_results.read_text())["experiments"]}
    equilibria_path = design_dir / "verified" / EQUILIBRIA
    equilibria = json.loads(equilibria_path.read_text()) if equilibria_path.exists() else {}
    lines = [
        "| experiment | wanted outcome | episodes | paper's graph: seeds at it (radius, value"
        " margin) | designed graph: seeds at it (radius, value margin) | designed away from"
        " the paper's graph's traps (`--avoid`): seeds at it (radius, value margin) | designed"
        " in the want's order (`--ranked`): seeds at it (radius, value margin) |",
        "|---|---|---|---|---|---|---|",
    ]
    for exp_id in EXPERIMENTS:
        path = design_dir / "verified" / f"{exp_id}.json"
        if not path.exists():
            continue
        ours = json.loads(path.read_text())
        summary = json.loads((design_dir / "verified" / f"{exp_id}_summary.json").read_text())
        theirs, m = paper[exp_id], margins[exp_id]
        share = round(theirs["success_rate"] * len(theirs["seeds"]))
        v = ours["verified"]
        lines.append(
            f"| {exp_id} | {ours['want']} | {summary['episodes']} "
            f"| {share} of {len(theirs['seeds'])} ({_margins(m['paper'])})"
            f"{misses(equilibria.get(exp_id, {}))} "
            f"| {v['holds']} of {v['seeds']} ({_margins(m['designed'])}){misses(v)} "
            f"| {_variant(design_dir / 'avoid' / f'{exp_id}.json')} "
            f"| {_variant(design_dir / 'ranked' / f'{exp_id}.json')} |"
        )
    return "\n".join(lines) + "\n"


def share_curves(exp_id: str, runs: dict[str, Path], path: Path) -> dict[str, list]:
    """Per weighting, the share of its seeds whose greedy test meets the want, test by test
    (how fast and how far each graph's seeds reach it), drawn into ``path``."""
    from relnet_marl.figures import pyplot, save_figure
    from relnet_marl.run.metrics import read_metrics

    record = json.loads((ROOT / "results" / "design" / "verified" / f"{exp_id}.json").read_text())
    agents = record["agents"]
    want = design.parse_want(record["want"].split(", "), None, agents)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    curves = {}
    for label, run in runs.items():
        metrics = [read_metrics(f, agents) for f in sorted(run.glob("metrics_seed*.csv"))]
        holds_ST = np.array(
            [
                [want.holds(dict(zip(agents, t_A, strict=True))) for t_A in m.test_TA]
                for m in metrics
            ]
        )
        episodes = metrics[0].test_episodes_T.tolist()
        share_T = holds_ST.mean(0)
        curves[label] = [episodes, share_T.round(3).tolist()]
        ax.plot(episodes, share_T, label=f"{label} ({len(metrics)} seeds)")
    ax.set_xlabel("training episode")
    ax.set_ylabel("share of seeds at the want")
    ax.set_title(f"{exp_id}: greedy tests at {want}", fontsize=9)
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    return curves


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ids", nargs="*", default=list(EXPERIMENTS), choices=list(EXPERIMENTS))
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "design")
    parser.add_argument("--verified", action="store_true", help="tabulate the trained designs")
    parser.add_argument(
        "--equilibria", type=Path, metavar="DIR", help="a finished reproduction's misses"
    )
    parser.add_argument(
        "--curves",
        type=Path,
        nargs=2,
        metavar=("REPRODUCTION", "DESIGN_RUNS"),
        help="the share of seeds at the want over training, per weighting, for --ids",
    )
    args = parser.parse_args()
    if args.curves:
        rep, runs_dir = args.curves
        for exp_id in args.ids:
            # the reproduction's run, and each relnet design --verify --out's under DESIGN_RUNS
            runs = {
                "paper's graph": rep / "runs" / exp_id,
                "designed": runs_dir / exp_id / "run",
                "--avoid": runs_dir / f"{exp_id}-avoid" / "run",
                "--ranked": runs_dir / f"{exp_id}-ranked" / "run",
            }
            runs = {label: run for label, run in runs.items() if run.exists()}
            out = args.out / "curves" / f"{exp_id}.png"
            out.parent.mkdir(parents=True, exist_ok=True)
            found = share_curves(exp_id, runs, out)
            (out.with_suffix(".json")).write_text(json.dumps(found) + "\n")
            print(f"wrote {out}: " + ", ".join(found))
        return
    if args.equilibria:
        found = paper_equilibria(args.equilibria)
        path = args.out / "verified" / EQUILIBRIA
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(found, indent=1) + "\n")
        print(f"wrote {path}")
        return
    if args.verified:
        table = verified_markdown(args.out, ROOT / "results" / "paper" / "results.json")
        (args.out / "verified" / "verified.md").write_text(table)
        print(table)
        return
    models: dict = {}
    rows = []
    for exp_id in args.ids:
        rows.append(assess(exp_id, models))
        print(markdown(rows[-1:]).splitlines()[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "designs.json").write_text(json.dumps(rows, indent=1) + "\n")
    (args.out / "designs.md").write_text(markdown(rows))
    for r in rows:
        if "designed" in r:
            graph = json.dumps(r["designed"]["graph"], indent=2) + "\n"
            (args.out / f"{r['id']}.json").write_text(graph)
    print(markdown(rows))


if __name__ == "__main__":
    main()
