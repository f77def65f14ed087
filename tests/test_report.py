"""soar_core.report.build on synthetic result folders with known answers."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from soar_core.report import build as report
from soar_core.report.build import build_report, load_results, load_scores, print_summary

S = 100_000
STEPS = np.arange(0, S + 1, 5_000)
SCORES = {"Hopper-v5": (3000.0, 0.0), "Ant-v5": (4000.0, -100.0)}
FIGURES = (
    "learning_curves", "average_normalized", "final_iqm", "probability_of_improvement",
    "ablation_critics", "ablation_clip", "tabular",
)  # fmt: skip


def write_run(root: Path, env: str, algo: str, seed: int, steps, returns, **extra) -> Path:
    """One run in the `soar run --out DIR` layout: DIR/<run_id>/{curve.parquet, ...}."""
    tag = "_".join(f"{k}{v}" for k, v in sorted(extra.items()))
    run_id = f"{env}__{algo}__{tag}__s{seed}".replace("+", "p")
    d = root / run_id
    d.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(
        {"env": env, "algo": algo, "seed": seed, "step": np.asarray(steps, dtype=np.int64),
         "det_return": np.asarray(returns, dtype=float), "run_id": run_id, **extra}
    )  # fmt: skip
    df.to_parquet(d / "curve.parquet")
    (d / "config.json").write_text(json.dumps({"env": env, "algo": algo, "seed": seed}))
    (d / "status.json").write_text(json.dumps({"state": "done"}))
    return d


def write_meta(expert_dir: Path, env: str, expert: float, random: float) -> None:
    (expert_dir / env).mkdir(parents=True, exist_ok=True)
    meta = {"env": env, "episodes": 16, "expert_return": expert, "random_return": random}
    (expert_dir / env / "meta.json").write_text(json.dumps(meta))


def raw(env: str, norm: np.ndarray) -> np.ndarray:
    e, r = SCORES[env]
    return r + (e - r) * norm


def base_curve(steps: np.ndarray) -> np.ndarray:
    """Normalised baseline: a ramp ending at 0.8 at the last step."""
    return 0.8 * np.minimum(1.0, steps / S)


def soar_curve(steps: np.ndarray) -> np.ndarray:
    """The baseline at half the steps: reaches the baseline's final 0.8 at S / 2."""
    return 0.8 * np.minimum(1.0, 2 * steps / S)


def make_pair_results(root: Path, expert_dir: Path, seeds: int = 3) -> None:
    for env, (e, r) in SCORES.items():
        write_meta(expert_dir, env, e, r)
        for seed in range(seeds):
            write_run(root, env, "csil", seed, STEPS, raw(env, base_curve(STEPS)))
            write_run(root, env, "csil+soar", seed, STEPS, raw(env, soar_curve(STEPS)))
            write_run(root, env, "bc", seed, STEPS, raw(env, 0.3 + 0 * STEPS))


def tabular_frame(seeds: int = 3) -> pd.DataFrame:
    rows = []
    k = np.arange(1, 51)
    for rule in ("mean-std", "min"):
        for L in (1, 2, 5):
            for seed in range(seeds):
                v = 67.49 - (67.49 - 43.83) * np.exp(-k / (5 * L)) + 0.1 * seed
                rows.append(pd.DataFrame({
                    "env": "tabular-hard", "algo": "tabular" if L == 1 else "tabular+soar",
                    "base_algo": "tabular", "soar": L > 1, "critics": L, "clip": 1e-3,
                    "optimism": rule, "seed": seed, "step": k, "iteration": k,
                    "mdp_trajectories": L * k, "det_return": v, "mixture_return": v - 1.0,
                    "expert_return": 67.49, "random_return": 43.83,
                }))  # fmt: skip
    return pd.concat(rows, ignore_index=True)


