"""Apply one-line bugs by hand and check that the fast tier (or the tests named) fails.

    python scripts/hand_bugs.py            # every bug below
    python scripts/hand_bugs.py 3 5        # only bugs 3 and 5 (numbers from the table)

For each bug: copy ``src/`` to a scratch directory, change the one line there (the work
tree is never touched), run ``python -m pytest -m "not slow" -x -q`` (on the test files a
bug names, else the whole fast tier; a test named as ``file::test`` runs even when it is
slow) with that copy first on ``PYTHONPATH`` (subprocesses
and spawned workers inherit it), and print the first failing test. A bug that the tests
let through is reported as SURVIVED and makes
the exit status 1. docs/mutation.md keeps the table of results.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTEST_ARGS = ["-p", "no:cacheprovider"]

# (what, file under src/, the line as it is, the line with the bug[, the tests that judge it])
BUGS: list[tuple] = [
    (
        "a time-limit truncation treated as termination (rollout)",
        "relnet_marl/rollout.py",
        "ended_SA = terminated_SA\n",
        "ended_SA = terminated_SA | truncated_SA\n",
        ["tests/marl/test_truncation.py"],
    ),
    (
        "the TD target bootstraps after the whole team finished",
        "relnet_marl/learner.py",
        "return reward_SBH + discount * alive_SBH * q_tot_next_SBH",
        "return reward_SBH + discount * q_tot_next_SBH",
    ),
    (
        "replay sampling from slots not yet filled",
        "relnet_marl/replay.py",
        "idx_SN = torch.minimum((u_SN * size_S1).long(), size_S1 - 1)",
        "idx_SN = torch.minimum((u_SN * self.capacity).long(), torch.tensor(self.capacity - 1))",
        ["tests/marl/test_replay.py"],
    ),
    (
        "a Ray task's run directory never lands in the driver's",
        "relnet_marl/workers.py",
        "RunDir(jobs[key][2]).write_files(files)",
        "pass",
        ["tests/marl/test_ray_backend.py"],
    ),
    (
        "a killed worker's run restarts from scratch instead of resuming",
        "relnet_marl/run/session.py",
        "    if run_dir.is_current(config):",
        "    if False:",
        ["tests/cli/test_reproduce.py"],
    ),
    (
        "gradient clipping over the whole population, not per seed (a NaN seed spreads)",
        "relnet_marl/learner.py",
        "scale_S = (max_norm / (sq_S.sqrt() + 1e-6)).clamp(max=1.0)",
        "scale_S = (max_norm / (sq_S.sum().sqrt() + 1e-6)).clamp(max=1.0)",
    ),
    (
        "the CI's t quantile with n instead of n - 1 degrees of freedom",
        "relnet_marl/stats.py",
        "return mean, t_quantile(0.975, n - 1) * math.sqrt(var / n)",
        "return mean, t_quantile(0.975, n) * math.sqrt(var / n)",
    ),
    (
        "ResourceGrid push rule removed: a moving agent can be pushed",
        "relnet_envs/resource_grid/core.py",
        "push = aims & (occupant >= 0) & (act_BA[rows_B, pushed] == NOOP)",
        "push = aims & (occupant >= 0)",
    ),
    (
        "ResourceGrid push rule removed: pushed into an occupied cell",
        "relnet_envs/resource_grid/core.py",
        "ok = push & free",
        "ok = push",
    ),
    (
        "ResourceGrid battery rule: agents without a budget spend too",
        "relnet_envs/resource_grid/core.py",
        "battery = state.battery_BA - (moving_BA & self.limited_A)",
        "battery = state.battery_BA - moving_BA",
    ),
    (
        "ResourceGrid mobility rule removed: vertical-only agents may move left",
        "relnet_envs/resource_grid/core.py",
        "mask[:, :, LEFT] &= ~self.vertical_A",
        "pass",
    ),
    # Issue 28's kinds: schedules one episode off, explicit falsy values replaced.
    (
        "target networks copied one episode late",
        "relnet_marl/schedule.py",
        "return self.target_every is not None and episode % self.target_every == 0",
        "return self.target_every is not None and (episode - 1) % self.target_every == 0",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "an agent frozen one episode early",
        "relnet_marl/trainer.py",
        "if agents := self.schedule.freezes_after(self.episode):",
        "if agents := self.schedule.freezes_after(self.episode + 1):",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "no greedy test after the last episode",
        "relnet_marl/schedule.py",
        "return episode % self.test_every == 0 or episode == self.episodes",
        "return episode % self.test_every == 0",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "checkpoints one episode late",
        "relnet_marl/schedule.py",
        "return episode % self.checkpoint_every == 0 or episode == self.episodes",
        "return episode % self.checkpoint_every == 1 or episode == self.episodes",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "epsilon annealed over one episode more",
        "relnet_marl/schedule.py",
        "1.0, episode / self.anneal_span",
        "1.0, episode / (self.anneal_span + 1)",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "an explicit falsy setting replaced by the measured default",
        "relnet_marl/envs.py",
        "if getattr(getattr(resolved, section), name) is None:",
        "if not getattr(getattr(resolved, section), name):",
        ["tests/marl/test_config.py"],
    ),
    (
        "an explicit env keyword argument overridden by the entry's default",
        "relnet_marl/envs.py",
        "return {**lookup(config.name).defaults, **config.kwargs}",
        "return {**config.kwargs, **lookup(config.name).defaults}",
        ["tests/marl/test_config.py"],
    ),
    # Issue 24: portable numerics.
    (
        "portable numerics pin MKL's AVX2 branch (AUTO on non-Intel CPUs)",
        "relnet_marl/numerics.py",
        'PORTABLE_ENV = {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "avx2"}',
        'PORTABLE_ENV = {"MKL_CBWR": "AVX2,STRICT", "ATEN_CPU_CAPABILITY": "avx2"}',
        ["tests/marl/test_numerics.py"],
    ),
    (
        "Ray tasks started without the portable variables",
        "relnet_marl/workers.py",
        '{"env_vars": {**(env or {}), **WORKER_ENV}},',
        '{"env_vars": WORKER_ENV},',
        ["tests/marl/test_ray_backend.py"],
    ),
    (
        "the trainer leaves the kernels as they are",
        "relnet_marl/trainer.py",
        "numerics.ensure(config.run.numerics)  # before this trainer's first torch operation",
        "pass",
        ["tests/marl/test_numerics.py"],
    ),
    # Issue 25: the field's benchmarks (and issue 28's orderings at scale).
    (
        "worker groups merged in text order ('10' before '2')",
        "relnet_marl/run/directory.py",
        "return [RunDir(p) for p in sorted(numbered, key=lambda p: int(p.name))]",
        "return [RunDir(p) for p in sorted(numbered)]",
        [
            "tests/marl/test_workers.py::test_eleven_groups_of_seeds_out_of_order_merge_to_one_process_bytes"
        ],
    ),
    (
        "a Gymnasium env's step limit read one step late (a termination)",
        "relnet_envs/gymma.py",
        "if self.max_steps is not None and self._t >= self.max_steps:",
        "if self.max_steps is not None and self._t > self.max_steps:",
        ["tests/envs/test_gymma.py"],
    ),
    (
        "a Gymnasium env reset without rebuilding it (lbforaging's history leaks in)",
        "relnet_envs/gymma.py",
        "if seed is not None and not fresh:  # a new env: the episode depends on the seed alone",
        "if False:",
        ["tests/envs/test_gymma.py"],
    ),
    (
        "soft target updates move the online networks towards the targets",
        "relnet_marl/learner.py",
        "torch._foreach_lerp_(target, online, tau)",
        "torch._foreach_lerp_(online, target, tau)",
        ["tests/marl/test_learner.py"],
    ),
    (
        "the reward scale counts the rewards of finished agents",
        "relnet_marl/learner.py",
        "reward_STA = torch.where(alive_STA, reward_STA.double(), 0.0)",
        "reward_STA = reward_STA.double()",
        ["tests/marl/test_learner.py"],
    ),
    (
        "still rising judged against the first fifth of the tests",
        "relnet_marl/stats.py",
        "before = [math.fsum(c[n_tests - 2 * k : n_tests - k]) / k for c in curve_ST]",
        "before = [math.fsum(c[:k]) / k for c in curve_ST]",
        ["tests/marl/test_stats.py"],
    ),
    (
        "an env without a registry entry trains with the paper's settings",
        "relnet_marl/envs.py",
        "return EnvEntry(make=make, tuned=(GENERIC,))",
        "return EnvEntry(make=make)",
        ["tests/marl/test_learner.py"],
    ),
    # Issue 28: resume of every stream and every piece of state.
    (
        "the greedy tests' stream left out of the checkpoint",
        "relnet_marl/streams.py",
        'return {"explore": self.explore, "env": self.env, "test": self.test}',
        'return {"explore": self.explore, "env": self.env}',
        ["tests/marl/test_resume_streams.py"],
    ),
    (
        "a restored trainer trains on the moment tensors of the state it was given",
        "relnet_marl/learner.py",
        'self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))',
        'self.optimizer.load_state_dict(state["optimizer"])',
        ["tests/marl/test_resume_streams.py"],
    ),
    (
        "design's distance to a zero weight measured without the plane's slant",
        "relnet_marl/design.py",
        "    face = math.sqrt(1.0 - 1.0 / A)  # the distance to the face c_j = 0 is c_j / face",
        "    face = 1.0",
        ["tests/marl/test_design.py"],
    ),
    (
        "the solver's discounted returns discounted one step too many",
        "relnet_envs/solver.py",
        "round(x + gamma**t * r, _DECIMALS + 3)",
        "round(x + gamma ** (t + 1) * r, _DECIMALS + 3)",
        ["tests/envs/test_solver.py"],
    ),
    (
        "a resolved config handed on as the caller's own object, not a copy",
        "relnet_marl/envs.py",
        "        return copy.deepcopy(config)",
        "        return config",
        ["tests/marl/test_config.py"],
    ),
    (
        "a second freeze forgets the agents frozen before",
        "relnet_marl/learner.py",
        "        self.agents = sorted({*self.agents, *agents})",
        "        self.agents = sorted(agents)",
        ["tests/marl/test_trainer.py", "tests/marl/test_components.py"],
    ),
    (
        "an n-step window not cut where a time limit cut an agent off",
        "relnet_marl/returns.py",
        "ends_XT = torch.cat([cut_off_XT | last_XT, torch.ones(X, n, dtype=torch.bool)], dim=1)",
        "ends_XT = torch.cat([last_XT, torch.ones(X, n, dtype=torch.bool)], dim=1)",
        ["tests/marl/test_n_step.py", "tests/marl/test_sequence_loss.py"],
    ),
    (
        "an n-step target bootstraps one discount short",
        "relnet_marl/learner.py",
        "discount = (gamma ** steps_SB.double()).float().unsqueeze(2)",
        "discount = (gamma ** (steps_SB.double() - 1)).float().unsqueeze(2)",
        ["tests/marl/test_n_step.py", "tests/marl/test_sequence_loss.py"],
    ),
    (
        "an n-step target bootstraps from the window's last state, not the one after it",
        "relnet_marl/returns.py",
        'return fields | {f"next_{name}": at_offset(episode[name], steps_XT) for name in seen}',
        'return fields | {f"next_{name}": at_offset(episode[name], steps_XT - 1) for name in seen}',
        ["tests/marl/test_n_step.py", "tests/marl/test_sequence_loss.py"],
    ),
    (
        "every member of a population with per-seed graphs valued by the first's graph",
        "relnet_marl/aggregators.py",
        "        rows = [agg(reward_SBA[s : s + 1]) for s, agg in enumerate(self.per_seed)]",
        "        rows = [self.per_seed[0](reward_SBA[s : s + 1])"
        " for s in range(len(self.per_seed))]",
        ["tests/marl/test_seed_graphs.py"],
    ),
    (
        "a per-seed graph looked up by the member's position instead of its seed",
        "relnet_marl/trainer.py",
        "            [self.seed_graphs.get(seed, self.graph) for seed in self.seeds],",
        "            [self.seed_graphs.get(s, self.graph) for s in range(len(self.seeds))],",
        ["tests/marl/test_seed_graphs.py"],
    ),
    (
        "Ray tasks left at Ray's worker niceness (15), starved beside any busy process",
        "relnet_marl/workers.py",
        '                runtime_env={"env_vars": {**(env or {}), **WORKER_ENV}},',
        '                runtime_env={"env_vars": {**(env or {})}},',
        ["tests/marl/test_ray_backend.py::test_ray_tasks_train_at_the_drivers_priority"],
    ),
    (
        "an episode replay restored without its episodes' lengths (GRU agents' resume)",
        "relnet_marl/replay.py",
        '        self.length_SC[:, :size] = state["length_SC"]',
        "        pass",
        [
            "tests/marl/test_reliability.py::"
            "test_interrupt_at_each_point_of_the_checkpoint_cycle_resumes_exactly[gru]"
        ],
    ),
    (
        "Boltzmann exploration multiplies by its temperature instead of dividing",
        "relnet_marl/exploration.py",
        "np.where(mask_SAK, q_SAK / level + gumbel_SAK, -np.inf)",
        "np.where(mask_SAK, q_SAK * level + gumbel_SAK, -np.inf)",
        ["tests/marl/test_exploration.py"],
    ),
    (
        "the trainer acts epsilon-greedily whatever exploration.kind says",
        "relnet_marl/trainer.py",
        "Collector(env, net, S, explore, config.learner.truncation_terminal)",
        "Collector(env, net, S, truncation_terminal=config.learner.truncation_terminal)",
        ["tests/marl/test_exploration.py"],
    ),
    # Issue 28: the second audit's survivors.
    (
        "a resumed run's TensorBoard drops its checkpoint's own episode",
        "relnet_marl/run/logger.py",
        "purge = episode + 1 if resume_at is not None else None",
        "purge = episode if resume_at is not None else None",
        ["tests/marl/test_trainer.py::test_a_resumed_run_logs_each_episode_to_tensorboard_once"],
    ),
    (
        "a resumed QMIX run starts from freshly initialised mixer weights",
        "relnet_marl/learner.py",
        '        self.mixer.load_state_dict(state["mixer"])',
        "        pass",
        ["tests/marl/test_resume_streams.py"],
    ),
    (
        "a resumed QMIX run starts from a freshly initialised target mixer",
        "relnet_marl/learner.py",
        '        self.target_mixer.load_state_dict(state["target_mixer"])',
        "        pass",
        ["tests/marl/test_resume_streams.py"],
    ),
    (
        "a resumed run forgets its failed seeds",
        "relnet_marl/trainer.py",
        '        self.failed = {int(k): v for k, v in state["failed"].items()}',
        "        self.failed = {}",
        ["tests/marl/test_resume_streams.py"],
    ),
    (
        "a seed whose final return is exactly 0.0 left out of the mean as if it had failed",
        "relnet_marl/run/summary.py",
        "kept = [v for v in per_seed if v is not None]",
        "kept = [v for v in per_seed if v]",
        ["tests/marl/test_workers.py::test_splits_and_merges_keep_the_configs_order_and_zeros"],
    ),
    (
        "seeds sorted before the worker split",
        "relnet_marl/workers.py",
        "np.array_split(list(seeds), workers)",
        "np.array_split(sorted(seeds), workers)",
        ["tests/marl/test_workers.py::test_splits_and_merges_keep_the_configs_order_and_zeros"],
    ),
    (
        "a merged summary's failed seeds sorted as text ('10' before '2')",
        "relnet_marl/run/summary.py",
        "sorted(failed.items(), key=lambda kv: int(kv[0]))",
        "sorted(failed.items())",
        ["tests/marl/test_workers.py::test_splits_and_merges_keep_the_configs_order_and_zeros"],
    ),
    (
        "per-seed weights listed in the order they were set, not the population's",
        "relnet_marl/run/summary.py",
        "        for seed in seeds\n",
        "        for seed in seed_graphs\n",
        ["tests/marl/test_seed_graphs.py"],
    ),
    (
        "an old config's explicit false dropped as if unset",
        "relnet_marl/config.py",
        "k: v for k, v in legacy.items() if v is not None and (accepted is None or k in accepted)",
        "k: v for k, v in legacy.items() if v and (accepted is None or k in accepted)",
        ["tests/marl/test_config.py::test_an_old_config_keeps_its_explicit_false"],
    ),
    (
        "a local job given up after MAX_RETRIES - 1 reruns instead of MAX_RETRIES",
        "relnet_marl/workers.py",
        "                    if retries[key] > MAX_RETRIES:",
        "                    if retries[key] >= MAX_RETRIES:",
        [
            "tests/marl/test_workers.py::"
            "test_a_job_is_rerun_after_each_of_max_retries_deaths_and_given_up_after_one_more"
        ],
    ),
    (
        "--train-every's trained grid starts at each axis's second value, not its first",
        "relnet_marl/sweep.py",
        "kept = [range(0, n, every) for n in shape]",
        "kept = [range(every - 1, n, every) for n in shape]",
        [
            "tests/cli/test_sweep.py::test_train_every_trains_a_coarser_grid_under_the_full_solver_map"
        ],
    ),
    (
        "a sweep's --set overrides never reach its trained runs",
        "relnet_marl/cli.py",
        "    _apply_sets(config, args.set)\n    resolved =",
        "    resolved =",
        [
            "tests/cli/test_sweep.py::test_train_every_trains_a_coarser_grid_under_the_full_solver_map"
        ],
    ),
    (
        "the cannot-hold note printed by every run of a process, not once",
        "relnet_marl/numerics.py",
        "@functools.cache  # once per process\n",
        "",
        [
            "tests/marl/test_numerics.py::"
            "test_where_portable_cannot_hold_one_note_says_why_and_what_still_holds"
        ],
    ),
    (
        "run.threads ignored: every run on one torch thread",
        "relnet_marl/trainer.py",
        "torch.set_num_threads(config.run.threads)",
        "torch.set_num_threads(1)",
        [
            "tests/marl/test_config.py::test_explicit_falsy_values_reach_config_json_and_change_the_run"
        ],
    ),
    (
        "a split run's merged summary lists its agents by name, not in the env's order",
        "relnet_marl/run/summary.py",
        '    agents = list(summaries[0]["final"])',
        '    agents = sorted(summaries[0]["final"])',
        ["tests/marl/test_workers.py::test_a_merged_summary_lists_agents_in_the_envs_order"],
    ),
    (
        "a run split over workers never warns that its return was still rising",
        "relnet_marl/cli.py",
        '        _warn_if_rising(out, list(summary["final"]))\n',
        "",
        ["tests/marl/test_stats.py::test_relnet_train_prints_the_warning_for_its_run"],
    ),
    (
        "a merged population's members initialised from their member ids, not their streams",
        "relnet_marl/trainer.py",
        "init = seed_generators(self.stream_seeds, INIT)",
        "init = seed_generators(self.seeds, INIT)",
        ["tests/marl/test_merge.py::test_each_member_of_a_merged_population_is_its_separate_run"],
    ),
    (
        "a split checkpoint's Adam moments cut by rows of seeds x agents, not by seeds",
        "relnet_marl/networks.py",
        "view.view(self.n_seeds, -1)[list(members)].reshape(-1)",
        "view[list(members)].reshape(-1)",
        ["tests/marl/test_merge.py::test_each_member_of_a_merged_population_is_its_separate_run"],
    ),
    (
        "runs grouped for merging by their whole config, graph included (nothing merges)",
        "relnet_marl/merge.py",
        '    del resolved["reward"]["graph"]\n',
        "",
        ["tests/marl/test_merge.py::test_only_runs_that_differ_in_their_graph_alone_are_merged"],
    ),
    (
        "one experiment's unwritable run directory fails its whole merged population",
        "relnet_marl/merge.py",
        "        except OSError as exc:",
        "        except FileNotFoundError as exc:",
        ["tests/cli/test_reproduce.py::test_a_failing_experiment_does_not_stop_the_others"],
    ),
    (
        "a freeze before any training (`agent@0`, a fixed initial policy) refused",
        "relnet_marl/schedule.py",
        "if not 0 <= int(at) < episodes:",
        "if not 0 < int(at) < episodes:",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "a freeze after the last episode accepted (it never happens)",
        "relnet_marl/schedule.py",
        "if not 0 <= int(at) < episodes:",
        "if not 0 <= int(at) <= episodes:",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "an anneal shorter than one episode stretched over two",
        "relnet_marl/schedule.py",
        "anneal_span=max(1.0, exp.anneal_fraction * run.episodes),",
        "anneal_span=max(2.0, exp.anneal_fraction * run.episodes),",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "evaluations draw the greedy tests' stream (their episodes start alike)",
        "relnet_marl/streams.py",
        "INIT, EXPLORE, ENV, TEST, EVAL = 0, 1, 2, 3, 4",
        "INIT, EXPLORE, ENV, TEST, EVAL = 0, 1, 2, 3, 3",
        ["tests/marl/test_streams.py"],
    ),
    (
        "zero torch threads accepted (a bound checked one off)",
        "relnet_marl/config.py",
        "(run.threads > 0, ",
        "(run.threads >= 0, ",
        ["tests/marl/test_config.py"],
    ),
    (
        "`--set run.tensorboard=1` read as false",
        "relnet_marl/config.py",
        'return value.lower() in ("true", "1", "yes")',
        'return value.lower() in ("true", "yes")',
        ["tests/marl/test_config.py"],
    ),
    (
        "an env's first applicable budget row wins instead of its last (Switch-2 trains 10,000)",
        "relnet_marl/envs.py",
        "return rows[-1] if rows else GENERIC_EPISODES",
        "return rows[0] if rows else GENERIC_EPISODES",
        ["tests/marl/test_config.py"],
    ),
    (
        "an anneal longer than a short budget left uncapped (refused as a fraction over 1)",
        "relnet_marl/envs.py",
        "fraction = min(1.0, row.anneal_episodes / episodes)",
        "fraction = min(2.0, row.anneal_episodes / episodes)",
        ["tests/marl/test_config.py"],
    ),
    (
        "centred rewards divided by their root mean square, not their deviation",
        "relnet_marl/learner.py",
        "moment_S = (moment_S - mean_S.square()).clamp(min=0.0)",
        "moment_S = moment_S.clamp(min=0.0)",
        ["tests/marl/test_learner.py"],
    ),
    (
        "truncations stored as finishes, but the horizon's cut still bootstraps",
        "relnet_marl/rollout.py",
        "ended_SA = ended_SA | truncated_SA | (t + 1 == T)",
        "ended_SA = ended_SA | truncated_SA",
        ["tests/marl/test_rollout.py"],
    ),
    (
        "env.max_steps silently ignored by the built-in worlds",
        "relnet_marl/envs.py",
        "if config.max_steps is None or name is None:",
        "if config.max_steps is None or name is not None:",
        ["tests/marl/test_truncation.py", "tests/marl/test_config.py"],
    ),
    (
        "a split run's merged summary gives every seed the steps of the first group's",
        "relnet_marl/run/summary.py",
        'merged["env_steps"] = [n for s in summaries for n in s["env_steps"]]',
        'merged["env_steps"] = summaries[0]["env_steps"]',
        ["tests/marl/test_workers.py", "tests/marl/test_summary.py"],
    ),
    (
        "a merged population's member checkpoint holds the whole population's step counts",
        "relnet_marl/trainer.py",
        "rows = range(len(self.seeds)) if members is None else members",
        "rows = range(len(self.seeds))",
        ["tests/marl/test_merge.py"],
    ),
    (
        "the team aggregator gives each agent its own reward (EPyMARL's IQL on its own)",
        "relnet_marl/aggregators.py",
        "return reward_SBA.sum(-1, keepdim=True).expand(reward_SBA.shape).contiguous()",
        "return reward_SBA",
        ["tests/marl/test_components.py"],
    ),
    (
        "the generic anneal's cap read against the default budget, not the run's",
        "relnet_marl/envs.py",
        "fraction, row.anneal_at_most / episodes",
        "fraction, row.anneal_at_most / GENERIC_EPISODES",
        ["tests/marl/test_config.py"],
    ),
    # Issue 28: the fast tier's workers fork from a server instead of being spawned.
    (
        "a forked worker keeps the fork server's environment, not its driver's of the moment",
        "relnet_marl/workers.py",
        "    os.environ.update(environ)\n",
        "    os.environ.update(os.environ)\n",
        ["tests/marl/test_workers.py"],
    ),
    (
        "a local worker does not watch its driver (a killed driver's workers train on)",
        "relnet_marl/workers.py",
        "    if driver is not None:\n",
        "    if False:\n",
        ["tests/marl/test_workers.py::test_a_killed_driver_takes_its_idle_workers_down_too"],
    ),
    (
        "a forked worker writes to the fork server's stderr, not its driver's of the moment",
        "relnet_marl/workers.py",
        "fds = (_DriverFd(1), _DriverFd(2)) if forked else (None, None)",
        "fds = (None, None)",
        ["tests/marl/test_workers.py"],
    ),
    (
        "a process forked from a driver uses the fork server it inherited (not its child)",
        "relnet_marl/workers.py",
        "    if not linux or _fork_server_owner[0] != os.getpid():\n",
        "    if not linux:\n",
        ["tests/marl/test_workers.py::test_a_process_forked_from_a_driver_still_runs_jobs"],
    ),
    (
        "the fork server starts on its own path, not the driver's: another copy of relnet",
        "relnet_marl/workers.py",
        "    _ensure_fork_server(sys.path)\n",
        "    _ensure_fork_server(sys.path[1:])\n",
        ["tests/marl/test_workers.py::test_workers_run_the_drivers_copy_of_relnet"],
    ),
    (
        "a split run resumed with another config does not check it",
        "relnet_marl/workers.py",
        "        run.check_same_run(config)\n",
        "        pass\n",
        [
            "tests/marl/test_workers.py"
            "::test_a_split_run_refuses_a_taken_directory_and_another_config_untouched"
        ],
    ),
    (
        "merged runs' members are shifted by the number of seeds, not past the largest",
        "relnet_marl/merge.py",
        "    stride = max(seeds) + 1\n",
        "    stride = len(seeds)\n",
        ["tests/marl/test_merge.py::test_members_of_seeds_given_as_a_list_never_collide"],
    ),
    (
        "an infinite loss does not fail its seed (only NaN does)",
        "relnet_marl/trainer.py",
        "        for s in torch.nonzero(~torch.isfinite(loss_S)).flatten().tolist():\n",
        "        for s in torch.nonzero(torch.isnan(loss_S)).flatten().tolist():\n",
        ["tests/marl/test_reliability.py::test_an_infinite_loss_fails_its_seed_as_a_nan_does"],
    ),
    (
        "seeds given out of order are trained in sorted order",
        "relnet_marl/trainer.py",
        "        self.seeds = list(config.run.seeds)\n",
        "        self.seeds = sorted(config.run.seeds)\n",
        [
            "tests/marl/test_trainer.py"
            "::test_seeds_out_of_order_keep_the_configs_order_each_with_its_own_numbers"
        ],
    ),
    (
        "a greedy test plays one episode whatever run.test_episodes says",
        "relnet_marl/trainer.py",
        "        n = episodes or self.config.run.test_episodes or 1\n",
        "        n = episodes or 1\n",
        ["tests/marl/test_trainer.py::test_a_greedy_test_plays_run_test_episodes_episodes"],
    ),
    (
        "a figure is written in place, not via a temporary file fsync'd and renamed",
        "relnet_marl/figures.py",
        "    write_atomic(path, png.getvalue())\n",
        "    path.write_bytes(png.getvalue())\n",
        ["tests/marl/test_reliability.py::test_a_figure_is_on_disk_before_it_replaces_the_old_one"],
    ),
    (
        "a resumed run's cost starts again from nothing, the earlier sittings' dropped",
        "relnet_marl/run/logger.py",
        '        self._cost: Cost = cost or {"cpu_s": 0.0, "wall_s": 0.0, "from": episode}\n',
        '        self._cost = {"cpu_s": 0.0, "wall_s": 0.0, "from": episode}\n',
        [
            "tests/marl/test_run_directory.py"
            "::test_a_runs_cost_adds_up_over_the_sittings_that_trained_it"
        ],
    ),
    (
        "a finished job of an older relnet, opened again, replaces its count with nothing",
        "relnet_marl/reproduce.py",
        '        if job["episodes"] > 0 or key not in self.data["jobs"]:\n',
        "        if True:\n",
        [
            "tests/cli/test_reproduce.py"
            "::test_timing_counts_a_jobs_whole_cost_and_keeps_an_older_relnets_count"
        ],
    ),
    (
        "lbforaging's loads resolved in the order of the players' addresses again",
        "relnet_envs/gymma.py",
        "        _loads_in_player_order(env)\n",
        "",
        ["tests/envs/test_gymma.py"],
    ),
    (
        "the lean LBF lets players that aim at one cell all move",
        "relnet_envs/foraging.py",
        "            if len(movers) == 1:",
        "            if movers:",
        ["tests/envs/test_foraging.py"],
    ),
    (
        "the lean LBF resolves the last loading player's load first",
        "relnet_envs/foraging.py",
        "            first = loading[0]  # player order (lbforaging: a set's, by address)",
        "            first = loading[-1]",
        ["tests/envs/test_foraging.py", "tests/envs/test_gymma.py"],
    ),
    (
        "the lean LBF resets in place with the players where the last episode left them",
        "relnet_envs/foraging.py",
        "                player.position = None\n",
        "",
        ["tests/envs/test_gymma.py"],
    ),
    (
        "a split population's workers draw their members' own streams, not the merged ones",
        "relnet_marl/workers.py",
        "part.run.stream_seeds = _members_of(config.run.stream_seeds, seeds)",
        "part.run.stream_seeds = _members_of({}, seeds)",
        ["tests/marl/test_seed_graphs.py"],
    ),
    (
        "a trained sweep without a solver reads every point's returns from the first seeds",
        "relnet_marl/sweep.py",
        '    rows = [summary["seeds"].index(seed) for seed in seeds]\n',
        "    rows = list(range(len(seeds)))\n",
        ["tests/cli/test_sweep.py"],
    ),
    (
        "a split population's workers train their members on the base graph",
        "relnet_marl/workers.py",
        "part.reward.seed_graphs = _members_of(config.reward.seed_graphs, seeds)",
        "part.reward.seed_graphs = _members_of({}, seeds)",
        ["tests/marl/test_seed_graphs.py"],
    ),
    (
        "the paper's food levels (lbforaging 1.x's) put a coop task's foods one below the sum",
        "relnet_envs/foraging.py",
        "        if self._below_sum and not self.force_coop:",
        "        if self._below_sum:",
        ["tests/envs/test_foraging.py"],
    ),
    (
        "food_levels='1.x' draws lbforaging 2.0.0's levels, and the default 1.x's",
        "relnet_envs/foraging.py",
        'self._below_sum = food_levels == "1.x"',
        'self._below_sum = food_levels != "1.x"',
        ["tests/envs/test_foraging.py"],
    ),
    (
        "a member of a merged population judged under the population's graph, not its own",
        "relnet_marl/best_response.py",
        "    graph = trainer.seed_graphs.get(seed, trainer.graph)",
        "    graph = trainer.graph",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "a team called at an equilibrium when any one agent, not every agent, gains nothing",
        "relnet_marl/best_response.py",
        "        return all(g <= TOLERANCE for g in self.gains.values())",
        "        return any(g <= TOLERANCE for g in self.gains.values())",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "a trap judged by another seed's outcome (its seed read as its place in the run)",
        "relnet_marl/best_response.py",
        '        i = list(summary["seeds"]).index(response.seed)',
        "        i = response.seed",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "a trap's escape read from its least-gaining agent, not its best",
        "relnet_marl/best_response.py",
        "        return max(",
        "        return min(",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "design --avoid ranks weights by radius alone, the traps they free not counted",
        "relnet_marl/design.py",
        "        return sum(e > TOLERANCE for e in escapes), min(escapes), policies.radius(c_A)",
        "        return 0, 0.0, policies.radius(c_A)",
        ["tests/marl/test_design.py"],
    ),
    (
        "design --ranked keeps the weights in the reverse of the want's order",
        "relnet_marl/design.py",
        "tie_RA[r, i], tie_RA[r, j] = 1.0, -1.0",
        "tie_RA[r, i], tie_RA[r, j] = -1.0, 1.0",
        ["tests/marl/test_design.py"],
    ),
    (
        "a plain design ranked as if --ranked were given",
        "relnet_marl/design.py",
        "return self.want.ranking(self.agents) if self.ranked else ()",
        "return self.want.ranking(self.agents)",
        ["tests/marl/test_design.py"],
    ),
    (
        "a want's ranking drops the agents wanted at the same return but the first",
        "relnet_marl/design.py",
        "            for hi in above\n",
        "            for hi in above[:1]\n",
        ["tests/marl/test_design.py"],
    ),
    (
        "relnet eval --best-response's table without its minimum column width (the gains"
        " spill past short agents' names)",
        "relnet_marl/best_response.py",
        "width = max(8, *(len(a) for a in agents))",
        "width = max(*(len(a) for a in agents))",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "an agent's model built from two copies of the start, its transitions counted twice"
        " (a survivor of best_response.py's mutation run)",
        "relnet_marl/best_response.py",
        "frontier = core.encode(core.reset(1))",
        "frontier = core.encode(core.reset(2))",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "an agent's model numbers its states from 1, the start and its first successor one state",
        "relnet_marl/best_response.py",
        "index = {int(frontier[0]): 0}",
        "index = {int(frontier[0]): 1}",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "the others' policy in an agent's model never told which actions are allowed",
        "relnet_marl/best_response.py",
        "act_BA = policy(core.observe(state), mask_BAK)",
        "act_BA = policy(core.observe(state), None)",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "a greedy action may be a forbidden one: the mask ranks forbidden actions first",
        "relnet_marl/best_response.py",
        "q_ABK.transpose(1, 0, 2), -np.inf)",
        "q_ABK.transpose(1, 0, 2), +np.inf)",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "every member's greedy actions read from the first member's network",
        "relnet_marl/best_response.py",
        "x_SABO.contiguous())[member]",
        "x_SABO.contiguous())[0]",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "relnet eval --best-response names a solver's error as a run it cannot judge",
        "relnet_marl/cli.py",
        "        return best_response.of_trainers(trainers)\n"
        "    except best_response.UnsupportedRunError",
        "        return best_response.of_trainers(trainers)\n    except ValueError",
        ["tests/marl/test_best_response.py"],
    ),
    (
        "results.json and results.md list experiments by name, not in the paper's order",
        "relnet_marl/report.py",
        "    ordered = [i for i in EXPERIMENTS if i in ids]",
        "    ordered = sorted(ids)",
        ["tests/cli/test_report.py"],
    ),
    (
        "reproduce --check lists the seeds that differ as text ('10' before '2')",
        "relnet_marl/compare.py",
        "common = sorted(set(a) & set(b), key=int)",
        "common = sorted(set(a) & set(b))",
        ["tests/cli/test_compare.py"],
    ),
    (
        "reproduce --check's table lists experiments by name",
        "relnet_marl/compare.py",
        "        for i in EXPERIMENTS\n",
        "        for i in sorted(EXPERIMENTS)\n",
        ["tests/cli/test_compare.py"],
    ),
    (
        "a split run's merged summary sorts its seeds, away from its per-seed columns",
        "relnet_marl/run/summary.py",
        '    merged["seeds"] = [seed for s in summaries for seed in s["seeds"]]',
        '    merged["seeds"] = sorted(seed for s in summaries for seed in s["seeds"])',
        ["tests/marl/test_workers.py"],
    ),
    (
        "relnet eval labels its rows with the seeds sorted, the returns in the config's order",
        "relnet_marl/cli.py",
        "    seeds = [seed for t in trainers for seed in t.seeds]",
        "    seeds = sorted(seed for t in trainers for seed in t.seeds)",
        ["tests/marl/test_seed_graphs.py"],
    ),
    (
        "a sweep's weights listed by agent name, not in the env's order",
        "relnet_marl/sweep.py",
        "for agent in agents})",
        "for agent in sorted(agents)})",
        ["tests/cli/test_sweep.py"],
    ),
    (
        "a reproduction's timing.json starts afresh at each sitting, the earlier sittings and"
        " jobs dropped",
        "relnet_marl/reproduce.py",
        "        self.data = json.loads(self.path.read_text()) if self.path.exists() else {}",
        "        self.data = {}",
        ["tests/cli/test_reproduce.py"],
    ),
    (
        "relnet eval plays a merged population's members on their member ids' streams, not"
        " the seeds' they draw",
        "relnet_marl/trainer.py",
        "        rngs = streams(self.stream_seeds, EVAL)",
        "        rngs = streams(self.seeds, EVAL)",
        ["tests/marl/test_seed_graphs.py"],
    ),
    (
        "relnet sweep and design read an explicit --gamma 0 as unset",
        "relnet_marl/cli.py",
        "    gamma = resolved.learner.gamma if args.gamma is None else args.gamma",
        "    gamma = args.gamma or resolved.learner.gamma",
        ["tests/cli/test_sweep.py"],
    ),
    (
        "with several freezes, epsilon anneals again from the first, not the latest",
        "relnet_marl/schedule.py",
        "episode -= max((at for",
        "episode -= min((at for",
        ["tests/marl/test_schedule.py"],
    ),
    (
        "a trained sweep's point counts none of its failed seeds",
        "relnet_marl/sweep.py",
        "    failed = sum(all(v is None for v in row) for row in per_seed_SA)",
        "    failed = 0",
        ["tests/cli/test_sweep.py"],
    ),
    (
        "a config's stray seeds named as text ('10' before '9')",
        "relnet_marl/config.py",
        "    return sorted(stray, key=lambda k: (not k.isdigit(), int(k) if k.isdigit() else 0,"
        " k))",
        "    return sorted(stray)",
        ["tests/marl/test_merge.py"],
    ),
    (
        "a run restarted from nothing",
        "relnet_marl/run/directory.py",
        "        shutil.rmtree(self.path / self.TENSORBOARD, ignore_errors=True)\n",
        "",
        ["tests/marl/test_trainer.py"],
    ),
    (
        "a rollout leaves the step after its end holding an earlier episode's actions and "
        "rewards, which episode replay stores, so a resumed GRU run's checkpoints differ from "
        "an uninterrupted run's",
        "relnet_marl/rollout.py",
        "            buffer[:, t:] = 0",
        "            buffer[:, t + 1 :] = 0",
        ["tests/marl/test_resume_streams.py"],
    ),
    (
        "an empty list given as text",
        "relnet_marl/config.py",
        '        items = (value.split(",") if value.strip() else []) if text else value',
        '        items = value.split(",") if text else value',
        ["tests/marl/test_config.py"],
    ),
    (
        "learner.reward_center without learner.reward_scale keeps no statistics: centring "
        "silently off",
        "relnet_marl/learner.py",
        "        if not (config.reward_scale or config.reward_center):",
        "        if not config.reward_scale:",
        ["tests/marl/test_config.py"],
    ),
    (
        "the network's defaults put above an unregistered env's measured settings",
        "relnet_marl/envs.py",
        "    for key, value in {**UNSET_FALLBACKS, **network, **measured}.items():",
        "    for key, value in {**UNSET_FALLBACKS, **measured, **network}.items():",
        ["tests/marl/test_config.py"],
    ),
    (
        "an explicit replay.batch_size ignored: replay picks drawn 32 at a time",
        "relnet_marl/trainer.py",
        "        G, N = self.config.learner.grad_steps, self.config.replay.batch_size",
        "        G, N = self.config.learner.grad_steps, 32",
        ["tests/marl/test_config.py"],
    ),
    (
        "an explicit mixer.hypernet_dim ignored: QMIX's hyper-networks as wide as its embedding",
        "relnet_marl/mixers.py",
        "self.n_agents, self.embed, self.hyper = spec.n_agents, cfg.embed_dim, cfg.hypernet_dim",
        "self.n_agents, self.embed, self.hyper = spec.n_agents, cfg.embed_dim, cfg.embed_dim",
        ["tests/marl/test_config.py"],
    ),
    (
        "the still-rising warning needs eleven greedy tests, not the ten its docstring says",
        "relnet_marl/stats.py",
        "    if n_tests < 10:",
        "    if n_tests <= 10:",
        ["tests/marl/test_stats.py"],
    ),
    (
        "the still-rising warning needs more than three seeds of four rising",
        "relnet_marl/stats.py",
        "    if not big or 4 * sum(g > 0 for g in gains) < 3 * len(gains):",
        "    if not big or 4 * sum(g > 0 for g in gains) <= 3 * len(gains):",
        ["tests/marl/test_stats.py"],
    ),
    (
        "relnet sweep --train and design --verify start training a config the checks refuse",
        "relnet_marl/cli.py",
        "    validate(resolved)  # before any training: one line, nothing written",
        "    pass",
        ["tests/cli/test_sweep.py"],
    ),
    (
        "a Gymnasium multi-agent env's agents left after another finished read their rewards by "
        "their place among those left, not their own index",
        "relnet_envs/gymma.py",
        "        rewards = {a: float(reward_A[index[a]]) for a in live}",
        "        rewards = {a: float(reward_A[i]) for i, a in enumerate(live)}",
        ["tests/envs/test_gymma.py"],
    ),
    (
        "the same for their terminations",
        "relnet_envs/gymma.py",
        "        terms = {a: term_A[index[a]] for a in live}",
        "        terms = {a: term_A[i] for i, a in enumerate(live)}",
        ["tests/envs/test_gymma.py"],
    ),
    (
        "relnet design --verify counts a failed seed",
        "relnet_marl/design.py",
        "        None not in values and want.holds(dict(zip(agents, values, strict=True)))",
        "        want.holds(dict(zip(agents, values, strict=True)))",
        ["tests/marl/test_design.py"],
    ),
    (
        "an agent absent at reset shows the previous episode's observation (and its part of the "
        "global state)",
        "relnet_marl/adapter.py",
        "        self._obs_SAO[:] = 0.0\n",
        "",
        ["tests/marl/test_adapter.py"],
    ),
    (
        "relnet solve --graph FILE takes the file's agent order for the env's",
        "relnet_marl/cli.py",
        "    weights = resolve_graph(args.graph).for_agents(core.agents).weights().tolist()",
        "    weights = resolve_graph(args.graph).weights().tolist()",
        ["tests/cli/test_cli.py"],
    ),
    (
        "relnet graphs show prints the matrix transposed (columns as the carers)",
        "relnet_marl/cli.py",
        "    for name, row in zip(agents, graph.matrix(), strict=True):",
        "    for name, row in zip(agents, graph.matrix().T, strict=True):",
        ["tests/cli/test_cli.py"],
    ),
    (
        "relnet graphs show FILE --env checks a file's agents but shows them in the file's order",
        "relnet_marl/cli.py",
        "        graph = graph.for_agents(tuple(env.possible_agents))",
        "        graph.for_agents(tuple(env.possible_agents))",
        ["tests/cli/test_cli.py"],
    ),
    (
        "the report's training curves drawn at each moving window's first episode, not its last",
        "relnet_marl/report.py",
        '        "episodes": episodes[window - 1 :][keep].tolist(),',
        '        "episodes": episodes[: len(episodes) - window + 1][keep].tolist(),',
        ["tests/cli/test_report.py"],
    ),
    (
        "the report's training band from the population standard deviation, too narrow for a "
        "95% interval",
        "relnet_marl/report.py",
        "smooth.std(0, ddof=1)",
        "smooth.std(0)",
        ["tests/cli/test_report.py"],
    ),
    (
        "relnet eval --render draws the target network's greedy episode, not the online network's",
        "relnet_marl/render.py",
        "    Collector(vec, trainer.learner.net, S).rollout",
        "    Collector(vec, trainer.learner.target_net, S).rollout",
        ["tests/cli/test_cli.py"],
    ),
    (
        "relnet eval --render draws the first seed's copy whichever seed is chosen",
        "relnet_marl/render.py",
        "            frames.append(envs[seed_index].render())",
        "            frames.append(envs[0].render())",
        ["tests/cli/test_cli.py"],
    ),
    (
        "Switch built with the default goal reward whatever goal_reward says (the env and the "
        "core, so the trainer and the solver)",
        "relnet_envs/switch/env.py",
        "            goal_reward=goal_reward,",
        "            goal_reward=5.0,",
        ["tests/envs/test_switch_core.py"],
    ),
    (
        "the same for step_cost",
        "relnet_envs/switch/env.py",
        "            step_cost=step_cost,",
        "            step_cost=-0.1,",
        ["tests/envs/test_switch_core.py"],
    ),
    (
        "the Switch env pays the default goal reward where its core pays the configured one",
        "relnet_envs/switch/env.py",
        "                rewards[i] = cfg.goal_reward",
        "                rewards[i] = 5.0",
        ["tests/envs/test_switch_core.py"],
    ),
    (
        "run.numerics=native (the default) pins portable kernels in every process it starts",
        "relnet_marl/numerics.py",
        '    return dict(PORTABLE_ENV) if mode == "portable" else {}',
        "    return dict(PORTABLE_ENV)",
        ["tests/marl/test_numerics.py"],
    ),
    (
        "vertical_only=() read as unset: a scenario's mobility constraint cannot be lifted",
        "relnet_envs/resource_grid/env.py",
        "vertical_only if vertical_only is not None else (preset.vertical_only if preset else ())",
        "            vertical_only or (preset.vertical_only if preset else ())",
        ["tests/envs/test_resource_grid_rules.py"],
    ),
    (
        "battery={} read as unset: rc_bc's battery cannot be lifted",
        "relnet_envs/resource_grid/env.py",
        "        battery=battery if battery is not None else (preset.battery if preset else None),",
        "        battery=battery or (preset.battery if preset else None),",
        ["tests/envs/test_resource_grid_rules.py"],
    ),
    (
        "one agent's name for vertical_only read as its letters (--env-arg vertical_only=red "
        "refused)",
        "relnet_envs/resource_grid/layout.py",
        "    if isinstance(vertical_only, str):",
        "    if False:",
        ["tests/envs/test_resource_grid_rules.py"],
    ),
    (
        "a consumed resource drawn as if it were still there",
        "relnet_envs/resource_grid/env.py",
        'Marker(res.cell, res.owner or "shared", res.owner[0] if res.owner else "*", gone)',
        '            Marker(res.cell, res.owner or "shared", res.owner[0] if res.owner else "*")',
        ["tests/envs/test_rendering.py"],
    ),
    (
        "the ansi caption names the agents free to move sideways as the vertical-only ones",
        "relnet_envs/resource_grid/env.py",
        "for name, v in zip(cfg.agents, cfg.vertical_only, strict=False)\n            if v\n",
        "for name, v in zip(cfg.agents, cfg.vertical_only, strict=False)\n            if not v\n",
        ["tests/envs/test_rendering.py"],
    ),
    (
        "max_steps and max_cycles refused when both are given, even when they agree",
        "relnet_envs/base.py",
        "    if max_steps is not None and max_cycles is not None and max_steps != max_cycles:",
        "    if max_steps is not None and max_cycles is not None:",
        ["tests/envs/test_env_errors.py"],
    ),
    (
        "a fractional action (1.5) played as its integer part, not refused",
        "relnet_envs/base.py",
        "            if value != action or not 0 <= value < N_ACTIONS:",
        "            if not 0 <= value < N_ACTIONS:",
        ["tests/envs/test_env_errors.py"],
    ),
    (
        "a graph file without a suffix taken for an unknown graph name",
        "relnet_marl/graphs.py",
        '    if Path(spec).suffix in (".json", ".yaml", ".yml") or Path(spec).exists():',
        '    if Path(spec).suffix in (".json", ".yaml", ".yml"):',
        ["tests/marl/test_graphs.py"],
    ),
    (
        "the solver accepts a negative gamma",
        "relnet_envs/solver.py",
        "    if not 0.0 <= gamma <= 1.0:",
        "    if gamma > 1.0:",
        ["tests/envs/test_solver.py"],
    ),
    (
        "the lean warehouse applies a head-on swap directly (rware lets neither robot move)",
        "relnet_envs/warehouse.py",
        "or moving & {(a.x, a.y) for a in self.agents}:",
        ":",
        ["tests/envs/test_warehouse.py"],
    ),
    (
        "the lean warehouse lets a shelf be carried into a standing one",
        "relnet_envs/warehouse.py",
        "                return Action.NOOP, start",
        "                return action, target",
        ["tests/envs/test_warehouse.py"],
    ),
    (
        "the lean warehouse pays a delivery to the whole team under individual rewards",
        "relnet_envs/warehouse.py",
        "                rewards[agent_id - 1] += 1",
        "                rewards += 1",
        ["tests/envs/test_warehouse.py"],
    ),
    (
        "the lean warehouse never restarts the inactivity count at a delivery",
        "relnet_envs/warehouse.py",
        "self._cur_inactive_steps = 0 if delivered else self._cur_inactive_steps + 1",
        "self._cur_inactive_steps += 1",
        ["tests/envs/test_warehouse.py"],
    ),
    (
        "the lean warehouse's sensed cells one step stale for every robot but the first",
        "relnet_envs/warehouse.py",
        "        if agent is self.agents[0]:",
        "        if agent.id == 2:",
        ["tests/envs/test_warehouse.py"],
    ),
]


def check(number: int, what: str, path: str, old: str, new: str, tests: tuple = ()) -> bool:
    with tempfile.TemporaryDirectory(prefix="relnet-bug-") as tmp:
        src = Path(tmp) / "src"
        shutil.copytree(ROOT / "src", src)
        target = src / path
        text = target.read_text()
        assert text.count(old) == 1, f"bug {number}: {old!r} is not one line of {path}"
        target.write_text(text.replace(old, new))
        env = {**os.environ, "PYTHONPATH": str(src)}
        # A bug judged by a test named node by node runs it even when it is slow.
        tier = [] if any("::" in t for t in tests) else ["-m", "not slow"]
        done = subprocess.run(
            [sys.executable, "-m", "pytest", *tier, "-x", "-q", *PYTEST_ARGS, *tests],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
        )
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", done.stdout, flags=re.MULTILINE)
    status = "caught by " + failed[0] if done.returncode != 0 and failed else "SURVIVED"
    if done.returncode != 0 and not failed:
        status = f"pytest exit {done.returncode} (no failing test named)"
    print(f"{number:2d}. {what}\n    {path}: {old}\n    -> {new}\n    {status}", flush=True)
    return status.startswith("caught")


def main(argv: list[str]) -> int:
    numbers = [int(a) for a in argv] or list(range(1, len(BUGS) + 1))
    caught = [check(n, *BUGS[n - 1]) for n in numbers]
    return 0 if all(caught) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
