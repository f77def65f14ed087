"""soar_core.report.figures read through the figures' matplotlib objects (issue 25): colours,
bands, smoothing, normalisation and layout. Lines carry a ``gid`` ("mean|<method>",
"band|<method>", "seed|<method>|<seed>", "raw|<method>", "paper|<label>") that these tests
find them by."""

from __future__ import annotations

import colorsys
import itertools

import matplotlib.colors
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from soar_core.report import figures as rf
from soar_core.report.build import build_report
from soar_core.report.data import _curve_matrix, _prepare
from soar_core.report.load import _clean
from soar_core.report.tables import _final_scores_table

STEPS = np.arange(5_000, 100_001, 5_000)
ENVS = ("Ant-v5", "HalfCheetah-v5", "Hopper-v5", "Humanoid-v5", "Walker2d-v5", "Swimmer-v5")
SCORES = {e: (3000.0, 0.0) for e in ENVS}


def rows(env: str, algo: str, seed: int, values, steps=STEPS, **extra) -> pd.DataFrame:
    return pd.DataFrame({"env": env, "algo": algo, "seed": seed, "step": steps,
                         "det_return": np.asarray(values, dtype=float), **extra})


def make_data(frames: list[pd.DataFrame], mode: str = "d4rl"):
    warnings: list[str] = []
    df = _clean(pd.concat(frames, ignore_index=True), warnings)
    scores = {e: s for e, s in SCORES.items() if e in set(df["env"])}
    return _prepare(df, scores, {e: "test" for e in scores}, mode, warnings)