@pytest.fixture(scope="module")
def full(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, report.ReportSummary]:
    """Pairs in two envs, an L and a sigma sweep, tabular rows (CSV): every figure."""
    tmp = tmp_path_factory.mktemp("full")
    res, experts = tmp / "results", tmp / "expert_data"
    make_pair_results(res, experts)
    env = "Hopper-v5"
    for seed in range(3):
        write_run(res, env, "ml-irl", seed, STEPS, raw(env, base_curve(STEPS)), critics=1)
        for L in (1, 3, 5):
            curve = raw(env, (0.7 + 0.02 * L) * np.minimum(1, STEPS / S))
            write_run(res, env, "ml-irl+soar", seed, STEPS, curve, critics=L, clip=5.0)
        for sigma in (0.5, 50.0):
            curve = raw(env, (0.7 + 0.01 * np.log(sigma)) * np.minimum(1, STEPS / S))
            write_run(res, env, "ml-irl+soar", seed, STEPS, curve, critics=4, clip=sigma)
    tab = tmp / "tabular.csv"
    tabular_frame().to_csv(tab, index=False)
    out = tmp / "report"
    summary = build_report([res, tab], out, expert_dir=experts, n_boot=200)
    return out, summary


# ----------------------------------------------------------------------------- outputs


def test_every_figure_written_non_empty(full) -> None:
    out, summary = full
    for name in FIGURES:
        png, pdf = out / "figures" / f"{name}.png", out / "figures" / f"{name}.pdf"
        assert png.stat().st_size > 1000, name
        assert pdf.stat().st_size > 1000, name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert pdf.read_bytes()[:5] == b"%PDF-"
        assert png in summary.figures and pdf in summary.figures
    md = (out / "report.md").read_text()
    for name in FIGURES:
        assert f"figures/{name}.png" in md
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]  # no temp files left


def test_table_columns_exact(full) -> None:
    out, summary = full
    fs = pd.read_csv(out / "tables" / "final_scores.csv")
    assert list(fs.columns) == [
        "env", "method", "normalization", "n_seeds", "mean", "iqm", "ci_low", "ci_high",
    ]  # fmt: skip
    se_cols = [
        "env", "method", "baseline", "target", "steps_baseline", "steps_method", "ratio",
        "ci_low", "ci_high",
    ]  # fmt: skip
    assert list(pd.read_csv(out / "tables" / "sample_efficiency.csv").columns) == se_cols
    assert list(pd.read_csv(out / "tables" / "steps_to_threshold.csv").columns) == se_cols
    assert set(summary.tables) >= {"final_scores", "sample_efficiency", "steps_to_threshold"}


def test_sample_efficiency_half_the_steps(full) -> None:
    _, summary = full
    se = summary.sample_efficiency
    rows = se[(se["method"] == "csil+soar") & (se["baseline"] == "csil")]
    assert set(rows["env"]) == {"Hopper-v5", "Ant-v5", "all"}
    for _, r in rows.iterrows():
        assert r["target"] == pytest.approx(0.8)
        assert r["steps_baseline"] == pytest.approx(S)
        assert r["steps_method"] == pytest.approx(S / 2)
        assert (r["ratio"], r["ci_low"], r["ci_high"]) == pytest.approx((0.5, 0.5, 0.5))


def test_threshold_table(full) -> None:
    out, _ = full
    th = pd.read_csv(out / "tables" / "steps_to_threshold.csv")
    assert (th["target"] == 0.9).all()
    # neither csil (0.8) nor csil+soar (0.8) reach 0.9 of expert: NaN, reported as such
    assert th["ratio"].isna().all()
    assert "steps_to_threshold: csil+soar never reaches the target in" in (
        out / "report.md"
    ).read_text()


def test_final_scores_and_all_rows(full) -> None:
    _, summary = full
    fs = summary.final_scores.set_index(["env", "method"])
    # last 10% of 21 evaluations = the last 3: (0.8 + 0.8 + 0.8) / 3 for csil+soar
    assert fs.loc[("Hopper-v5", "csil+soar"), "mean"] == pytest.approx(0.8)
    b = base_curve(STEPS)[-3:].mean()
    assert fs.loc[("Ant-v5", "csil"), "iqm"] == pytest.approx(b)
    assert fs.loc[("all", "csil"), "n_seeds"] == 6
    assert fs.loc[("all", "bc"), "mean"] == pytest.approx(0.3)
    assert fs.loc[("all", "bc"), "ci_low"] == pytest.approx(0.3)
    # tabular rows are reported per env but never in the MuJoCo-style `all`
    tab = summary.final_scores[summary.final_scores["env"] == "tabular-hard"]
    assert len(tab) == 6
    assert not any("tabular" in m for m in fs.loc["all"].index)
    # ablation labels split a sweep
    assert ("Hopper-v5", "ml-irl+soar (L=3, σ=5)") in fs.index


