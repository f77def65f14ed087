"""The commands that look at what is there: `soar list` (methods, envs, experts), `soar status`,
`soar eval`, `soar logs` and `soar show`."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from soar_cli.common import DEFAULT_ROOT, at_most, err, one_line_errors, out, parse_list, show_value
from soar_cli.studies import part_needs_study
from soar_core.errors import SoarError, UsageError


# --------------------------------------------------------------------------------- list
def expert_entries(root: Path) -> list[dict]:
    from soar_core.data.envs import listed_envs
    from soar_core.data.experts import read_meta

    rows = []
    for env in listed_envs(root):
        try:
            meta = read_meta(env, root)
        except SoarError:
            meta = {"problem": "meta.json unreadable"}
        if meta is None:
            continue
        d = root / env
        size = sum(f.stat().st_size for f in d.glob("*") if f.is_file())
        if not (d / "demos.npz").is_file():
            meta = dict(meta, problem="demos.npz missing")
        rows.append({"env": env, "episodes": meta.get("episodes"),
                     "expert_return": meta.get("expert_return"),
                     "random_return": meta.get("random_return"),
                     "expert_stochastic_return": meta.get("expert_stochastic_return"),
                     "expert_return_source": meta.get("expert_return_source",
                                                      "rollouts" if "train_steps" in meta
                                                      else None),
                     "source": meta.get("source"), "problem": meta.get("problem"),
                     "path": str(d), "bytes": size})
    return rows


@one_line_errors
def list_(
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object, for scripts")] = False,
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
) -> None:
    """Algorithms, environments, presets and the expert data present."""
    from soar_core.data.envs import TABULAR_ENVS, env_info, listed_envs
    from soar_core.data.experts import read_carry
    from soar_core.hyperparams import env_hyperparams
    from soar_core.methods import METHODS, algorithm_names
    from soar_core.report.reference import reference_info

    methods = [{"name": n, "description": m.description, "state_only": m.state_only,
                "soar": m.soar_applies, "per_env": m.per_env,
                "sigma_presets": {e: v["sigma"] for e, v in m.per_env.items() if "sigma" in v},
                "default_sigma": m.default_sigma, "sac_overrides": m.sac_overrides,
                "critic_rewards": ["learned", "env"] if m.env_critics_apply else ["learned"],
                "critic_reward_note": "" if m.env_critics_apply else m.env_critics_refusal,
                "defaults": dataclasses.asdict(m.Config())} for n, m in METHODS.items()]
    envs = [{"id": i.env_id, "obs_dim": i.obs_dim, "act_dim": i.act_dim, "horizon": i.horizon,
             "default_steps": env_hyperparams(i.env_id).steps,
             "expert_steps": env_hyperparams(i.env_id).expert_steps, "cheap": i.cheap,
             "hyperparams": dataclasses.asdict(env_hyperparams(i.env_id)),
             "carry": read_carry(i.env_id, expert_dir)}  # an unfinished expert training
            for i in map(env_info, listed_envs(expert_dir))]
    experts = expert_entries(expert_dir)
    from soar_core.tabular import ENV_ID, TabularConfig

    tab = TabularConfig()
    tabular = {"algorithms": ["tabular", "tabular+soar"], "env": ENV_ID,
               "defaults": dataclasses.asdict(tab),
               "soar": f"L >= 2 count-based critics, {tab.optimism} optimism (beta {tab.beta:g}); "
                       f"--optimism mean-std|min"}
    if as_json:
        print(json.dumps({"algorithms": algorithm_names() + ["tabular", "tabular+soar"],
                          "methods": methods, "tabular": tabular,
                          "environments": listed_envs(expert_dir) + list(TABULAR_ENVS),
                          "environment_info": envs, "experts": experts,
                          "references": reference_info()}, default=str))
        return
    t = Table(title="algorithms")
    for col in ("name", "reward", "+soar", "sigma presets", "critics on", "what"):
        t.add_column(col)
    for m in methods:
        kind = {True: "state-only", False: "state-action", None: "-"}[m["state_only"]]
        presets = ", ".join(f"{k.split('-')[0]} {v:g}" for k, v in m["sigma_presets"].items())
        if presets:
            presets += f", else {m['default_sigma']:g}"
        t.add_row(m["name"], kind, "yes" if m["soar"] else "no",
                  (presets or f"{m['default_sigma']:g}") if m["soar"] else "-",
                  "|".join(m["critic_rewards"]),
                  m["description"])
    t.add_row("tabular", "tabular costs", "tabular+soar", tabular["soar"], "-",
              f"the paper's provable algorithm (Alg. 2-4) on {ENV_ID} only")
    out.print(t)
    out.print("--critic-reward env trains the critics on the stored env reward, as the paper's "
              "public code does (default: learned): the learned reward then never reaches the "
              "policy, so such a run is RL on the true reward, and X against X+soar with env "
              "critics asks whether optimism helps plain RL, not imitation. SQIL, GAIL and BC "
              "are unaffected: learned only. BC: the public script's budget, 10,000 epochs of "
              "batches of 1000.")
    t = Table(title="environments")
    for col in ("id", "obs", "act", "T", "default steps", "expert steps", "expert data"):
        t.add_column(col)
    have = {e["env"]: e for e in experts}
    for e in envs:
        x = have.get(e["id"])
        data = "-"
        if x:
            num = lambda v: "?" if v is None else f"{v:.1f}"  # noqa: E731
            data = (f"{x['episodes']} eps, return {num(x['expert_return'])} "
                    f"({x['expert_return_source'] or '?'}; sto "
                    f"{num(x['expert_stochastic_return'])}), random "
                    f"{num(x['random_return'])}, {x['bytes'] / 1e6:.1f} MB")
            if x["problem"]:
                data += f" [red]{x['problem']}[/red]"
        elif e["carry"]:
            c, last = e["carry"], e["carry"].get("det_return")
            data = (f"- (training carried at {c.get('step', 0):,} steps" +
                    (f", evaluation {last:.1f}" if isinstance(last, (int, float)) else "") +
                    ": soar collect-experts continues it)")
        t.add_row(e["id"], str(e["obs_dim"]), str(e["act_dim"]), str(e["horizon"]),
                  f"{e['default_steps']:,}", f"{e['expert_steps']:,}", data)
    t.add_row(ENV_ID, "2 states", str(tab.n_actions), "-",
              f"{tab.iterations} iterations", "-", "built in (the expert is computed)")
    out.print(t)


# ------------------------------------------------------------------------------- status
@one_line_errors
def status(results: Annotated[Path | None, typer.Argument(
               help="results folder [default: results]")] = None,
           as_json: Annotated[bool, typer.Option(
               "--json", help="one JSON object: counts and a record per run")] = False,
           study: Annotated[Path | None, typer.Option(
               help="the runs this study file plans, started or not (a run not started yet "
                    "is pending), instead of a results folder")] = None,
           part: Annotated[str | None, typer.Option(
               help="with --study: only these of its parts (comma-separated names)")] = None,
           ) -> None:
    """Done / running / failed / pending runs of a sweep (e.g. one running elsewhere)."""
    from soar_cli.backends import slurm_jobs_alive
    from soar_cli.sweep import print_outcome, status_records
    from soar_core.data.done import run_folders

    part_needs_study(study, part)
    if study is not None and results is not None:
        raise UsageError("give a results folder or --study, not both")
    plan: dict[Path, dict] = {}
    if study is not None:
        from soar_cli.run_cmd import study_plan

        plan = study_plan(study, parse_list(part, str, "part"))
        dirs = list(plan)
        title = f"{study}" + (f", part {part}" if part else "")
        source = {"study": str(study), "parts": parse_list(part, str, "part")}
    else:
        results = results or Path("results")
        if not results.is_dir():
            raise SoarError(f"no results folder at {results}")
        dirs, junk = run_folders(results)
        if junk:
            err.print(f"not run folders (no run config or status in them), not listed: "
                      f"{', '.join(d.name for d in junk)}", highlight=False, soft_wrap=True)
        if not dirs:
            raise SoarError(f"no runs in {results}")
        title, source = str(results), {"results": str(results)}
    alive = slurm_jobs_alive(dirs)
    if as_json:
        records = status_records(dirs, alive, plan)
        c = {k: sum(r["counted_as"] == k for r in records)
             for k in ("done", "running", "failed", "pending")}
        print(json.dumps({**source, "counts": c, "runs": records}, indent=1))
        if c["failed"]:
            raise typer.Exit(1)
        return
    c = print_outcome(out, dirs, title, alive=alive, planned=plan)
    if c["failed"]:
        raise SoarError(f"{c['failed']} of {len(dirs)} run(s) failed (reasons and logs above)")


# --------------------------------------------------------------------------------- eval
@one_line_errors
def eval_(
    run_dirs: Annotated[list[Path], typer.Argument(help="finished run folders")],
    episodes: Annotated[int, typer.Option(help="episodes per run")] = 10,
    stochastic: Annotated[bool, typer.Option(help="sample actions (default: the mean)")] = False,
    seed: Annotated[int, typer.Option(help="seeds the episodes' starts")] = 0,
    best: Annotated[bool, typer.Option(help="the --keep-best agent instead of the final")] = False,
    video: Annotated[Path | None, typer.Option(
        help="also render one episode to this mp4 (one run; pip install 'soar[video]')")] = None,
    expert_dir: Annotated[Path | None, typer.Option(
        help="expert data folder (default: the one the run recorded in provenance.json, else "
             f"{DEFAULT_ROOT})")] = None,
) -> None:
    """A kept agent's return on the true reward (and its learned reward's, where it has one)."""
    if episodes <= 0:
        raise UsageError(f"--episodes must be positive, got {episodes}")
    at_most(episodes, "episodes")
    if seed < 0:
        raise UsageError(f"--seed must be >= 0, got {seed}")
    at_most(seed, "seeds")
    if video is not None and len(run_dirs) != 1:
        raise UsageError("--video renders one run: give one RUN_DIR")
    if video is not None and video.suffix.lower() != ".mp4":
        raise UsageError(f"--video writes an mp4: name it FILE.mp4, got {video}")
    if video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl" if not os.environ.get("DISPLAY") else "glfw")
    from soar_core.train import agents
    if video is not None:
        agents.check_video_path(video)
    for d in run_dirs:
        state = agents.load_agent(d, best)
        agent = agents.rebuild(state, eval_expert_root(d, expert_dir))
        renderer = agents.video_env(agent.env) if video is not None else None  # before episodes
        res = agents.evaluate(agent, episodes, not stochastic, seed)
        t = Table(title=f"{d.name} ({'best' if best else 'final'} agent, iteration "
                        f"{state['iteration']}, step {state['step']})")
        t.add_column("episode")
        t.add_column("true return")
        t.add_column("length")
        learned = res.get("learned_returns")
        if learned is not None:
            t.add_column("learned return")
        for i, (r, n) in enumerate(zip(res["returns"], res["lengths"], strict=True)):
            t.add_row(str(i), f"{r:.1f}", str(n), *([f"{learned[i]:.2f}"] if learned else []))
        out.print(t)
        what = "deterministic" if not stochastic else "stochastic"
        line = f"{agent.env} {agent.algo}: true return {res['mean']:.1f} +- {res['std']:.1f} " \
               f"over {episodes} {what} episodes"
        line += f"; learned return {res['learned_mean']:.2f}" if learned else \
            (f" ({agent.reward_note})" if agent.reward_note else "")
        out.print(line, highlight=False, soft_wrap=True)
        if video is not None:
            frames = agents.record_video(agent, video, not stochastic, seed, env=renderer)
            out.print(f"video: {video} ({frames} frames)", highlight=False)


def eval_expert_root(run_dir: Path, given: Path | None) -> Path:
    """Where `soar eval` reads a run's demonstrations (its learned reward may need them): the
    folder given, else the one the run trained on (provenance.json), else the default."""
    if given is not None:
        return given
    from soar_core.runs.provenance import recorded_expert_root

    return recorded_expert_root(run_dir) or DEFAULT_ROOT


# --------------------------------------------------------------------------------- logs
@one_line_errors
def logs(run_dir: Annotated[Path, typer.Argument(help="a run's folder")],
         follow: Annotated[bool, typer.Option("--follow", "-f",
                                              help="keep printing new lines until the run ends")
                           ] = False,
         lines: Annotated[int, typer.Option("-n", help="last lines to print first")] = 20) -> None:
    """A run's log.txt (attempts, one line per iteration with steps/s and ETA, outcome)."""
    import time

    from soar_core.data.results import LOG

    log = run_dir / LOG
    if not log.exists():
        raise SoarError(f"no {LOG} in {run_dir} (not a run folder, or not started yet)")
    if lines < 0:
        raise UsageError(f"-n must be >= 0, got {lines}")
    from soar_cli.backends import effective_state

    with open(log, errors="replace") as f:  # a log with bytes that are not UTF-8 still reads
        text = f.readlines()
        sys.stdout.write("".join(text[-lines:] if lines else []))
        sys.stdout.flush()
        while follow:
            line = f.readline()
            if line:
                sys.stdout.write(line)
                sys.stdout.flush()
                continue
            state = effective_state(run_dir, None)  # "running" with no live process: stopped
            if state not in ("running", "pending"):
                sys.stdout.write(f.read())
                if state not in ("done", "failed"):
                    err.print(f"the run is not running ({state}): nothing more will be "
                              f"written; `soar run` resumes it", highlight=False)
                return
            time.sleep(0.5)