def noisy(seed: int, level: float = 1000.0, spread: float = 600.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return level * STEPS / STEPS[-1] + rng.normal(0, spread, STEPS.size)


def variants_frames(seeds: int = 3, env: str = "Hopper-v5") -> list[pd.DataFrame]:
    """ml-irl and ml-irl+soar, each with env- and learned-reward critics, and csil(+soar)."""
    out = []
    for seed in range(seeds):
        for algo, cr in itertools.product(("ml-irl", "ml-irl+soar"), ("env", "learned")):
            out.append(rows(env, algo, seed, noisy(seed + 10 * len(out)), critic_reward=cr))
        for algo in ("csil", "csil+soar"):
            out.append(rows(env, algo, seed, noisy(seed + 7), critic_reward="learned"))
    return out


def lines_by(fig, prefix: str) -> dict[str, object]:
    return {ln.get_gid().split("|", 1)[1]: ln for ax in fig.axes for ln in ax.get_lines()
            if (ln.get_gid() or "").startswith(prefix + "|")}


def bands_by(fig, prefix: str = "band") -> dict[str, object]:
    return {c.get_gid().split("|", 1)[1]: c for ax in fig.axes for c in ax.collections
            if (c.get_gid() or "").startswith(prefix + "|")}


def hex_of(artist) -> str:
    return matplotlib.colors.to_hex(artist.get_color())


def legend_texts(fig) -> list[str]:
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


# ----------------------------------------------------------------------------- colour


def test_methods_and_variants_have_different_colours() -> None:
    data = make_data(variants_frames())
    fig = rf.learning_curves_figure(data, smooth=0)
    means = lines_by(fig, "mean")
    assert len(means) == 6
    colours = {m: hex_of(ln) for m, ln in means.items()}
    assert len(set(colours.values())) == len(colours), colours
    # variants of one base differ in marker and dash pattern as well (other bases: by hue)
    family = [m for m in means if m.startswith("ml-irl")]
    assert len({means[m].get_marker() for m in family}) == 4
    assert len({str(means[m]._unscaled_dash_pattern) for m in family}) == 4
    # X+soar: X's hue, darker; each base its own hue
    for plain, soar in (("ml-irl [env-reward critics]", "ml-irl+soar [env-reward critics]"),
                        ("csil", "csil+soar")):
        hp, lp, _ = colorsys.rgb_to_hls(*matplotlib.colors.to_rgb(colours[plain]))
        hs, ls_, _ = colorsys.rgb_to_hls(*matplotlib.colors.to_rgb(colours[soar]))
        assert abs(hp - hs) < 0.02 and ls_ < lp
    h_mlirl = colorsys.rgb_to_hls(*matplotlib.colors.to_rgb(colours["ml-irl [env-reward critics]"]))
    h_csil = colorsys.rgb_to_hls(*matplotlib.colors.to_rgb(colours["csil"]))
    assert abs(h_mlirl[0] - h_csil[0]) > 0.1


def test_legend_names_what_differs_and_is_shared() -> None:
    data = make_data(variants_frames())
    fig = rf.learning_curves_figure(data, smooth=0)
    texts = legend_texts(fig)
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    assert any(t.startswith("ml-irl [learned-reward critics]") for t in texts), texts
    assert any(t.startswith("ml-irl [env-reward critics]") for t in texts), texts
    assert any(t.startswith("csil (n=3)") for t in texts), texts  # no variants: no tag


def test_paper_curves_one_grey_per_method_labelled() -> None:
    data = make_data(variants_frames())
    ref = {}
    for m, level in (("ml-irl [env-reward critics]", 500.0), ("ml-irl", 500.0),
                     ("ml-irl+soar [env-reward critics]", 900.0)):
        ref[("Hopper-v5", m)] = pd.DataFrame({"step": STEPS, "mean": level + 0 * STEPS,
                                              "std": 50.0, "n": 5})
    fig = rf.learning_curves_figure(data, ref, smooth=0)
    paper = lines_by(fig, "paper")
    assert set(paper) == {"paper: ml-irl", "paper: ml-irl+soar"}  # variants share one curve
    greys = [matplotlib.colors.to_rgb(ln.get_color()) for ln in paper.values()]
    assert all(max(c) - min(c) < 1e-9 for c in greys) and len(set(greys)) == 2
    ours = {hex_of(ln) for ln in lines_by(fig, "mean").values()}
    assert not ours & {matplotlib.colors.to_hex(c) for c in greys}
    assert any(t.startswith("paper: ml-irl+soar") for t in legend_texts(fig))


# ----------------------------------------------------------------------------- bands


def _band_extent(coll) -> tuple[np.ndarray, np.ndarray]:
    v = np.concatenate([p.vertices for p in coll.get_paths()])
    return v[:, 0], v[:, 1]


@pytest.mark.parametrize("smooth", [0, 3])
def test_band_never_leaves_the_range_of_its_seeds(smooth: int) -> None:
    # three seeds far apart at a few steps: a t band from 3 seeds would reach far beyond them
    frames = []
    for seed, level in enumerate((0.0, 100.0, 3000.0)):
        frames.append(rows("Hopper-v5", "ml-irl", seed, level + 0 * STEPS))
    data = make_data(frames)
    fig = rf.learning_curves_figure(data, smooth=smooth)
    band = bands_by(fig)["ml-irl"]
    x, y = _band_extent(band)
    grid, mat = _curve_matrix(rf._smoothed(data, smooth).group("Hopper-v5", "ml-irl"),
                              common=False, value="raw")
    col = np.searchsorted(grid, x)
    assert np.all(y >= mat.min(axis=0)[col] - 1e-9) and np.all(y <= mat.max(axis=0)[col] + 1e-9)
    assert y.max() - y.min() > 100  # a real band, not a line


def test_bootstrap_band_bounded_with_missing_seeds() -> None:
    rng = np.random.default_rng(0)
    mat = rng.normal(0, 1000, size=(4, 30))
    mat[0, 20:] = np.nan  # a partial run
    mean, lo, hi, n = rf.bootstrap_band(mat, n_boot=500)
    assert np.all(lo >= np.nanmin(mat, axis=0) - 1e-9)
    assert np.all(hi <= np.nanmax(mat, axis=0) + 1e-9)
    assert np.all(lo <= mean + 1e-9) and np.all(mean <= hi + 1e-9)
    assert list(n[[0, 25]]) == [4, 3]


def test_fewer_than_three_seeds_are_thin_lines_without_band() -> None:
    data = make_data([rows("Hopper-v5", "ml-irl", s, noisy(s)) for s in range(2)]
                     + [rows("Hopper-v5", "csil", s, noisy(s)) for s in range(3)])
    fig = rf.learning_curves_figure(data, smooth=0)
    assert set(bands_by(fig)) == {"csil"}
    seeds = lines_by(fig, "seed")
    assert sorted(seeds) == ["ml-irl|0", "ml-irl|1"]
    assert all(ln.get_linewidth() < lines_by(fig, "mean")["ml-irl"].get_linewidth()
               for ln in seeds.values())


# ----------------------------------------------------------------------------- smoothing


def test_smoothing_window_and_raw_mean_behind() -> None:
    v = np.array([0.0, 3.0, 0.0, 3.0, 0.0, 3.0])
    np.testing.assert_allclose(rf.smooth_values(v, 3), [1.5, 1.0, 2.0, 1.0, 2.0, 1.5])
    np.testing.assert_array_equal(rf.smooth_values(v, 0), v)
    # a run with fewer evaluations than the window (one just started beside long ones) keeps its
    # length: each point the mean of the evaluations the window holds
    np.testing.assert_allclose(rf.smooth_values(np.array([1.0, 3.0]), 7), [2.0, 2.0])
    np.testing.assert_allclose(rf.smooth_values(np.array([0.0, 3.0, 6.0]), 5), [3.0, 3.0, 3.0])
    data = make_data([rows("Hopper-v5", "ml-irl", s, noisy(s)) for s in range(3)])
    raw_fig = rf.learning_curves_figure(data, smooth=0)
    fig = rf.learning_curves_figure(data, smooth=5)
    raw_mean = lines_by(raw_fig, "mean")["ml-irl"].get_ydata()
    np.testing.assert_allclose(lines_by(fig, "mean")["ml-irl"].get_ydata(),
                               np.mean([rf.smooth_values(r.raw, 5)
                                        for r in data.group("Hopper-v5", "ml-irl")], axis=0))
    np.testing.assert_allclose(lines_by(fig, "raw")["ml-irl"].get_ydata(), raw_mean)
    assert not lines_by(raw_fig, "raw")  # --smooth 0: raw, nothing behind
    assert "moving average over 5 evaluations" in fig.get_suptitle()
    assert "raw" in raw_fig.get_suptitle()


def test_a_run_shorter_than_the_window_is_drawn_beside_long_ones() -> None:
    """A seed just started (2 evaluations) beside finished ones, smoothed over 7: its smoothed
    curve keeps its own 2 steps (the report once failed here: "fp and xp are not of the same
    length")."""
    frames = [rows("Hopper-v5", "ml-irl", s, noisy(s)) for s in range(2)]
    frames.append(rows("Hopper-v5", "ml-irl", 2, [100.0, 300.0], steps=STEPS[:2]))
    data = make_data(frames)
    fig = rf.learning_curves_figure(data, smooth=7)
    mean = lines_by(fig, "mean")["ml-irl"]
    assert len(mean.get_xdata()) == STEPS.size
    short = [r for r in rf._smoothed(data, 7).group("Hopper-v5", "ml-irl") if r.seed == 2][0]
    assert short.raw.size == 2


def test_partial_runs_are_drawn_dotted_beside_the_mean_of_the_complete_ones() -> None:
    """The seed mean and band are over the complete seeds only (a mean over a changing set of
    seeds jumps where a partial one ends); a partial seed is a dotted line of its own, named in
    the legend and the title. With no complete seed, all are in the mean, and the legend calls
    that mean provisional (the report's word for scores of unfinished runs)."""
    frames = [rows("Hopper-v5", "ml-irl", s, noisy(s)) for s in range(3)]
    frames.append(rows("Hopper-v5", "ml-irl", 3, np.full(8, 5000.0), steps=STEPS[:8]))
    data = make_data(frames)
    fig = rf.learning_curves_figure(data, smooth=0)
    complete = [r.raw for r in data.group("Hopper-v5", "ml-irl") if r.seed < 3]
    np.testing.assert_allclose(lines_by(fig, "mean")["ml-irl"].get_ydata(),
                               np.mean(complete, axis=0))
    dotted = [ln for ln in fig.axes[0].get_lines() if str(ln.get_gid()).startswith("partial|")]
    assert [ln.get_gid() for ln in dotted] == ["partial|ml-irl|3"]
    np.testing.assert_allclose(dotted[0].get_ydata(), 5000.0)
    assert "dotted = partial runs" in fig.get_suptitle()
    assert any("n=3, +1 partial" in t.get_text() for t in fig.legends[0].get_texts())
    only_partial = make_data([rows("Hopper-v5", "ml-irl", 0, noisy(0)[:8], steps=STEPS[:8],
                                   run_budget=float(STEPS[-1])),  # 8 evaluations of its budget
                              rows("Hopper-v5", "ml-irl+soar", 0, noisy(1))])
    fig = rf.learning_curves_figure(only_partial, smooth=0)
    assert "dotted" not in fig.get_suptitle()
    legend = [t.get_text() for t in fig.legends[0].get_texts()]  # a partial mean is said so
    assert "ml-irl (n=1 provisional)" in legend and "ml-irl+soar (n=1)" in legend
    fig = rf.iqm_figure(only_partial, _final_scores_table(only_partial, 20, 0))
    ticks = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert ticks == ["ml-irl (1\u00a0env, provisional)", "ml-irl+soar (1\u00a0env)"]
    for fig in (rf.profile_figure(only_partial, n_boot=20, seed=0),
                rf.average_figure(only_partial, n_boot=20, seed=0)):  # every figure says so
        legend = [t.get_text() for t in fig.legends[0].get_texts()]
        assert "ml-irl (1 run, provisional)" in legend and "ml-irl+soar (1 run)" in legend
    poi = pd.DataFrame({"env": ["all"], "method": ["ml-irl+soar"], "baseline": ["ml-irl"],
                        "poi": [0.6], "ci_low": [0.4], "ci_high": [0.8]})
    (tick,) = [t.get_text() for t in rf.poi_figure(only_partial, poi).axes[0].get_yticklabels()]
    assert tick.replace("\n", " ") == "P(ml-irl+soar > ml-irl) (provisional)"


def test_default_smoothing_depends_on_curve_length() -> None:
    def data_of(n: int):
        steps = np.arange(1, n + 1) * 1000
        return make_data([rows("Hopper-v5", "ml-irl", 0, np.zeros(n), steps=steps)])

    assert rf.resolve_smooth(data_of(10), None) == 0  # short curves stay raw
    assert rf.resolve_smooth(data_of(20), None) == 3
    assert rf.resolve_smooth(data_of(200), None) == 21
    assert rf.resolve_smooth(data_of(200), 0) == 0
    assert rf.resolve_smooth(data_of(200), 7) == 7


def test_cli_smooth_option(tmp_path, monkeypatch) -> None:
    from soar_cli.app import app

    windows = []
    real = rf.learning_curves_figure

    def spy(data, refcurves=None, smooth=0, normalized=False, ref_name="paper"):
        windows.append(smooth)
        return real(data, refcurves, smooth, normalized, ref_name)

    monkeypatch.setattr(rf, "learning_curves_figure", spy)
    pd.concat([rows("Hopper-v5", "ml-irl", s, noisy(s)) for s in range(3)]).to_csv(
        tmp_path / "r.csv", index=False)
    runner = CliRunner()
    res = runner.invoke(app, ["report", str(tmp_path / "r.csv"), "--out", str(tmp_path / "o"),
                              "--smooth", "5", "--n-boot", "20"])
    assert res.exit_code == 0, res.output
    assert windows == [5]  # the figure is drawn with the window asked for
    assert "moving average over 5 evaluations" in (tmp_path / "o" / "report.md").read_text()
    bad = runner.invoke(app, ["report", str(tmp_path / "r.csv"), "--out", str(tmp_path / "o"),
                              "--smooth", "-1"])
    assert bad.exit_code == 2


# ----------------------------------------------------------------------------- normalisation


def test_curves_normalised_only_when_asked() -> None:
    data = make_data([rows("Hopper-v5", "ml-irl", s, 1500.0 + 0 * STEPS) for s in range(3)])
    raw = rf.learning_curves_figure(data, smooth=0)
    norm = rf.learning_curves_figure(data, smooth=0, normalized=True)
    assert raw.axes[0].get_ylabel() == "return (raw)"
    assert norm.axes[0].get_ylabel() == "d4rl-normalised return"
    np.testing.assert_allclose(lines_by(raw, "mean")["ml-irl"].get_ydata(), 1500.0)
    np.testing.assert_allclose(lines_by(norm, "mean")["ml-irl"].get_ydata(), 0.5)
    expert = [ln for ln in norm.axes[0].get_lines() if not ln.get_gid()]
    assert any(np.allclose(ln.get_ydata(), 1.0) for ln in expert)  # expert line at 1


def test_report_draws_normalised_curves_when_normalize_is_given(tmp_path, monkeypatch) -> None:
    seen = []
    real = rf.learning_curves_figure

    def spy(*args, **kwargs):
        seen.append(kwargs.get("normalized", args[3] if len(args) > 3 else False))
        return real(*args, **kwargs)

    monkeypatch.setattr(rf, "learning_curves_figure", spy)
    pd.concat([rows("Hopper-v5", "ml-irl", s, noisy(s)) for s in range(3)]).to_csv(
        tmp_path / "r.csv", index=False)
    build_report([tmp_path / "r.csv"], tmp_path / "a", n_boot=20)
    build_report([tmp_path / "r.csv"], tmp_path / "b", normalize="expert", n_boot=20)
    assert seen == [False, True]
    assert "expert-normalised" in (tmp_path / "b" / "report.md").read_text()


# ----------------------------------------------------------------------------- layout


@pytest.mark.parametrize("n_envs", [1, 2, 3, 4, 5, 6])
def test_number_of_panels_is_number_of_envs(n_envs: int) -> None:
    frames = [rows(env, "ml-irl", s, noisy(s)) for env in ENVS[:n_envs] for s in range(3)]
    fig = rf.learning_curves_figure(make_data(frames), smooth=0)
    assert len(fig.axes) == n_envs
    assert sorted(ax.get_title() for ax in fig.axes) == sorted(ENVS[:n_envs])
    assert len(fig.legends) == 1


def test_one_env_is_not_a_small_axes_in_a_wide_canvas() -> None:
    data = make_data(variants_frames())
    fig = rf.learning_curves_figure(data, smooth=0)
    fig.canvas.draw()
    ax_box = fig.axes[0].get_window_extent()
    whole = fig.get_tightbbox(fig.canvas.get_renderer())
    assert ax_box.width / (whole.width * fig.dpi) > 0.6  # tightbbox is in inches


def test_profile_tau_range_from_the_data() -> None:
    frames = [rows("Hopper-v5", "ml-irl", s, (600.0 + 300 * s) + 0 * STEPS) for s in range(3)]
    fig = rf.profile_figure(make_data(frames), n_boot=50, seed=0)
    lo, hi = fig.axes[0].get_xlim()
    assert 0.15 <= lo < 0.2 and 0.4 < hi <= 0.45  # scores 0.2 .. 0.4 (of expert 3000)


def test_long_labels_wrapped_in_probability_of_improvement() -> None:
    data = make_data(variants_frames())
    long_m = "ml-irl+soar [learned-reward critics]"
    poi = pd.DataFrame({"env": ["all"], "method": ["ml-irl+soar"], "baseline": ["ml-irl"],
                        "poi": [0.6], "ci_low": [0.4], "ci_high": [0.8]})
    fig = rf.poi_figure(data, poi)
    (label,) = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert "\n" in label and max(len(line) for line in label.split("\n")) <= 34
    assert label.replace("\n", " ").startswith(f"P({long_m} >")


def test_average_only_over_methods_on_every_env() -> None:
    frames = [rows(env, "csil", s, noisy(s)) for env in ("Hopper-v5", "Ant-v5") for s in range(3)]
    frames += [rows("Hopper-v5", "gail", s, noisy(s)) for s in range(3)]
    notes: list[str] = []
    fig = rf.average_figure(make_data(frames), n_boot=50, seed=0, notes=notes)
    assert set(lines_by(fig, "mean")) == {"csil"}
    note = [leg.get_title().get_text() for leg in fig.legends
            if leg.get_title().get_gid() == "left-out"]
    assert note and "gail" in note[0].replace("\n", " ")
    assert notes and "gail" in notes[0]
    assert "Ant-v5, Hopper-v5" in fig.axes[0].get_title()


def test_a_remedy_variant_does_not_take_its_methods_colour_or_a_dotted_line() -> None:
    """The honest study's figure: ML-IRL at two budgets, ML-IRL another way at the larger one
    (here another ensemble, whose label sorts first) and ML-IRL+SOAR at the larger one. The
    paper-way ML-IRL lines come first (the shorter one takes the base colour), ML-IRL+SOAR takes
    the hue of the ML-IRL it pairs with, the other way a hue of its own; no mean line is dotted
    (dotted: partial runs and references)."""
    frames, configs = [], {}
    for seed in range(3):
        for algo, rid, cfg in (("ml-irl", f"b{seed}", {"steps": 300_000}),
                               ("ml-irl", f"c{seed}", {"steps": 100_000}),
                               ("ml-irl", f"a{seed}", {"steps": 300_000, "sac.ensemble": "dropout"}),
                               ("ml-irl+soar", f"s{seed}", {"steps": 300_000, "sac.critics": 4})):
            frames.append(rows("Hopper-v5", algo, seed, noisy(seed), run_id=rid))
            configs[rid] = {"algo": algo, "seed": seed, **cfg}
    warnings: list[str] = []
    df = _clean(pd.concat(frames, ignore_index=True), warnings, configs)
    data = _prepare(df, {"Hopper-v5": SCORES["Hopper-v5"]}, {"Hopper-v5": "test"}, "d4rl",
                    warnings)
    means = lines_by(rf.learning_curves_figure(data, smooth=0), "mean")
    short, plain, other, soar = ("ml-irl {steps=100k}", "ml-irl {steps=300k}",
                                 "ml-irl {ensemble=dropout, steps=300k}",
                                 "ml-irl+soar {steps=300k}")
    assert set(means) == {short, plain, other, soar}, set(means)
    assert hex_of(means[short]) == rf.PALETTE[0].lower()
    hue = {m: colorsys.rgb_to_hls(*matplotlib.colors.to_rgb(hex_of(ln)))[0]
           for m, ln in means.items()}
    assert abs(hue[soar] - hue[plain]) < 0.02 < abs(hue[soar] - hue[short])
    assert min(abs(hue[other] - hue[m]) for m in (short, plain)) > 0.02
    for m, ln in means.items():
        _, seq = ln._unscaled_dash_pattern
        assert seq is None or max(seq[::2]) > 2, (m, seq)