def test_probability_of_improvement_table(full) -> None:
    out, _ = full
    poi = pd.read_csv(out / "tables" / "probability_of_improvement.csv")
    row = poi[(poi["env"] == "all") & (poi["method"] == "csil+soar")].iloc[0]
    # final score = mean of the last 3 evaluations: csil+soar (0.8) beats csil (< 0.8) in
    # every seed pair of every env
    assert (row["poi"], row["ci_low"], row["ci_high"]) == (1.0, 1.0, 1.0)


def test_report_md_content(full) -> None:
    out, _ = full
    md = (out / "report.md").read_text()
    assert "Normalisation: d4rl" in md
    assert "last 10%" in md
    assert "## Missing / partial" in md
    assert "| Hopper-v5 | 3,000 | 0 |" in md  # expert / random per env
    assert "budget (max step)" in md and "100,000" in md


# ----------------------------------------------------------------------------- normalisation


@pytest.mark.parametrize(("mode", "expected"), [("d4rl", 0.5), ("expert", 0.75)])
def test_normalisations(tmp_path: Path, mode: str, expected: float) -> None:
    res, experts = tmp_path / "r", tmp_path / "e"
    write_meta(experts, "Hopper-v5", 200.0, 100.0)
    for seed in range(3):
        write_run(res, "Hopper-v5", "csil", seed, STEPS, np.full(STEPS.size, 150.0))
    s = build_report([res], tmp_path / "out", normalize=mode, expert_dir=experts, n_boot=50)
    fs = s.final_scores
    assert (fs["normalization"] == mode).all()
    assert fs["mean"].to_numpy() == pytest.approx([expected, expected])
    assert fs["iqm"].to_numpy() == pytest.approx([expected, expected])
    assert f"Normalisation: {mode}" in (tmp_path / "out" / "report.md").read_text()


def test_scores_file_overrides_meta(tmp_path: Path) -> None:
    res, experts = tmp_path / "r", tmp_path / "e"
    write_meta(experts, "Hopper-v5", 200.0, 100.0)
    write_run(res, "Hopper-v5", "csil", 0, STEPS, np.full(STEPS.size, 150.0))
    sf = tmp_path / "scores.csv"
    pd.DataFrame({"env": ["Hopper-v5"], "expert_return": [300.0], "random_return": [0.0]}).to_csv(
        sf, index=False
    )
    assert load_scores(["Hopper-v5"], experts) == {"Hopper-v5": (200.0, 100.0)}
    assert load_scores(["Hopper-v5"], experts, scores_file=sf) == {"Hopper-v5": (300.0, 0.0)}
    s = build_report([res], tmp_path / "out", scores_file=sf, expert_dir=experts, n_boot=20)
    assert s.final_scores.loc[0, "mean"] == pytest.approx(0.5)
    # rows carrying expert/random columns are the fallback
    frame = pd.DataFrame({"env": ["x"], "expert_return": [10.0], "random_return": [2.0]})
    assert load_scores(["x"], tmp_path / "none", frame=frame) == {"x": (10.0, 2.0)}


@pytest.mark.parametrize(
    "kwargs", [{"normalize": "z-score"}, {"threshold": 0}, {"threshold": 1.5},
               {"threshold": float("nan")}, {"threshold": -0.1}]  # fmt: skip
)
def test_bad_options_raise_value_error(tmp_path: Path, kwargs: dict) -> None:
    with pytest.raises(ValueError) as exc:
        build_report([tmp_path], tmp_path / "out", **kwargs)
    assert "\n" not in str(exc.value)


def test_threshold_one_is_allowed(tmp_path: Path) -> None:
    s = build_report([tmp_path / "nothing"], tmp_path / "out", threshold=1.0)
    assert s.empty


# ----------------------------------------------------------------------------- robustness