# --------------------------------------------------------------------------------- show
@one_line_errors
def show(
    run_dir: Annotated[Path | None, typer.Argument(help="a run's folder")] = None,
    algo: Annotated[str | None, typer.Option(help="instead of a run: a method's preset ...")] = None,
    env: Annotated[str | None, typer.Option(help="... on this env")] = None,
) -> None:
    """A run's whole resolved configuration (the keys `--set` takes), its state and provenance;
    or, with --algo and --env, the preset a new run would start from and where each value is
    declared."""
    from soar_core.data.done import CONFIG, read_json_object, read_status, run_curve_problem

    if run_dir is None:
        if not (algo and env):
            raise UsageError("soar show RUN_DIR, or soar show --algo ALGO --env ENV")
        _show_preset(algo, env)
        return
    if algo or env:
        raise UsageError("--algo/--env show a preset: give them without RUN_DIR")
    cfg = read_json_object(run_dir / CONFIG)
    if cfg is None:
        raise SoarError(f"{run_dir} is not a run folder (no readable {CONFIG})")
    if isinstance(cfg.get("sac"), dict):  # a deep run: today's names (renamed fields)
        from soar_core.config import RunConfig

        try:
            cfg = RunConfig.from_dict(cfg).to_dict()
        except Exception:  # noqa: BLE001 - another soar version's, or damaged: shown as written
            pass
    t = Table(title=f"{run_dir.name}", show_header=True)
    t.add_column("key")
    t.add_column("value")
    for section in ("", "sac", "loop", "method"):
        values = cfg.get(section, {}) if section else {k: v for k, v in cfg.items()
                                                       if not isinstance(v, dict)
                                                       or k not in ("sac", "loop", "method")}
        if not isinstance(values, dict):  # a damaged section: shown at the top level
            continue
        for k, v in values.items():
            t.add_row(f"{section}.{k}" if section else k, show_value(v))
    out.print(t)
    st = read_status(run_dir)
    state = st.get("state", "unknown")
    if state in ("done", "unknown"):  # the one definition of done (data/done.py)
        why = run_curve_problem(run_dir)
        state = "done" if why is None else f"incomplete ({why})"
    out.print(f"state: {state}"
              + (f", final det return {st['final_det_return']:.1f}"
                 if isinstance(st.get("final_det_return"), float) else "")
              + (f", error: {st['error']}" if st.get("error") else ""), highlight=False)
    prov = read_json_object(run_dir / "provenance.json")
    if prov:  # any field may be damaged: a wrong type shows as missing
        git = prov.get("git") if isinstance(prov.get("git"), dict) else {}
        attempts = prov.get("attempts") if isinstance(prov.get("attempts"), list) else []
        last = attempts[-1] if attempts and isinstance(attempts[-1], dict) else {}
        out.print(f"made by soar {prov.get('soar')}"
                  + (f" at {str(git.get('commit', '?'))[:12]}"
                     f"{' (dirty)' if git.get('dirty') else ''}"
                     if git else "")
                  + f", {len(attempts)} attempt(s); last: {last.get('command', '?')} on "
                    f"{last.get('host', '?')} ({last.get('device', '?')}, "
                    f"{last.get('threads', '?')} threads), {last.get('started', '?')} to "
                    f"{last.get('ended', 'now')}", highlight=False, soft_wrap=True)
        if isinstance(prov.get("expert_data"), dict):
            e = prov["expert_data"]
            out.print(f"expert data: {e.get('path')} (sha256 {e.get('sha256_12')}, expert "
                      f"{e.get('expert_return')}, random {e.get('random_return')})",
                      highlight=False, soft_wrap=True)


def _show_preset(algo: str, env: str) -> None:
    """The resolved preset of `algo` on `env`, each value with the table it comes from."""
    from soar_core.data.envs import env_info
    from soar_core.runs.overrides import flatten, sources
    from soar_core.runs.resolve import resolve

    env_info(env)  # an unknown env: its one-line error, with the known ones
    cfg = resolve(algo, env, 0, expert_root=Path("/nonexistent"))  # no data read: a preset
    where = sources(cfg)
    flat = flatten({k: v for k, v in cfg.to_dict().items() if k in ("sac", "loop", "method")})
    t = Table(title=f"{cfg.algo} on {env}: the preset (`--set KEY=...` overrides)")
    for col in ("key", "value", "declared in"):
        t.add_column(col)
    for key, value in flat.items():
        t.add_row(key, show_value(value), where[key])
    out.print(t)
    out.print(f"steps {cfg.steps:,} ({env} table, hyperparams.py); experts {cfg.experts}; "
              f"critics train on the {cfg.critic_reward} reward", highlight=False)
