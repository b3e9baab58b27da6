"""report.html of a sweep and of a compare folder: self-contained, every row's data, the
statistic of one grid point over its seeds (checked against numpy and scipy directly), the
same bytes twice; and, in a real headless chromium (Debian's package), that the page renders
with no console error, no network request, the expected plots and table rows, and sorts on
a click.

The browser tests skip when chromium is not installed, except under CI (the environment
variable CI set), where they fail instead: CI must exercise them (.ci/run installs it).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import tempfile
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("plotly")

from scipy import stats as sps  # noqa: E402

from trapctl.closedloop import simulate  # noqa: E402
from trapctl.compare import REPORT_HTML, comparison_rows, write_report_html  # noqa: E402
from trapctl.spec import parse_spec  # noqa: E402
from trapctl.sweep.executors import run_one  # noqa: E402
from trapctl.sweep.expand import expand  # noqa: E402
from trapctl.sweep.html import axis_slices, heatmap_panels, sweep_report_html, write_html  # noqa: E402
from trapctl.sweep.model import SweepFile  # noqa: E402
from trapctl.sweep.stats import PLOTTED  # noqa: E402
from trapctl.sweep.store import table_rows  # noqa: E402

CIRCLE = {"type": "circle", "radius": 1.0, "speed": 0.3}
SQUARE = {"type": "square", "side": 1.5, "speed": 0.3, "start": [0.5, 0.5]}
SWEEP: dict[str, Any] = {
    "name": "tiny",
    "base": {
        "name": "tiny-base",
        "duration": 4.0,
        "trajectory": CIRCLE,
        "robot": {"model": "pioneer3at", "substeps": 4, "noise": {"position_std": 0.01, "heading_std": 0.02}},
    },
    "controllers": ["c1", "c2"],
    "grid": {"trajectory": [CIRCLE, SQUARE], "limits.v_max": [0.35, 0.5], "limits.w_max": [0.3, 0.6]},
    "seeds": 3,
    "seed": 7,
}


@pytest.fixture(scope="module")
def sweep_rows() -> tuple[Any, list[dict[str, Any]]]:
    """A real tiny sweep (2 × 2 × 2 points, 2 controllers, 3 seeds with odometry noise), each
    run by the sweep's own run function in this process, as results.csv's rows."""
    expansion = expand(SweepFile.model_validate(SWEEP), dict(SWEEP["base"]), "<test>")
    records = []
    for run in expansion.runs:
        res = run_one(expansion.spec_json(run))
        records.append(
            {
                "run_id": run.run_id,
                "point": run.point,
                "controller": run.controller,
                "replica": run.replica,
                "seed": run.seed,
                "status": res["status"],
                "error": res.get("error"),
                "summary": res["summary"],
            }
        )
    records.sort(key=lambda r: r["run_id"])
    return expansion, table_rows(expansion, records)


@pytest.fixture(scope="module")
def compare_traces() -> dict[str, Any]:
    base = {"name": "sq", "duration": 6.0, "trajectory": SQUARE, "robot": {"model": "kinematic"}}
    return {v: simulate(parse_spec({**base, "controller": {"variant": v}})) for v in ("c1", "c2", "c3")}


_EXTERNAL = re.compile(r"""<(?:script|link|img|iframe)\b[^>]*\b(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", re.I)


def _table_rows(page: str, table_id: str) -> list[str]:
    start = page.index(f'id="{table_id}"')
    body = page[page.index("<tbody>", start) : page.index("</tbody>", start)]
    return re.findall(r"<tr\b.*?</tr>", body, re.S)


@pytest.fixture(scope="module")
def sweep_page(sweep_rows: tuple[Any, list[dict[str, Any]]], tmp_path_factory: pytest.TempPathFactory) -> Path:
    expansion, rows = sweep_rows
    folder = tmp_path_factory.mktemp("sweep")
    path = write_html(folder, expansion, rows)
    assert path == folder / "report.html" and [p.name for p in folder.iterdir()] == ["report.html"]
    return path


def test_sweep_report_is_self_contained_and_holds_every_row(
    sweep_rows: tuple[Any, list[dict[str, Any]]], sweep_page: Path
) -> None:
    expansion, rows = sweep_rows
    page = sweep_page.read_text(encoding="utf-8")
    assert not _EXTERNAL.search(page), "a script, stylesheet or image loaded from the network"
    assert "Plotly.newPlot" in page and page.count("<script") >= 3
    table = _table_rows(page, "results-table")
    assert len(table) == len(rows) == 2 * 2 * 2 * 2 * 3
    by_id = {r["run_id"]: r for r in rows}
    for tr in table:  # each row: its run id and its ISE exactly (the value it sorts by)
        run_id = re.search(r"<td>([0-9a-f]{16})</td>", tr).group(1)  # type: ignore[union-attr]
        values = re.findall(r'data-v="([^"]*)"', tr)
        assert repr(by_id.pop(run_id)["ise"]) in values
    assert not by_id


def test_sweep_axis_markers_are_one_point_over_its_seeds(sweep_rows: tuple[Any, list[dict[str, Any]]]) -> None:
    """Each marker is one grid point: the mean of its 3 seeds and the 95 % t interval of that
    mean, computed here from the rows with numpy and scipy; the other axes are slices, never
    pooled."""
    expansion, rows = sweep_rows
    data = axis_slices(expansion, rows, "limits.v_max")
    assert data is not None and data["lines"] and data["numeric"]
    assert data["others"] == ["trajectory", "limits.w_max"]
    assert len(data["slices"]) == 4  # 2 trajectories × 2 w_max
    runs: dict[tuple[int, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        runs[(r["point"], r["controller"])].append(r)
    seen = 0
    for sl in data["slices"]:
        for (metric, ctrl), s in sl["series"].items():
            assert s["x"] == [0.35, 0.5]  # one entry per point of the slice
            for x, mean, lo, hi, n, p in zip(s["x"], s["mean"], s["lo"], s["hi"], s["n"], s["point"]):
                vals = np.array([r[metric] for r in runs[(p, ctrl)]], dtype=float)
                assert n == vals.size == 3
                assert {r["limits.v_max"] for r in runs[(p, ctrl)]} == {x}
                half = sps.t.ppf(0.975, 2) * vals.std(ddof=1) / math.sqrt(3)
                assert mean == pytest.approx(vals.mean(), rel=1e-12, abs=1e-15)
                assert (lo, hi) == pytest.approx((vals.mean() - half, vals.mean() + half), rel=1e-9, abs=1e-12)
                seen += 1
    assert seen == 4 * len(PLOTTED) * 2 * 2
    # the trajectory is categorical: its markers are categories, one per point too
    cat = axis_slices(expansion, rows, "trajectory")
    assert cat is not None and not cat["numeric"] and cat["categories"] == ["circle", "square"]


def test_sweep_heatmap_cells_are_the_paired_differences(sweep_rows: tuple[Any, list[dict[str, Any]]]) -> None:
    expansion, rows = sweep_rows
    hm = heatmap_panels(expansion, rows, "c1", "c2")
    assert hm is not None and (hm["x"], hm["y"]) == ("limits.v_max", "limits.w_max")
    assert [p["title"] for p in hm["panels"]] == ["trajectory = circle", "trajectory = square"]
    ise = {(r["point"], r["controller"], r["replica"]): r["ise"] for r in rows}
    point_of = {(r["trajectory"]["type"], r["limits.v_max"], r["limits.w_max"]): r["point"] for r in rows}
    for panel, traj in zip(hm["panels"], ("circle", "square")):
        for iy, wy in enumerate(hm["yv"]):
            for ix, vx in enumerate(hm["xv"]):
                p = point_of[(traj, vx, wy)]
                pct = [100 * (ise[(p, "c1", k)] - ise[(p, "c2", k)]) / ise[(p, "c2", k)] for k in range(3)]
                assert panel["z"][iy][ix] == pytest.approx(float(np.mean(pct)), rel=1e-12)
                info = panel["info"][iy][ix]
                assert info["points"] == [p] and info["stats"]["n"] == 3
                d = [ise[(p, "c1", k)] - ise[(p, "c2", k)] for k in range(3)]
                assert info["stats"]["mean"] == pytest.approx(float(np.mean(d)), rel=1e-12, abs=1e-15)


def test_compare_report_is_self_contained(compare_traces: dict[str, Any], tmp_path: Path) -> None:
    rows = comparison_rows(compare_traces)
    path = write_report_html(tmp_path, rows, compare_traces, "Comparison: sq")
    page = path.read_text(encoding="utf-8")
    assert path.name == REPORT_HTML
    assert not _EXTERNAL.search(page)
    table = _table_rows(page, "comparison-table")
    assert len(table) == 3
    for tr, row in zip(table, rows):  # in rank order, each metric's exact value
        assert f"<td>{row['controller']}</td>" in tr
        for key in ("ise", "iae", "rmse", "steady_state_max_error"):
            assert f'data-v="{row[key]!r}"' in tr
    for div in ("fig-paths", "fig-velocities", "fig-gains", "fig-errors"):
        assert f'id="{div}"' in page
    again = write_report_html(tmp_path, rows, compare_traces, "Comparison: sq")
    assert again.read_bytes() == page.encode("utf-8")


def test_html_without_plotly_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    from trapctl.errors import SpecError
    from trapctl.plots.html import require_plotly

    real = builtins.__import__

    def no_plotly(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "plotly" or name.startswith("plotly."):
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_plotly)
    with pytest.raises(SpecError, match=r"^an HTML report \(--html\) needs plotly: pip install 'trapctl\[html\]'$"):
        require_plotly()


# --- in a real browser ----------------------------------------------------------------------

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed, and CI must run the browser tests (.ci/run installs it)")
        pytest.skip("chromium is not installed (Debian: apt-get install chromium)")
    return found


class Browser:
    """Headless chromium driven through the DevTools protocol (a websocket, one page)."""

    def __init__(self, binary: str) -> None:
        from websockets.sync.client import connect

        self.profile = tempfile.mkdtemp(prefix="trapctl-chromium-")
        self.proc = subprocess.Popen(
            [binary, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}", "--remote-debugging-port=0", "about:blank"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        url = None
        deadline = time.monotonic() + 60
        assert self.proc.stderr is not None
        while url is None and time.monotonic() < deadline:
            line = self.proc.stderr.readline()
            if not line and self.proc.poll() is not None:
                break
            m = re.search(r"DevTools listening on (ws://\S+)", line)
            url = m.group(1) if m else None
        if url is None:
            self.close()
            raise RuntimeError("chromium did not start its DevTools endpoint")
        self._connection = connect(url, max_size=None, open_timeout=30)
        self.ws = self._connection.__enter__()
        self.next_id = 0
        self.events: list[dict[str, Any]] = []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", session=True)

    def call(self, method: str, session: bool = False, timeout: float = 60, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        self.ws.send(json.dumps(msg))
        deadline = time.monotonic() + timeout
        while True:
            reply = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            if "method" in reply:
                self.events.append(reply)

    def open(self, path: Path) -> None:
        self.events.clear()
        self.call("Page.navigate", session=True, url=path.resolve().as_uri())
        self.evaluate(  # until the page has loaded and every figure is drawn
            "new Promise(function (ok) { function check() {"
            " var divs = document.querySelectorAll('div.plot');"
            " if (document.readyState === 'complete' && divs.length &&"
            "     Array.prototype.every.call(divs, function (d) { return d.classList.contains('js-plotly-plot')"
            "       && d._fullLayout; })) { setTimeout(function () { ok(true); }, 300); }"
            " else { setTimeout(check, 50); } } check(); })"
        )

    def evaluate(self, expression: str) -> Any:
        res = self.call("Runtime.evaluate", session=True, expression=expression, awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression[:60]}…: {res['exceptionDetails']}")
        return res["result"].get("value")

    def problems(self) -> list[str]:
        """Console errors, uncaught exceptions and requests to anything but the page's file."""
        out = []
        for e in self.events:
            m, p = e["method"], e.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(f"console.{p['type']}: {[a.get('value', a.get('description')) for a in p.get('args', [])]}")
            elif m == "Runtime.exceptionThrown":
                out.append(f"exception: {p['exceptionDetails'].get('exception', {}).get('description')}")
            elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}")
            elif m == "Network.requestWillBeSent":
                url = p["request"]["url"]
                if not url.startswith(("file:", "data:", "blob:", "about:")):
                    out.append(f"network request: {url}")
        return out

    def close(self) -> None:
        try:
            if getattr(self, "_connection", None) is not None:
                self._connection.__exit__(None, None, None)
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    b = Browser(_chromium())
    try:
        yield b
    finally:
        b.close()


_SORTED = """
(function (key) {
  var table = document.getElementById(%s);
  var col = Array.prototype.findIndex.call(table.tHead.rows[0].cells, function (th) {
    return th.firstChild.textContent === key; });
  table.tHead.rows[0].cells[col].click();
  var up = Array.prototype.map.call(table.tBodies[0].rows, function (r) { return Number(r.cells[col].getAttribute('data-v')); });
  table.tHead.rows[0].cells[col].click();
  var down = Array.prototype.map.call(table.tBodies[0].rows, function (r) { return Number(r.cells[col].getAttribute('data-v')); });
  return {up: up, down: down, sort: table.tHead.rows[0].cells[col].getAttribute('aria-sort')};
})(%s)
"""


@pytest.mark.slow
def test_sweep_report_renders_in_chromium(
    browser: Browser, sweep_rows: tuple[Any, list[dict[str, Any]]], sweep_page: Path
) -> None:
    expansion, rows = sweep_rows
    # no time stamp, no random id: the same rows give the same bytes
    assert sweep_report_html(expansion, rows).encode("utf-8") == sweep_page.read_bytes()
    browser.open(sweep_page)
    assert browser.problems() == []
    plots = browser.evaluate(
        "Array.prototype.map.call(document.querySelectorAll('.js-plotly-plot'), function (d) {"
        " return [d.id, d.data.length, d.querySelectorAll('.main-svg').length]; })"
    )
    ids = [p[0] for p in plots]
    assert ids == ["vs-trajectory", "vs-limits_v_max", "vs-limits_w_max", "heatmap-c1-vs-c2"]
    # each axis figure: a trace per slice × metric × controller; the first slice shown
    assert plots[1][1] == 4 * len(PLOTTED) * 2 and all(p[2] >= 1 for p in plots)
    visible = browser.evaluate(
        "document.getElementById('vs-limits_v_max').data.filter(function (t) { return t.visible === true; }).length"
    )
    assert visible == len(PLOTTED) * 2
    # hover: a marker names its point, seeds and interval; a heatmap cell its paired statistics
    hover = browser.evaluate(
        "(function () { var gd = document.getElementById('vs-limits_v_max');"
        " Plotly.Fx.hover(gd, [{curveNumber: 0, pointNumber: 0}]);"
        " return gd.querySelector('.hoverlayer').textContent; })()"
    )
    assert "ise: mean" in hover and "over 3 seed(s)" in hover and "95 % CI" in hover
    hover = browser.evaluate(
        "(function () { var gd = document.getElementById('heatmap-c1-vs-c2');"
        " Plotly.Fx.hover(gd, {xval: 0, yval: 0}, 'xy');"
        " return gd.querySelector('.hoverlayer').textContent; })()"
    )
    assert "% of ISE(c2)" in hover and "3 seed(s)" in hover and "verdict" in hover
    assert browser.evaluate("document.querySelectorAll('#results-table tbody tr').length") == len(rows)
    got = browser.evaluate(_SORTED % (json.dumps("results-table"), json.dumps("ise")))
    assert got["up"] == sorted(r["ise"] for r in rows)
    assert got["down"] == sorted((r["ise"] for r in rows), reverse=True)
    assert got["sort"] == "descending"
    assert browser.problems() == []


@pytest.mark.slow
def test_compare_report_renders_in_chromium(browser: Browser, compare_traces: dict[str, Any], tmp_path: Path) -> None:
    rows = comparison_rows(compare_traces)
    path = write_report_html(tmp_path, rows, compare_traces, "Comparison: sq")
    browser.open(path)
    assert browser.problems() == []
    plots = browser.evaluate(
        "Array.prototype.map.call(document.querySelectorAll('.js-plotly-plot'), function (d) {"
        " return [d.id, d.data.map(function (t) { return t.name; })]; })"
    )
    names = dict(plots)
    assert list(names) == ["fig-paths", "fig-velocities", "fig-gains", "fig-errors"]
    assert [n for n in names["fig-paths"] if n in compare_traces] == ["c1", "c2", "c3"]
    assert names["fig-errors"] == ["c1", "c2", "c3"]
    assert {"c1", "c2"} <= set(names["fig-gains"]) and "c3" not in names["fig-gains"]  # c3 has no gains
    # the first V panel's applied speed is c1's V at every sample (decoded from the page)
    v = browser.evaluate(
        "Array.from(document.getElementById('fig-velocities')._fullData.filter(function (t) {"
        " return t.name === 'applied'; })[0].y)"
    )
    assert v == compare_traces["c1"].v.tolist()
    assert browser.evaluate("document.querySelectorAll('#comparison-table tbody tr').length") == 3
    got = browser.evaluate(_SORTED % (json.dumps("comparison-table"), json.dumps("IAE")))
    assert got["up"] == sorted(r["iae"] for r in rows)
    assert browser.problems() == []


# --- the commands -----------------------------------------------------------------------------


@pytest.mark.slow
def test_compare_html_and_plot_html_in_a_compare_folder(tmp_path: Path) -> None:
    """``compare --html`` writes report.html into the compare folder, which stays one that
    --force may replace; ``plot DIR --html`` rewrites it from the folder alone (same bytes)."""
    from conftest import in_process

    from trapctl.compare import compare_folder_problem

    spec = tmp_path / "sq.yaml"
    spec.write_text("name: sq\nduration: 3.0\nrobot: {model: kinematic}\ntrajectory: {type: square, side: 1.5}\n")
    code, out, err = in_process(
        ["compare", str(spec), "--controllers", "c1,c3", "--out", "cmp", "--html", "--no-plots", "-q"], tmp_path
    )
    assert code == 0, err
    folder = tmp_path / "cmp"
    page = (folder / "report.html").read_bytes()
    assert b'id="comparison-table"' in page
    assert compare_folder_problem(folder, list(folder.iterdir())) is None
    (folder / "report.html").unlink()
    code, out, err = in_process(["plot", "cmp", "--html"], tmp_path)
    assert code == 0, err
    assert (folder / "report.html").read_bytes() == page
    assert sorted(p.name for p in folder.iterdir() if p.name.startswith(".")) == []
    code, _, err = in_process(["plot", "cmp/c1", "--html"], tmp_path)
    assert code == 2 and "--html: cmp/c1 is a run folder; give a compare or sweep folder" in err
    code, _, err = in_process(
        ["compare", str(spec), "--controllers", "c1,c3", "--out", "cmp", "--force", "--no-plots", "-q"], tmp_path
    )
    assert code == 0, err  # report.html is trapctl's: --force replaces the folder


@pytest.mark.slow
def test_sweep_html_and_plot_of_a_sweep_folder(tmp_path: Path) -> None:
    """``run_sweep(html=True)`` (``sweep --html``) writes report.html with the rest; ``plot DIR
    --html`` writes the same bytes from the folder's run records, and ``plot DIR`` the same
    stats.csv and report.md."""
    from conftest import in_process

    from trapctl.sweep.runner import run_sweep

    doc = {**SWEEP, "seeds": 2, "grid": {"limits.w_max": [0.3, 0.6]}}
    expansion = expand(SweepFile.model_validate(doc), dict(doc["base"]), "<test>")
    res = run_sweep(expansion, tmp_path / "s", workers=1, html=True)
    folder = res.path
    assert folder / "report.html" in res.files
    saved = {name: (folder / name).read_bytes() for name in ("report.html", "stats.csv", "report.md")}
    for name in saved:
        (folder / name).unlink()
    code, _, err = in_process(["plot", str(folder), "--html"], tmp_path)
    assert code == 0, err
    assert (folder / "report.html").read_bytes() == saved["report.html"]
    code, _, err = in_process(["plot", str(folder)], tmp_path)
    assert code == 0, err
    assert (folder / "stats.csv").read_bytes() == saved["stats.csv"]
    assert (folder / "report.md").read_bytes() == saved["report.md"]
