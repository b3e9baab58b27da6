"""Figures: valid PNG files, and the plotted data read back from the artists equals the Trace."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from trapctl import plots  # noqa: E402
from trapctl.errors import OutputError  # noqa: E402
from trapctl.metrics import ise  # noqa: E402
from trapctl.closedloop import simulate  # noqa: E402
from trapctl.trace import Trace  # noqa: E402

from conftest import paper_experiment  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def traces() -> dict[str, Trace]:
    # The Pioneer plant, so the robot's achieved velocity differs from the applied command, and
    # the start of the eight, where C1 clips W and C3 clips V (commanded ≠ applied).
    out = {}
    for label, variant in (("C1", "c1"), ("C3", "c3"), ("tanh", "tanh")):
        out[label] = simulate(paper_experiment("eight", controller={"variant": variant},
                                               model="pioneer3at", duration=20.0))
    return out


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, read by hand (no imaging library)."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def lines_by_gid(fig) -> dict[str, Line2D]:  # type: ignore[no-untyped-def]
    return {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}


def xy(line: Line2D) -> np.ndarray:
    return np.asarray(line.get_xydata(), dtype=np.float64)


# --- files ---------------------------------------------------------------------------------


@pytest.mark.slow  # every figure drawn (~2.5 s); the fast figure tests stay
def test_plot_run_writes_valid_pngs(traces: dict[str, Trace], tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    files = plots.plot_run(traces["C1"], tmp_path / "c1")
    assert [f.name for f in files] == list(plots.RUN_FIGURES)
    for f in files:
        w, h = png_size(f)
        assert w > 400 and h > 300
        img = mpimg.imread(f)  # decoded by an independent reader (Pillow)
        assert img.shape[:2] == (h, w)
        assert float(np.std(img)) > 0.01  # not a blank image
    # no gains for C3: that figure is left out rather than drawn flat at zero
    files3 = plots.plot_run(traces["C3"], tmp_path / "c3")
    assert [f.name for f in files3] == list(plots.RUN_FIGURES[:3])


def test_plot_comparison_writes_valid_pngs(traces: dict[str, Trace], tmp_path: Path) -> None:
    files = plots.plot_comparison(traces, tmp_path / "cmp" / "nested")
    assert [f.name for f in files] == list(plots.COMPARISON_FIGURES)
    for f in files:
        assert f.parent == tmp_path / "cmp" / "nested"
        w, h = png_size(f)
        assert w > 400 and h > 300


def test_png_size_follows_dpi(traces: dict[str, Trace], tmp_path: Path) -> None:
    fig = plots.figure_error_component(traces, "x")
    wi, hi = fig.get_size_inches()
    path = plots.plot_error_component(traces, tmp_path / "ex.png", "x")
    assert png_size(path) == (round(wi * plots.DPI), round(hi * plots.DPI))


def test_unwritable_path_is_an_output_error(traces: dict[str, Trace], tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match="cannot"):
        plots.plot_ise(traces, blocker / "ise.png")
    with pytest.raises(OutputError, match="cannot create"):
        plots.plot_run(traces["C1"], blocker / "sub")


# --- data read back from the artists ---------------------------------------------------------


def test_paths_figure_data(traces: dict[str, Trace]) -> None:
    fig = plots.figure_paths(traces)
    lines = lines_by_gid(fig)
    ref = traces["C1"]
    # one shared reference (same scenario), exactly the sampled reference
    refs = [g for g in lines if g.startswith("reference/")]
    assert refs == ["reference/reference"]
    assert np.array_equal(xy(lines["reference/reference"]), np.column_stack([ref.x_ref, ref.y_ref]))
    assert np.array_equal(xy(lines["reference_start/reference"]), [[ref.x_ref[0], ref.y_ref[0]]])
    for label, tr in traces.items():
        assert np.array_equal(xy(lines[f"robot/{label}"]), np.column_stack([tr.x, tr.y]))
        assert np.array_equal(xy(lines[f"robot_start/{label}"]), [[tr.x[0], tr.y[0]]])
    (ax,) = fig.axes
    assert ax.get_aspect() == 1.0  # equal axes
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert "robot C1" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_paths_figure_keeps_distinct_references_apart(traces: dict[str, Trace]) -> None:
    other = simulate(paper_experiment("circle-r2", controller={"variant": "c3"}, duration=20.0))
    data = plots.prepare_paths({"eight": traces["C1"], "circle": other})
    assert list(data["references"]) == ["reference (eight)", "reference (circle)"]
    assert np.array_equal(data["references"]["reference (circle)"][0], other.x_ref)


def test_errors_figure_data(traces: dict[str, Trace]) -> None:
    tr = traces["C1"]
    lines = lines_by_gid(plots.figure_errors(tr))  # a single Trace is labelled by its variant
    assert np.array_equal(xy(lines["abs_e_x/C1"]), np.column_stack([tr.t, np.abs(tr.x_ref - tr.x)]))
    assert np.array_equal(xy(lines["abs_e_y/C1"]), np.column_stack([tr.t, np.abs(tr.y_ref - tr.y)]))
    assert np.array_equal(xy(lines["e_norm/C1"]), np.column_stack([tr.t, np.hypot(tr.e_x, tr.e_y)]))


@pytest.mark.parametrize("component", ["x", "y"])
def test_error_component_figure_data(traces: dict[str, Trace], component: str) -> None:
    fig = plots.figure_error_component(traces, component)
    lines = lines_by_gid(fig)
    assert len(lines) == len(traces)
    for label, tr in traces.items():
        err = tr.x_ref - tr.x if component == "x" else tr.y_ref - tr.y
        assert np.array_equal(xy(lines[f"abs_e_{component}/{label}"]), np.column_stack([tr.t, np.abs(err)]))
    assert fig.axes[0].get_ylabel() == f"|e_{component}| [m]"
    with pytest.raises(ValueError, match="component"):
        plots.figure_error_component(traces, "z")


def test_velocities_figure_data(traces: dict[str, Trace]) -> None:
    tr = traces["C1"]
    lines = lines_by_gid(plots.figure_velocities({"C1": tr}))
    for q in ("v", "w"):
        for series in (f"{q}_cmd", q, f"{q}_robot", f"{q}_ref"):
            assert np.array_equal(xy(lines[f"{series}/C1"]), np.column_stack([tr.t, getattr(tr, series)])), series
    # the figure shows all three, and they differ (a test of the fixture, so the checks above
    # could tell the series apart)
    assert not np.array_equal(tr.w_cmd, tr.w) and not np.array_equal(tr.w, tr.w_robot)
    lim = tr.experiment.limits
    # A limit is drawn on each side the data reaches: V of the eight is >= 0 (only +V_max),
    # W turns both ways (both).
    assert np.min(tr.v) >= 0 and np.min(tr.w) < 0 < np.max(tr.w)
    for q, limit, signs in (("V", lim.v_max, "+"), ("W", lim.w_max, "+-")):
        for s in signs:
            ys = xy(lines[f"limit/{q}/{s}"])[:, 1]
            assert np.all(ys == (1.0 if s == "+" else -1.0) * limit)
            assert lines[f"limit/{q}/{s}"].get_linestyle() == "--"
    assert "limit/V/-" not in lines
    with pytest.raises(ValueError, match="one run"):
        plots.figure_velocities(traces)


def test_velocity_comparison_figure_data(traces: dict[str, Trace]) -> None:
    fig = plots.figure_velocity_comparison(traces)
    lines = lines_by_gid(fig)
    for label, tr in traces.items():
        # commanded (before clipping), applied and achieved, per controller (issue 9)
        for q in ("v", "w"):
            for series in (f"{q}_cmd", q, f"{q}_robot"):
                assert np.array_equal(xy(lines[f"{series}/{label}"]), np.column_stack([tr.t, getattr(tr, series)]))
    assert np.all(xy(lines["limit/W/-"])[:, 1] == -0.5)
    # one row per controller, V and W side by side, one y scale per column
    assert len(fig.axes) == 2 * len(traces)
    assert len({ax.get_ylim() for ax in fig.axes[0::2]}) == 1 and len({ax.get_ylim() for ax in fig.axes[1::2]}) == 1


def test_gains_figure_data(traces: dict[str, Trace]) -> None:
    fig = plots.figure_gains(traces)
    lines = lines_by_gid(fig)
    tr = traces["C1"]
    assert np.array_equal(xy(lines["k_v/C1"]), np.column_stack([tr.t, tr.k_v]))
    assert np.array_equal(xy(lines["k_w/C1"]), np.column_stack([tr.t, tr.k_w]))
    assert "k_v/C3" not in lines and "k_v/tanh" not in lines  # no gains: left out
    kmin, kmax = tr.experiment.controller.k_bounds
    assert np.all(xy(lines["k_bound/min/0"])[:, 1] == kmin)
    assert np.all(xy(lines["k_bound/max/0"])[:, 1] == kmax)
    with pytest.raises(ValueError, match="gains"):
        plots.figure_gains({"C3": traces["C3"]})


def test_ise_figure_bar_heights(traces: dict[str, Trace]) -> None:
    fig = plots.figure_ise(traces)
    (ax,) = fig.axes
    bars = {p.get_gid(): p for p in ax.patches if isinstance(p, Rectangle) and p.get_gid()}
    assert set(bars) == {f"ise/{k}" for k in traces}
    for label, tr in traces.items():
        expected = tr.experiment.sample_time * float(np.sum(tr.e_x**2 + tr.e_y**2))  # eq. (28)
        assert bars[f"ise/{label}"].get_height() == ise(tr)
        assert bars[f"ise/{label}"].get_height() == pytest.approx(expected, rel=1e-12)
    assert plots.prepare_ise(traces) == {k: ise(tr) for k, tr in traces.items()}


def test_ise_bars_are_in_rank_order(traces: dict[str, Trace]) -> None:
    # insertion order worst first: the bars must still go lowest ISE first
    worst_first = dict(sorted(traces.items(), key=lambda kv: -ise(kv[1])))
    ranked = sorted(traces, key=lambda k: ise(traces[k]))
    assert ranked != list(worst_first)
    (ax,) = plots.figure_ise(worst_first).axes
    assert [t.get_text() for t in ax.get_xticklabels()] == ranked
    bars = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_gid()]
    assert [b.get_gid() for b in sorted(bars, key=lambda b: b.get_x())] == [f"ise/{k}" for k in ranked]


def test_a_tuned_bar_has_its_variants_colour_hatched(traces: dict[str, Trace]) -> None:
    both = {**traces, "C3*": traces["C3"]}
    (ax,) = plots.figure_ise(both).axes
    bars = {p.get_gid(): p for p in ax.patches if isinstance(p, Rectangle) and p.get_gid()}
    assert bars["ise/C3*"].get_facecolor() == bars["ise/C3"].get_facecolor()
    assert bars["ise/C3*"].get_hatch() and not bars["ise/C3"].get_hatch()
    others = [bars[f"ise/{k}"].get_facecolor() for k in traces if k != "C3"]
    assert bars["ise/C3"].get_facecolor() not in others and len(set(others)) == len(others)


def test_prepare_functions_return_the_trace_arrays(traces: dict[str, Trace]) -> None:
    tr = traces["C3"]
    vel = plots.prepare_velocities({"C3": tr})["C3"]
    for name in ("t", "v_cmd", "v", "v_robot", "v_ref", "w_cmd", "w", "w_robot", "w_ref"):
        assert vel[name] is getattr(tr, name)
    assert vel["v_max"] == tr.experiment.limits.v_max
    err = plots.prepare_errors(tr)["C3"]
    assert np.array_equal(err["abs_e_x"], np.abs(tr.e_x))
    with pytest.raises(ValueError, match="no traces"):
        plots.prepare_ise({})


# --- optional dependency ---------------------------------------------------------------------


def test_importing_plots_does_not_import_matplotlib() -> None:
    code = "import sys, trapctl.plots; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_missing_matplotlib_names_the_install_command(
    traces: dict[str, Trace], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    for name in ("matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg"):
        monkeypatch.setitem(sys.modules, name, None)  # makes `import matplotlib` fail
    with pytest.raises(plots.PlotDependencyError, match=r"pip install matplotlib"):
        plots.plot_run(traces["C1"], tmp_path)
    assert issubclass(plots.PlotDependencyError, ImportError)


# --- issue 9: e_θ, transient panels, axes scaled to the data, legends off the data, formats --


@pytest.fixture(scope="module")
def long_trace() -> Trace:
    # 40 s: long enough for the transient column (runs longer than 2 × 15 s)
    return simulate(paper_experiment("eight", controller={"variant": "c2"}, model="pioneer3at", duration=40.0))


def test_errors_figure_has_an_e_theta_panel(traces: dict[str, Trace]) -> None:
    tr = traces["C1"]
    fig = plots.figure_errors(tr)
    lines = lines_by_gid(fig)
    # θ_ref − θ wrapped to (−π, π], computed here independently with atan2
    d = tr.theta_ref - tr.theta
    wrapped = np.arctan2(np.sin(d), np.cos(d))
    got = xy(lines["e_theta/C1"])
    assert np.array_equal(got[:, 0], tr.t)
    assert np.allclose(got[:, 1], wrapped, atol=1e-12, rtol=0)
    assert float(np.max(np.abs(wrapped))) > 0.5  # the fixture does turn: the panel is not flat
    assert any("e_θ" in ax.get_ylabel() for ax in fig.axes)


def test_transient_panels_zoom_on_the_first_15_s(long_trace: Trace, traces: dict[str, Trace]) -> None:
    tr = long_trace
    first = tr.t <= 15.0
    for fig, gid, series in (
        (plots.figure_errors(tr), "e_norm/C2", tr.e_norm),
        (plots.figure_velocities(tr), "w/C2", tr.w),
        (plots.figure_error_component({"C2": tr}, "x"), "abs_e_x/C2", np.abs(tr.e_x)),
    ):
        lines = lines_by_gid(fig)
        zoom = lines[f"transient/{gid}"]
        assert np.array_equal(xy(zoom), np.column_stack([tr.t, series]))  # the same data, zoomed
        ax = zoom.axes
        assert ax.get_xlim() == (0.0, 15.0)
        lo, hi = ax.get_ylim()
        shown = series[first]
        assert lo <= float(np.min(shown)) and hi >= float(np.max(shown))
        assert lines[gid].axes.get_xlim()[1] >= float(tr.t[-1])  # the whole run beside it
    # a 20 s run has no transient column: it is all transient
    assert not [g for g in lines_by_gid(plots.figure_errors(traces["C1"])) if g.startswith("transient/")]


def test_velocity_axes_are_scaled_to_the_data_and_the_limits(long_trace: Trace) -> None:
    tr = long_trace
    fig = plots.figure_velocities(tr)
    lines = lines_by_gid(fig)
    v_ax, w_ax = lines["v/C2"].axes, lines["w/C2"].axes
    lim = tr.experiment.limits
    for ax, q, limit in ((v_ax, "v", lim.v_max), (w_ax, "w", lim.w_max)):
        lo, hi = ax.get_ylim()
        shown = np.concatenate([getattr(tr, q), getattr(tr, f"{q}_robot"), getattr(tr, f"{q}_ref")])
        assert lo <= float(np.min(shown)) and hi >= float(np.max(shown))  # every series fits
        assert hi >= limit  # and the limit it reaches
        # not more than the data, the reachable limits and the capped command ask for, +10 %
        cap = 1.6 * limit
        cmd = np.clip(getattr(tr, f"{q}_cmd"), -cap, cap)
        top = max(float(np.max(shown)), float(np.max(cmd)), limit)
        assert hi <= top + 0.1 * (top - lo)
    # V is never negative here: the axis is not symmetric, it stops just below 0
    assert float(np.min(tr.v)) >= 0.0 and float(np.min(tr.v_robot)) >= 0.0
    lo, hi = v_ax.get_ylim()
    assert -0.1 * hi < lo <= 0.0 < hi
    # the robot's achieved V overshoots V_max (the velocity loop), and the figure shows it
    assert float(np.max(tr.v_robot)) > lim.v_max >= float(np.max(tr.v))


def test_velocity_range_rule() -> None:
    lo, hi, signs = plots.velocity_range(0.5, [np.array([0.0, 0.2, 0.4])])
    assert signs == (1.0,) and lo < 0 < 0.5 < hi and lo > -0.1
    lo, hi, signs = plots.velocity_range(0.5, [np.array([-0.3, 0.1])], [np.array([17.0])])
    assert signs == (1.0, -1.0) and lo < -0.5 and 0.8 <= hi < 0.9  # the command capped at 1.6 × 0.5


def test_gains_legend_is_off_the_data(traces: dict[str, Trace]) -> None:
    fig = plots.figure_gains(traces)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert legends
    for ax in fig.axes:
        box = ax.get_window_extent(renderer)
        for leg in legends:
            assert not box.overlaps(leg.get_window_extent(renderer)), "legend drawn over the data"


@pytest.mark.parametrize("fmt, magic", [("svg", b"<?xml"), ("pdf", b"%PDF"), ("png", PNG_SIGNATURE)])
def test_formats_follow_the_suffix_and_are_reproducible(traces: dict[str, Trace], tmp_path: Path, fmt: str,
                                                        magic: bytes) -> None:
    a = plots.plot_ise(traces, tmp_path / f"a.{fmt}")
    b = plots.plot_ise(traces, tmp_path / f"b.{fmt}")
    assert a.read_bytes().startswith(magic)
    assert a.read_bytes() == b.read_bytes()  # no date, no random ids


def test_plot_run_names_files_by_format_and_refuses_unknown_ones(traces: dict[str, Trace], tmp_path: Path) -> None:
    assert [Path(n).with_suffix(".pdf").name for n in plots.RUN_FIGURES] == [
        "paths.pdf", "errors.pdf", "velocities.pdf", "gains.pdf"]
    with pytest.raises(ValueError, match="format"):
        plots.plot_run(traces["C1"], tmp_path / "c", fmt="bmp")
    assert not (tmp_path / "c").exists()  # refused before anything is written


def test_dpi_sets_the_png_resolution(traces: dict[str, Trace], tmp_path: Path) -> None:
    fig = plots.figure_ise(traces)
    wi, hi = fig.get_size_inches()
    path = plots.plot_ise(traces, tmp_path / "ise.png", dpi=50)
    assert png_size(path) == (round(wi * 50), round(hi * 50))


@pytest.mark.slow  # every figure drawn (~2.5 s); the fast figure tests stay
def test_plot_and_compare_take_format_and_dpi(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from trapctl.cli import app

    root = Path(__file__).resolve().parents[1]
    runner = CliRunner()
    r = runner.invoke(app, ["run", str(root / "configs" / "circle.yaml"), "--set", "duration=3",
                            "--out", str(tmp_path / "run"), "-q"])
    assert r.exit_code == 0, r.stderr
    r = runner.invoke(app, ["plot", str(tmp_path / "run"), "--dpi", "40", "--out", str(tmp_path / "png")])
    assert r.exit_code == 0, r.stderr
    assert png_size(tmp_path / "png" / "paths.png") == (9 * 40, 6 * 40)
    r = runner.invoke(app, ["compare", str(tmp_path / "run"), "--format", "pdf", "--out", str(tmp_path / "cmp")])
    assert r.exit_code == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "cmp").glob("*.pdf")) == sorted(
        Path(n).with_suffix(".pdf").name for n in plots.COMPARISON_FIGURES)
    for bad in (["--format", "bmp"], ["--dpi", "0"]):
        r = runner.invoke(app, ["plot", str(tmp_path / "run"), *bad, "--out", str(tmp_path / "bad")])
        assert r.exit_code == 2 and r.stderr.count("\n") == 1 and bad[0] in r.stderr
        assert not (tmp_path / "bad").exists()


def test_off_scale_commands_are_stated(traces: dict[str, Trace]) -> None:
    fig = plots.figure_velocity_comparison(traces)
    lines = lines_by_gid(fig)
    found = 0
    for label, tr in traces.items():
        for q in ("v", "w"):
            ax = lines[f"{q}/{label}"].axes
            lo, hi = ax.get_ylim()
            peak = float(np.max(np.abs(getattr(tr, f"{q}_cmd"))))
            notes = [t.get_text() for t in ax.texts if t.get_gid() == "off_scale_note"]
            if peak > max(hi, -lo):  # the command leaves the axis: the panel says how far
                assert notes == [f"commanded peak |{q.upper()}| = {peak:.3g} {'m/s' if q == 'v' else 'rad/s'}, off scale"]
                found += 1
            else:
                assert notes == []
    assert found >= 1  # C3 commands far more than V_max at the start of the eight


@pytest.mark.slow  # every figure drawn (~2.5 s); the fast figure tests stay
def test_plot_of_a_compare_folder_redraws_the_comparison(tmp_path: Path) -> None:
    """`trapctl plot` of a compare folder draws the comparison's figures again (the same bytes
    compare wrote), never single-run figures of its first controller over them."""
    from conftest import in_process

    (tmp_path / "s.yaml").write_text("name: s\nduration: 4\ntrajectory: {type: square}\nrobot: {model: kinematic}\n")
    assert in_process(["compare", "s.yaml", "--controllers", "c1,c2", "--out", "cmp", "-q"], tmp_path).exit_code == 0
    before = {p.name: p.read_bytes() for p in (tmp_path / "cmp").glob("*.png")}
    assert set(before) == set(plots.COMPARISON_FIGURE_FILES) & set(before) and "paths.png" in before
    r = in_process(["plot", "cmp"], tmp_path)
    assert r.exit_code == 0, r.stderr
    after = {p.name: p.read_bytes() for p in (tmp_path / "cmp").glob("*.png")}
    assert after == before  # redrawn identically; no gains.png or errors.png of one run


def test_several_scenarios_share_one_reference_legend_entry() -> None:
    ts = {s: simulate(paper_experiment(s, duration=3.0)) for s in ("circle-r1.5", "circle-r2", "circle-r2.5")}
    fig = plots.figure_paths(ts)
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert texts.count("references") == 1 and not any(t.startswith("reference (") for t in texts), texts
    assert len([ln for ln in fig.axes[0].lines if str(ln.get_gid()).startswith("reference/")]) == 3


def test_many_controllers_get_one_path_panel_each() -> None:
    """Seven controllers overlaid on one eight were a tangle of laps: one panel each, with
    the reference in every panel and the same scale; four or fewer stay overlaid."""
    from types import SimpleNamespace

    variants = ["c1", "c2", "c3", "c4", "euler", "tanh", "preview-gn"]
    ts = {v: simulate(paper_experiment("eight", duration=4.0, controller={"variant": v})) for v in variants}
    fig = plots.figure_paths(ts)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in shown] == variants
    for ax, v in zip(shown, variants):
        gids = {ln.get_gid() for ln in ax.lines}
        assert f"robot/{v}" in gids and any(str(g).startswith("reference/") for g in gids)
    assert len({ax.get_xlim() for ax in shown}) == 1 and len({ax.get_ylim() for ax in shown}) == 1
    assert len(plots.figure_paths({v: ts[v] for v in variants[:4]}).axes) == 1
    opt = SimpleNamespace(x=ts["c1"].x, y=ts["c1"].y, ise=1.0, converged=True)
    fig = plots.figure_optimum_path(ts, opt)
    assert all(any(str(ln.get_gid()).startswith("optimum") for ln in ax.lines) for ax in fig.axes if ax.get_visible())
