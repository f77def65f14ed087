"""Checking soar against reference curves (issue 13): the shipped table, the overlay, the
vs_reference table and its verdicts, and the reference's own figures from its data alone.
Small hand-made tables; the shipped one is only opened."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from soar_cli.app import app
from soar_core.report import reference
from soar_core.report.build import build_report
from soar_core.report.vs_reference import _verdict

runner = CliRunner()


def ref_table(path, env="Hopper-v5", algo="ml-irl", base="ml-irl", soar=False, critics=1,
              clip=np.nan, level=1000.0, spread=100.0, n=5, steps=range(0, 100_000, 5000)):
    rows = [{"env": env, "algo": algo, "base_algo": base, "soar": soar, "critics": critics,
             "clip": clip, "experts": 16, "seed": s, "step": p,
             "det_return": level * (1 + p / 100_000) + spread * (s - (n - 1) / 2),
             "sto_return": 0.0, "source": "test"} for s in range(n) for p in steps]
    df = pd.DataFrame(rows)
    if path is not None:
        df.to_parquet(path)
    return df


def ours(path, level: float, algo="ml-irl", critic_reward="env", seeds=3):
    rows = [{"env": "Hopper-v5", "algo": algo, "base_algo": "ml-irl", "soar": False,
             "critics": 1, "clip": 0.0, "experts": 16, "critic_reward": critic_reward,
             "seed": s, "step": p, "det_return": level * (1 + (p - 5000) / 100_000) + 10 * s,
             "run_id": f"r{s}"} for s in range(seeds) for p in range(5000, 105_000, 5000)]
    pd.DataFrame(rows).to_csv(path, index=False)


def test_shipped_table_loads_on_soars_axis_and_is_listed():
    raw = pd.read_parquet(reference.PAPER_TABLE)
    ref = reference.load_reference("paper")
    assert len(ref) == len(raw.dropna(subset=["det_return"]))
    assert ref["step"].min() == raw["step"].min() + 5000  # the paper's p is soar's p + 5000
    assert (reference.PAPER_DIR / "README.md").read_text().count("MIT") >= 1
    d = json.loads(runner.invoke(app, ["list", "--json"]).output)
    (paper,) = d["references"]
    assert paper["name"] == "paper" and paper["licence"] == "MIT" and paper["step_shift"] == 5000


def test_matching_takes_the_same_configuration():
    ref = pd.concat([ref_table(None), ref_table(None, algo="ml-irl+soar", soar=True, critics=4,
                                                clip=50.0, level=2000.0),
                     ref_table(None, algo="ml-irl+soar", soar=True, critics=4, clip=5.0,
                               level=3000.0)])
    ref["step"] += 5000
    m = reference.matching(ref, "Hopper-v5", "ml-irl", True, 4, 5.0, 16)
    assert set(m["clip"]) == {5.0}
    # a sigma the reference lacks: the paper's main-grid sigma (50 on Hopper)
    assert set(reference.matching(ref, "Hopper-v5", "ml-irl", True, 4, 7.0, 16)["clip"]) == {50.0}
    assert set(reference.matching(ref, "Hopper-v5", "ml-irl", False, 1, 0.0, 16)["soar"]) == {False}
    assert reference.matching(ref, "Walker2d-v5", "ml-irl", False, 1, 0.0, 16).empty


def test_verdict_is_the_pooled_two_sample_interval():
    # means 10 vs 0, std 1 each, n 5 each: pooled sp 1, half-width 2.306 * sqrt(0.4) = 1.46
    assert _verdict(10.0, 1.0, 5, 0.0, 1.0, 5) == "above"
    assert _verdict(1.0, 1.0, 5, 0.0, 1.0, 5) == "within"
    assert _verdict(-1.5, 1.0, 5, 0.0, 1.0, 5) == "below"
    assert _verdict(1.0, float("nan"), 1, 0.0, 1.0, 1) == "n/a"
    assert _verdict(0.5, float("nan"), 1, 0.0, 1.0, 5) == "within"  # one seed of ours


def test_report_overlays_the_reference_and_writes_vs_reference(tmp_path):
    ref_table(tmp_path / "ref.parquet", level=1000.0, spread=50.0)
    ours(tmp_path / "close.csv", 1000.0)
    ours(tmp_path / "far.csv", 3000.0, algo="ml-irl", critic_reward="learned")
    s = build_report([tmp_path / "close.csv", tmp_path / "far.csv"], tmp_path / "rep",
                     normalize="expert", reference=tmp_path / "ref.parquet", n_boot=50,
                     expert_dir=tmp_path)
    vs = pd.read_csv(s.tables["vs_reference"])
    assert list(vs.columns) == ["env", "algo", "critic_reward", "step", "ours_mean",
                                "ours_ci_low", "ours_ci_high", "ours_n", "ref_mean", "ref_std",
                                "ref_n", "verdict"]
    assert sorted(vs["step"].unique()) == [50_000, 100_000]  # every 50k and the last common step
    by = vs.set_index(["critic_reward", "step"])
    assert by.loc[("env", 100_000), "verdict"] == "within"
    assert by.loc[("learned", 100_000), "verdict"] == "above"
    # ours at soar step 100k is the reference's paper step 95k
    expected = ref_table(None, level=1000.0, spread=50.0)
    assert by.loc[("env", 100_000), "ref_mean"] == pytest.approx(
        expected[expected["step"] == 95_000]["det_return"].mean())
    assert by.loc[("env", 100_000), "ours_n"] == 3
    md = s.report_md.read_text()
    assert "Against the reference" in md and "ml-irl (learned-reward critics)" in md
    assert f"Against the reference (reference table {tmp_path / 'ref.parquet'})" in md
    assert "paper" not in md.split("## Against the reference")[1]  # a user's table, not ours
    assert (tmp_path / "rep" / "figures" / "learning_curves.png").exists()


def test_the_papers_curves_are_named_as_env_reward_runs(tmp_path):
    """Beside soar's learned-reward lines, the paper's grey curves say what they are."""
    from soar_core.report import figures

    seen = {}
    real = figures.learning_curves_figure

    def spy(*args, **kwargs):
        fig = real(*args, **kwargs)
        seen["legend"] = [t.get_text() for ax in fig.axes for leg in [ax.get_legend()] if leg
                          for t in leg.get_texts()] + [t.get_text() for leg in fig.legends
                                                       for t in leg.get_texts()]
        return fig

    ours(tmp_path / "far.csv", 3000.0, algo="ml-irl", critic_reward="learned")
    mp = pytest.MonkeyPatch()
    mp.setattr(figures, "learning_curves_figure", spy)
    try:
        s = build_report([tmp_path / "far.csv"], tmp_path / "rep", normalize="expert",
                         reference="paper", n_boot=20, expert_dir=tmp_path)
    finally:
        mp.undo()
    assert any(t.startswith("paper [env-reward critics]: ml-irl") for t in seen["legend"])
    assert "Against the reference (paper (public code, env-reward critics))" in \
        s.report_md.read_text()


def test_reference_alone_gives_its_own_figures_and_sample_efficiency(tmp_path):
    base = ref_table(None, level=1000.0, steps=range(0, 200_000, 5000))
    soar = ref_table(None, algo="ml-irl+soar", soar=True, critics=4, clip=50.0, level=2000.0,
                     steps=range(0, 200_000, 5000))
    other = ref_table(None, algo="ml-irl+soar", soar=True, critics=4, clip=5.0, level=9000.0,
                      steps=range(0, 200_000, 5000))  # not the main grid: left out
    pd.concat([base, soar, other]).to_parquet(tmp_path / "ref.parquet")
    res = runner.invoke(app, ["report", "--reference", str(tmp_path / "ref.parquet"),
                              "--envs", "Hopper-v5", "--algos", "ml-irl,ml-irl+soar",
                              "--normalize", "expert", "--n-boot", "50",
                              "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    se = pd.read_csv(tmp_path / "rep" / "tables" / "sample_efficiency.csv")
    row = se[se["env"] == "Hopper-v5"].iloc[0]
    assert "[env-reward critics]" in row["method"]
    assert 0 < row["ratio"] < 1  # the ensemble (twice the level) needs fewer steps
    final = pd.read_csv(tmp_path / "rep" / "tables" / "final_scores.csv")
    soar_final = final[final["method"].str.startswith("ml-irl+soar")]["mean"].iloc[0]
    assert soar_final < 9000 / 3500.9  # the sigma-5 runs were not mixed in


def test_bad_reference_is_a_one_line_error(tmp_path):
    res = runner.invoke(app, ["report", "--reference", str(tmp_path / "nope.parquet"),
                              "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "does not exist" in res.output
    pd.DataFrame({"env": ["x"]}).to_csv(tmp_path / "bad.csv", index=False)
    res = runner.invoke(app, ["report", "--reference", str(tmp_path / "bad.csv"),
                              "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "lacks column" in res.output


# ---------------------------------------------------------------------- report safety (item 5)
def test_performance_profile_by_hand():
    from soar_core.report import stats
    frac, lo, hi = stats.performance_profile([np.array([0.5, 1.5]), np.array([1.0])],
                                             np.array([0.0, 1.0, 2.0]), n_boot=200)
    assert frac.tolist() == [1.0, 0.25, 0.0]  # task means: (1, 1/2, 0) and (1, 0, 0)
    assert (lo <= frac).all() and (frac <= hi).all()


def _run_folder(root, name, run_id, rollouts, level):
    d = root / name
    d.mkdir(parents=True)
    pd.DataFrame({"env": "Hopper-v5", "algo": "ml-irl", "seed": 0, "run_id": run_id,
                  "step": [5000, 10000], "det_return": [level, level + 1]}).to_parquet(
        d / "curve.parquet")
    (d / "config.json").write_text(json.dumps({"steps": 10000, "loop": {"rollouts": rollouts}}))
    (d / "status.json").write_text(json.dumps({"state": "done"}))


def test_two_configurations_of_one_seed_stay_two_named_lines(tmp_path):
    _run_folder(tmp_path / "res", "a", "aaaa", 10, 100.0)
    _run_folder(tmp_path / "res", "b", "bbbb", 5, 900.0)
    s = build_report([tmp_path / "res"], tmp_path / "rep", normalize="expert", n_boot=20,
                     expert_dir=tmp_path)
    final = pd.read_csv(s.tables["final_scores"])
    assert sorted(final["method"]) == ["ml-irl {rollouts=10}", "ml-irl {rollouts=5}"]
    assert any("kept as separate lines, differing in loop.rollouts" in w for w in s.warnings)
    md = s.report_md.read_text()
    assert "fewer than 3 seeds" in md



def _study_run(root, name, algo, run_id, level, config, seed=0):
    """One run folder as `soar run` writes it: ML-IRL(+soar) with the given config.json."""
    d = root / name
    d.mkdir(parents=True)
    soar = algo.endswith("+soar")
    pd.DataFrame({"env": "Hopper-v5", "algo": algo, "base_algo": "ml-irl", "soar": soar,
                  "critics": 4 if soar else 1, "clip": 50.0 if soar else 0.0, "experts": 16,
                  "critic_reward": "learned", "seed": seed, "run_id": run_id,
                  "step": [5000, 10000], "det_return": [level, level + 1]}).to_parquet(
        d / "curve.parquet")
    (d / "config.json").write_text(json.dumps({"algo": algo, "soar": soar, "seed": seed,
                                               "sac": {"critics": 4 if soar else 1,
                                                       "sigma": 50 if soar else 0.0},
                                               **config}))
    (d / "status.json").write_text(json.dumps({"state": "done"}))


def test_remedy_lines_stay_apart_and_soar_pairs_with_its_own_configuration(tmp_path):
    """The honest study's folder: ML-IRL from before the remedies existed (its config.json lacks
    their fields), three remedies of ML-IRL alone at another budget, and ML-IRL+SOAR. Each
    remedy is its own line named by what it turns on; +soar pairs with the plain ML-IRL only; the
    paper's curve is matched to the plain methods only."""
    res = tmp_path / "res"
    _study_run(res, "base", "ml-irl", "b0", 100.0, {"steps": 10000})
    for k, field in enumerate(({"loop": {"absorbing": True}},
                               {"method": {"reward_center": True}},
                               {"method": {"reward_zero_init": True}})):
        off = {"loop": {"absorbing": False}, "method": {"reward_center": False,
                                                        "reward_zero_init": False}}
        cfg = {"steps": 5000, "loop": {**off["loop"], **field.get("loop", {})},
               "method": {**off["method"], **field.get("method", {})}}
        _study_run(res, f"remedy{k}", "ml-irl", f"m{k}", 200.0 + k, cfg)
    _study_run(res, "soar", "ml-irl+soar", "s0", 300.0,  # expert_data: recorded since (not "")
               {"steps": 10000, "expert_data": "d3394b73f710", "loop": {"absorbing": False},
                "method": {"reward_center": False, "reward_zero_init": False}})
    ref_table(tmp_path / "ref.parquet", steps=range(0, 10_000, 5000))
    s = build_report([res], tmp_path / "rep", normalize="expert", n_boot=20,
                     expert_dir=tmp_path, reference=tmp_path / "ref.parquet")
    final = pd.read_csv(s.tables["final_scores"])
    assert sorted(final["method"]) == [
        "ml-irl {absorbing=True, steps=5000}", "ml-irl {reward_center=True, steps=5000}",
        "ml-irl {reward_zero_init=True, steps=5000}", "ml-irl {steps=10k}",
        "ml-irl+soar {steps=10k}"]
    poi = pd.read_csv(s.tables["probability_of_improvement"])
    assert set(poi["baseline"]) == {"ml-irl {steps=10k}"}
    vs = pd.read_csv(s.tables["vs_reference"])
    assert vs["ours_mean"].tolist() == [101.0]  # the plain ML-IRL alone (at its last step)