def test_partial_inputs_do_not_crash(tmp_path: Path) -> None:
    res, experts = tmp_path / "r", tmp_path / "e"
    make_pair_results(res, experts, seeds=3)
    # missing seed: csil+soar seed 2 in Ant never ran
    for p in res.glob("Ant-v5__csilpsoar__*__s2"):
        (p / "curve.parquet").unlink()
        (p / "status.json").write_text(json.dumps({"state": "failed"}))
    # NaN returns in one run
    nan_curve = raw("Hopper-v5", base_curve(STEPS))
    nan_curve[[3, 7]] = np.nan
    write_run(res, "Hopper-v5", "csil", 9, STEPS, nan_curve)
    # a run of half the length (still running)
    short = STEPS[:10]
    d = write_run(res, "Hopper-v5", "csil+soar", 9, short, raw("Hopper-v5", soar_curve(short)))
    (d / "status.json").write_text(json.dumps({"state": "running"}))
    (d / "config.json").write_text(json.dumps({"steps": S}))
    # a method present in one env only, in an env without any scores
    write_run(res, "Walker2d-v5", "gail", 0, STEPS, np.linspace(0, 1000, STEPS.size))
    write_run(res, "Hopper-v5", "sqil", 0, STEPS, raw("Hopper-v5", base_curve(STEPS)))
    # an all-NaN run and an unreadable file
    write_run(res, "Hopper-v5", "bc", 5, STEPS, np.full(STEPS.size, np.nan))
    (res / "broken").mkdir()
    (res / "broken" / "curve.parquet").write_bytes(b"not parquet")
    # a method with a different budget in one env
    write_run(res, "Ant-v5", "bc", 7, np.arange(0, 2 * S + 1, 5000), np.zeros(41))

    out = tmp_path / "out"
    s = build_report([res], out, expert_dir=experts, n_boot=100)
    assert not s.empty
    md = (out / "report.md").read_text()
    missing = md.split("## Missing / partial")[1]
    for needle in (
        "missing seed(s) 2",
        "no curve.parquet yet (status: failed)",
        "partial run (status running, last step 45,000 of 100,000)",
        "NaN return",
        "present only in Hopper-v5 (missing in Ant-v5, Walker2d-v5; cross-env aggregates "
        "cover fewer envs): sqil",
        "Walker2d-v5: no expert/random scores",
        "unreadable",
        "different numbers of steps",
    ):
        assert needle in missing, needle
    # the partial run is drawn but left out of final scores
    fs = s.final_scores.set_index(["env", "method"])
    assert fs.loc[("Hopper-v5", "csil+soar"), "n_seeds"] == 3
    assert fs.loc[("Hopper-v5", "csil"), "n_seeds"] == 4  # NaN points ignored, run kept
    assert fs.loc[("Walker2d-v5", "gail"), "normalization"] == "raw"
    assert ("all", "gail") not in fs.index
    for name in ("learning_curves", "average_normalized", "final_iqm"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 0
    # the ratio still comes out: Ant has only 2 csil+soar seeds
    se = s.sample_efficiency.set_index("env")
    assert se.loc["all", "ratio"] == pytest.approx(0.5)
    assert s.warnings


def test_empty_folder(tmp_path: Path) -> None:
    (tmp_path / "results").mkdir()
    out = tmp_path / "out"
    s = build_report([tmp_path / "results"], out)
    assert s.empty and s.figures == []
    assert "Nothing to report" in (out / "report.md").read_text()
    assert list(pd.read_csv(out / "tables" / "final_scores.csv").columns)[0] == "env"
    buf = io.StringIO()
    from rich.console import Console

    print_summary(s, Console(file=buf, width=120))
    assert "Nothing to report" in buf.getvalue()


def test_all_nan_rows_is_nothing_to_report(tmp_path: Path) -> None:
    write_run(tmp_path / "r", "Hopper-v5", "csil", 0, STEPS, np.full(STEPS.size, np.nan))
    s = build_report([tmp_path / "r"], tmp_path / "out")
    assert s.empty
    assert any("NaN" in w for w in s.warnings)


def test_csv_input_and_concatenation(tmp_path: Path) -> None:
    res, experts = tmp_path / "r", tmp_path / "e"
    make_pair_results(res, experts, seeds=2)
    frame, warnings = load_results([res])
    assert not warnings
    assert set(frame["base_algo"]) == {"csil", "bc"}  # derived from algo names
    assert frame.loc[frame["algo"] == "csil+soar", "soar"].all()
    csv = tmp_path / "curves.csv"
    frame.drop(columns=["base_algo", "soar", "source"]).to_csv(csv, index=False)
    a = build_report([res], tmp_path / "a", expert_dir=experts, n_boot=50)
    b = build_report([csv], tmp_path / "b", expert_dir=experts, n_boot=50)
    pd.testing.assert_frame_equal(a.final_scores, b.final_scores)
    # a dir and the same curves as CSV: duplicates are dropped, not double counted
    both, warn = load_results([res, csv])
    assert len(both) == len(frame)
    assert any("duplicate" in w for w in warn)
    _, warn = load_results([tmp_path / "missing.parquet", tmp_path / "e"])
    assert any("no such file" in w for w in warn)


def test_tabular_only(tmp_path: Path) -> None:
    tab = tmp_path / "tab.parquet"
    tabular_frame().to_parquet(tab)
    out = tmp_path / "out"
    s = build_report([tab], out, n_boot=50)
    assert (out / "figures" / "tabular.png").stat().st_size > 1000
    assert (out / "figures" / "tabular.pdf").stat().st_size > 1000
    assert set(s.final_scores["env"]) == {"tabular-hard"}  # no `all` row from tabular
    fs = s.final_scores
    assert (fs["normalization"] == "d4rl").all()  # scores taken from the rows
    assert fs["mean"].max() <= 1.05


def test_print_summary(full) -> None:
    from rich.console import Console

    _, summary = full
    buf = io.StringIO()
    print_summary(summary, Console(file=buf, width=160))
    text = buf.getvalue()
    assert "Final scores" in text and "Sample efficiency" in text and "csil+soar" in text


def test_report_imports_no_learner() -> None:
    code = (  # is_loaded: torch's lazy module (soar_core.lazy) is there, never run
        "import sys, soar_core.report.build, soar_core.report.stats; from soar_core.lazy import is_loaded; "
        "bad = [m for m in ('torch', 'gymnasium', 'mujoco') if is_loaded(m)]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])


def test_steps_formatter() -> None:
    assert report._fmt_steps(250_000) == "250k"
    assert report._fmt_steps(1_500_000) == "1.5M"
    assert report._fmt_steps(0) == "0"


def test_lengths_rule_for_tables_and_running_sweeps(tmp_path: Path) -> None:
    experts = tmp_path / "e"
    write_meta(experts, "Hopper-v5", *SCORES["Hopper-v5"])
    # a plain table: seed 2 stops at half the steps -> partial by the 95%-of-longest rule
    parts = [
        pd.DataFrame({"env": "Hopper-v5", "algo": "csil", "seed": seed, "step": st,
                      "det_return": raw("Hopper-v5", base_curve(st))})  # fmt: skip
        for seed, st in ((0, STEPS), (1, STEPS), (2, STEPS[:11]))
    ]
    table = tmp_path / "t.csv"
    pd.concat(parts).to_csv(table, index=False)
    # a sweep where every run is still running: provisional scores, not nothing
    res = tmp_path / "r"
    for seed in range(2):
        d = write_run(res, "Hopper-v5", "csil+soar", seed, STEPS[:11],
                      raw("Hopper-v5", soar_curve(STEPS[:11])))  # fmt: skip
        (d / "status.json").write_text(json.dumps({"state": "running"}))
        (d / "config.json").write_text(json.dumps({"steps": S}))
    s = build_report([table, res], tmp_path / "out", expert_dir=experts, n_boot=50)
    fs = s.final_scores.set_index(["env", "method"])
    assert fs.loc[("Hopper-v5", "csil"), "n_seeds"] == 2
    assert fs.loc[("Hopper-v5", "csil+soar"), "n_seeds"] == 2
    # the running sweep's scores are marked provisional in report.md's table, the table's not
    md = s.report_md.read_text()
    for env in ("Hopper-v5", "all"):
        assert f"| {env} | csil+soar | d4rl | 2 (provisional) |" in md
        assert f"| {env} | csil | d4rl | 2 |" in md
        assert f"| {env} | csil+soar | csil | 2 (provisional) | 2 |" in md  # P(improvement)
    se = next(ln for ln in md.splitlines() if ln.startswith("| Hopper-v5 | csil+soar | csil |"))
    steps_method, steps_base = se.split(" | ")[5], se.split(" | ")[4]  # provisional, final
    assert steps_method.endswith(" (provisional)") and "provisional" not in steps_base
    text = "\n".join(s.warnings)
    assert "Hopper-v5 / csil seed 2: partial run (last step 50,000 of 100,000)" in text
    assert "csil+soar: no finished run yet" in text
