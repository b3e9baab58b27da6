"""First contact (issue 9, items 3-6, 9-11, 13): what a new user meets in the first minutes.

Tables whole at 80 and 60 columns, a comparison.md that a real Markdown parser reads as a
table, errors that name the option (or each line of the file) in the user's terms, union tags
switched with --set, comparison logs read per prefix, one-line usage errors, completion, help
without Typer's type labels, and a Ctrl-C right after the run's temporary folder appears.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from rich.cells import cell_len
from typer.testing import CliRunner

from trapctl.cli import app
from trapctl.compare import run_comparison
from trapctl.errors import SpecError
from trapctl.spec import controller_variants, load_spec, parse_spec, union_tags

from conftest import paper_experiment

ROOT = Path(__file__).resolve().parents[1]
CIRCLE = ROOT / "configs" / "circle.yaml"
VARIANTS = ["c1", "c2", "c3", "c4", "euler", "tanh"]
# The terminal table's default columns (issue 9 item 3), as summary.json names them.
DEFAULT = ["ise", "iae", "settle_50mm_s", "steady_state_max_error", "clipped_samples", "infeasible_samples"]
ALL = ["ise", "iae", "rmse", "settle_50mm_s", "settle_10mm_s", "steady_state_max_error", "max_abs_v",
       "max_abs_w", "clipped_samples", "infeasible_samples"]


def invoke(args: list[str], columns: int = 80, cwd: Path | None = None) -> Any:
    old = Path.cwd()
    if cwd is not None:
        os.chdir(cwd)
    try:
        return CliRunner().invoke(app, args, env={"COLUMNS": str(columns), "TRAPCTL_DEBUG": None})
    finally:
        os.chdir(old)


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory) -> Any:
    # The square: corners make infeasible and clipped samples, settling times stay "—".
    out = tmp_path_factory.mktemp("contact") / "square"
    return run_comparison(paper_experiment("square", duration=12.0), VARIANTS, out=out, figures=False)


def rows_of(folder: Path) -> list[dict[str, Any]]:
    return json.loads((folder / "comparison.json").read_text())["rows"]


def shown(value: Any, digits: int) -> str:
    """How a table shows a figure: 4 (compare) or 6 (run, inspect) significant digits."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def table_lines(out: str, rows: list[dict[str, Any]]) -> dict[str, list[str]]:
    """The tokens of each controller's line of the printed compare table."""
    found = {}
    for line in out.splitlines():
        tokens = line.split()
        if len(tokens) >= 2 and tokens[0].isdigit() and tokens[1] in {r["controller"] for r in rows}:
            found[tokens[1]] = tokens
    return found


# --- item 3: the compare table, whole at 80 and 60 columns ------------------------------------


@pytest.mark.parametrize("width", [80, 60])
def test_compare_table_keeps_every_number_whole(compared: Any, tmp_path: Path, width: int) -> None:
    runs = [str(compared.path / v) for v in VARIANTS]
    r = invoke(["compare", *runs, "--out", str(tmp_path / "again"), "--no-plots"], columns=width)
    assert r.exit_code == 0, r.output
    assert "…" not in r.stdout
    table = [line for line in r.stdout.splitlines() if not line.startswith("compare folder: ")]
    assert max(cell_len(line.rstrip()) for line in table) <= width, r.stdout
    rows = rows_of(tmp_path / "again")
    lines = table_lines(r.stdout, rows)
    assert set(lines) == set(VARIANTS), r.stdout
    visible = len(lines["c1"]) - 2
    if width == 80:
        assert visible == len(DEFAULT), r.stdout  # the default set fits an 80-column terminal
    else:
        assert 1 <= visible < len(DEFAULT) and "--wide" in r.stdout and "not shown" in r.stdout, r.stdout
    for row in rows:
        assert lines[row["controller"]] == [str(row["rank"]), row["controller"],
                                            *(shown(row[k], 4) for k in DEFAULT[:visible])], r.stdout


def test_compare_wide_and_columns(compared: Any, tmp_path: Path) -> None:
    runs = [str(compared.path / v) for v in ("c1", "c2")]
    r = invoke(["compare", *runs, "--out", str(tmp_path / "w"), "--no-plots", "--wide"], columns=80)
    assert r.exit_code == 0, r.output
    rows = rows_of(tmp_path / "w")
    for row in rows:  # every column, every number whole, however wide the lines get
        assert table_lines(r.stdout, rows)[row["controller"]][2:] == [shown(row[k], 4) for k in ALL]
    r = invoke(["compare", *runs, "--out", str(tmp_path / "c"), "--no-plots",
                "--columns", "rmse,max_v,max_abs_v_robot"], columns=60)
    assert r.exit_code == 0, r.output
    rows = rows_of(tmp_path / "c")
    for row in rows:
        assert table_lines(r.stdout, rows)[row["controller"]][2:] == [
            shown(row[k], 4) for k in ("rmse", "max_abs_v", "max_abs_v_robot")]
    r = invoke(["compare", *runs, "--out", str(tmp_path / "bad"), "--columns", "ise,isee"])
    assert r.exit_code == 2 and "--columns isee" in r.stderr and "did you mean 'ise'" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "bad").exists()


@pytest.mark.parametrize("width", [80, 60])
def test_run_and_inspect_tables_keep_every_number_whole(tmp_path: Path, width: int) -> None:
    spec = tmp_path / "spec.yaml"
    # Not on the sample grid: odd figures with all their digits (0.1·37 = 3.7000000000000002).
    spec.write_text("name: odd\nsample_time: 0.1\nduration: 3.7\ntrajectory: {type: square, side: 0.7}\n"
                    "robot: {model: pioneer3at}\n")
    r = invoke(["run", str(spec), "--out", str(tmp_path / "run")], columns=width)
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert "…" not in r.stdout
    for key, value in summary.items():
        line = next(ln for ln in r.stdout.splitlines() if f" {key} " in ln)
        assert f" {shown(value, 6)} " in line, (key, line)
    r = invoke(["inspect", str(tmp_path / "run")], columns=width)
    assert r.exit_code == 0, r.output
    assert "…" not in r.stdout.replace(" s … ", "")  # the time range says "0 s … 3.7 s"
    for key, value in summary.items():
        line = next(ln for ln in r.stdout.splitlines() if f" {key} " in ln)
        assert line.count(f" {shown(value, 6)} ") == 2, (key, line)  # from the log and stored


# --- item 4: comparison.md is a Markdown table ------------------------------------------------


def test_comparison_md_parses_as_a_table(compared: Any) -> None:
    from markdown_it import MarkdownIt

    tokens = MarkdownIt("commonmark").enable("table").parse((compared.path / "comparison.md").read_text())

    def cells(kind: str) -> list[list[str]]:
        rows, row = [], None
        for i, t in enumerate(tokens):
            if t.type == "tr_open":
                row = []
            elif t.type == f"{kind}_open":
                row.append(tokens[i + 1].content if tokens[i + 1].type == "inline" else "")
            elif t.type == "tr_close" and row:
                rows.append(row)
                row = None
        return rows

    header = cells("th")
    assert header == [["rank", "controller", "ISE (m²·s)", "IAE (m·s)", "RMSE (m)", "settle 5 cm (s)",
                       "settle 1 cm (s)", "steady max ‖e‖ (m)", "max |V| (m/s)", "max |W| (rad/s)",
                       "clipped (samples)", "infeasible (samples)"]], header
    # On main the unescaped pipes split the header into 14 cells and the table into a paragraph.
    html = MarkdownIt("commonmark").enable("table").render((compared.path / "comparison.md").read_text())
    assert "<th>max |V| (m/s)</th>" in html and "<th>max |W| (rad/s)</th>" in html
    body = cells("td")
    rows = rows_of(compared.path)
    assert len(body) == len(rows) and all(len(r) == 12 for r in body), body
    assert [r[1] for r in body] == [r["controller"] for r in rows]


def test_md_cell_escapes_what_would_break_a_cell() -> None:
    from markdown_it import MarkdownIt

    from trapctl.compare import md_cell

    text = "| " + " | ".join(md_cell(c) for c in ("a|b", "x\\|y", "two\nlines")) + " |\n|---|---|---|\n| 1 | 2 | 3 |\n"
    html = MarkdownIt("commonmark").enable("table").render(text)
    assert html.count("<th>") == 3 and "<th>a|b</th>" in html and "<th>x\\|y</th>" in html, html


# --- item 5: an error caused by an option names the option ------------------------------------


@pytest.mark.parametrize("args, line", [
    (["--set", "duration=abc"], "trapctl: error: --set duration=abc: duration: expected a number"),
    (["--controller", "c9"], "trapctl: error: --controller c9: controller: unknown variant 'c9'; "
                             "expected one of " + ", ".join(controller_variants())),
    (["--seed", "-1"], "trapctl: error: --seed -1: seed: must be greater than or equal to 0"),
    (["--set", "controller.k_bounds=[0.99, 0.95]"],
     "trapctl: error: --set controller.k_bounds=[0.99, 0.95]: controller: k_bounds must be [k_min, k_max] "
     "with k_min <= k_max"),
    (["--set", "duration=0.01"], "trapctl: error: --set duration=0.01: (top level): duration must be >= sample_time"),
])
def test_option_errors_name_the_option(tmp_path: Path, args: list[str], line: str) -> None:
    r = invoke(["run", str(CIRCLE), *args, "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and r.stderr.strip() == line, r.stderr
    assert "circle.yaml" not in r.stderr and not (tmp_path / "x").exists()


def test_file_errors_still_name_the_file_and_line(tmp_path: Path) -> None:
    spec = tmp_path / "spec.yaml"
    spec.write_text("name: x\nduration: abc\n")
    with pytest.raises(SpecError, match=r"spec\.yaml:2: duration: expected a number$"):
        load_spec(spec, ["seed=3"])  # an override elsewhere does not take the blame


# --- item 6: switching a union tag, where a key belongs, did-you-mean --------------------------


def test_set_type_switches_the_trajectory_keeping_the_fields_it_has() -> None:
    exp = load_spec(CIRCLE, ["trajectory.type=square"])
    # circle.yaml: radius 1.5, speed 0.3, start [1, 0.5], heading 0, ccw; a square has no radius.
    assert exp.trajectory.type == "square" and exp.trajectory.side == 2.0  # the square's default side
    assert exp.trajectory.start == (1.0, 0.5) and exp.trajectory.speed == 0.3
    assert exp.trajectory.direction == "ccw" and exp.trajectory.heading == 0.0
    exp = load_spec(CIRCLE, ["trajectory.type=eight"])  # no field in common but the start
    assert exp.trajectory.type == "eight" and exp.trajectory.start == (1.0, 0.5)


def test_controller_option_switches_the_block_and_keeps_shared_fields(tmp_path: Path) -> None:
    spec = tmp_path / "spec.yaml"
    spec.write_text("controller: {variant: c2, k_v: 0.9, k_w: 0.8}\nrobot: {model: pioneer3at, initial_pose: [1, 2, 0.5]}\n")
    assert load_spec(spec, [("--controller c1", "controller.variant=c1")]).controller.k_bounds == (0.94, 0.999)
    same = load_spec(spec, [("--controller c2", "controller.variant=c2")]).controller
    assert (same.k_v, same.k_w) == (0.9, 0.8)  # the same variant keeps its block
    euler = load_spec(spec, ["controller.variant=euler", "controller.k_x=0.5"]).controller
    assert euler.variant == "euler" and euler.k_x == 0.5 and euler.k_theta == 0.94
    robot = load_spec(spec, ["robot.model=kinematic"]).robot
    assert robot.model == "kinematic" and robot.initial_pose == (1.0, 2.0, 0.5) and robot.hold == "zoh"
    r = invoke(["run", str(spec), "--controller", "c3", "--set", "duration=0.5", "--out", str(tmp_path / "r"), "-q"])
    assert r.exit_code == 0, r.output
    assert "variant: c3" in (tmp_path / "r" / "spec.yaml").read_text()


def test_a_key_of_another_variant_says_where_it_belongs(tmp_path: Path) -> None:
    r = invoke(["run", str(CIRCLE), "--set", "controller.k_v=0.9", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--set controller.k_v=0.9: controller.k_v:" in r.stderr, r.stderr
    assert "k_v belongs to controller c2" in r.stderr and "--controller c2" in r.stderr, r.stderr
    with pytest.raises(SpecError, match="radius belongs to trajectory circle"):
        parse_spec({"trajectory": {"type": "square", "radius": 2}})


@pytest.mark.parametrize("data, hint", [
    ({"duraton": 30}, "duraton: unknown key; did you mean 'duration'?"),
    ({"limits": {"vmax": 1}}, "limits.vmax: unknown key; did you mean 'v_max'?"),
    ({"robot": {"model": "pioneer3at", "noise": {"position_st": 0.1}}}, "did you mean 'position_std'?"),
    ({"trajectory": {"type": "circel"}}, "trajectory: unknown type 'circel'; did you mean 'circle'?"),
])
def test_unknown_keys_get_a_did_you_mean(data: dict[str, Any], hint: str) -> None:
    with pytest.raises(SpecError) as info:
        parse_spec(data, "spec.yaml")
    assert hint in str(info.value)


# --- item 9: comparison logs ----------------------------------------------------------------


def test_inspect_a_compare_log_inspects_every_prefix(compared: Any) -> None:
    rows = {r["controller"]: r for r in rows_of(compared.path)}
    log = str(compared.path / "compare.mcap")
    r = invoke(["inspect", log, "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert list(doc["prefixes"]) == [f"/{v}" for v in VARIANTS] and doc["mismatches"] == []
    for prefix, report in doc["prefixes"].items():
        assert report["stored"]["ise"] == rows[prefix[1:]]["ise"] == report["recomputed"]["ise"]
        assert report["mismatches"] == []
    for target in (log, str(compared.path)):  # the log, or the compare folder that holds it
        r = invoke(["inspect", target], columns=100)
        assert r.exit_code == 0 and all(f"/{v}: summary" in r.stdout for v in VARIANTS), r.stdout
    for prefix in ("c2", "/c2", "/c2/"):  # with or without the slash
        r = invoke(["inspect", log, "--prefix", prefix, "--json"])
        assert r.exit_code == 0, r.output
        doc = json.loads(r.stdout)
        assert doc["stored"] is not None and doc["stored"]["ise"] == rows["c2"]["ise"], doc["stored_source"]
        assert doc["mismatches"] == []
    r = invoke(["inspect", log, "--prefix", "c9"])
    assert r.exit_code == 2 and "/c1, /c2" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_compare_a_compare_folder_reads_its_runs(compared: Any, tmp_path: Path) -> None:
    r = invoke(["compare", str(compared.path), "--out", str(tmp_path / "again"), "--no-plots"])
    assert r.exit_code == 0, r.output
    again = rows_of(tmp_path / "again")
    assert [(x["controller"], x["ise"], x["iae"]) for x in again] == [
        (x["controller"], x["ise"], x["iae"]) for x in rows_of(compared.path)]
    assert f"{len(VARIANTS)} runs" in r.stdout


# --- item 10: errors in the user's terms ------------------------------------------------------


@pytest.mark.parametrize("data, needle, leak", [
    ({"name": "my run"}, "name: expected 1 to 64 letters", "[A-Za-z0-9"),
    ({"limits": 3}, "limits: expected a mapping {v_max: …, w_max: …}, got a number", "valid dictionary"),
    ({"controller": "c2"}, "controller: expected a mapping", "object to extract fields"),
])
def test_messages_leak_no_internals(data: dict[str, Any], needle: str, leak: str) -> None:
    with pytest.raises(SpecError) as info:
        parse_spec(data, "spec.yaml")
    assert needle in str(info.value) and leak not in str(info.value), str(info.value)


def test_every_problem_has_its_line(tmp_path: Path) -> None:
    spec = tmp_path / "spec.yaml"
    spec.write_text("name: x\nduration: abc\nseed: -1\n")
    r = invoke(["run", str(spec)])
    line = r.stderr.strip()
    assert r.exit_code == 2 and len(line.splitlines()) == 1, r.stderr
    assert "spec.yaml:2: duration: expected a number" in line and "spec.yaml:3: seed:" in line, line
    assert "more:" not in line
    spec.write_text("name: a b\nduration: abc\nseed: -1\nsample_time: x\nlimits: {v_max: 0, w_max: 0}\nfoo: 1\n")
    for command in ("run", "validate"):
        r = invoke([command, str(spec)])
        line = r.stderr.strip()
        assert r.exit_code == 2 and len(line.splitlines()) == 1, r.stderr
        # seven problems: four spelled out, each with its own line number, and the count of the rest
        listed = line.removeprefix("trapctl: error: ").split("; ")
        assert listed[-1] == "and 3 more errors", line
        assert all(re.match(r"\S*spec\.yaml:\d+: ", p) for p in listed[:-1]), listed


def test_usage_errors_are_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "COLUMNS": "80"}
    env.pop("TRAPCTL_DEBUG", None)
    for args, needle in ((["run", "--bogus", "x"], "run: No such option: --bogus"),
                         (["run"], "run: Missing argument 'SPEC'"),
                         (["runn"], "No such command 'runn'. Did you mean 'run'?")):
        p = subprocess.run([sys.executable, "-m", "trapctl", *args], cwd=tmp_path, capture_output=True,
                           text=True, env=env, timeout=60)
        assert p.returncode == 2, (args, p.stderr)
        assert p.stderr.count("\n") == 1 and p.stderr.startswith("trapctl: error: "), p.stderr
        assert needle in p.stderr and "--help" in p.stderr and "╭" not in p.stderr, p.stderr


# --- item 11: completion, help --------------------------------------------------------------


def test_shell_completion_is_enabled(tmp_path: Path) -> None:
    # --show-completion prints the script of the shell it runs under (found from the process's
    # parents), so it runs under bash here: "; true" keeps bash from exec'ing it, which would
    # leave pytest as the parent and no shell to find.
    p = subprocess.run(["bash", "-c", f"{shlex.quote(sys.executable)} -m trapctl --show-completion; true"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert "_TRAPCTL_COMPLETE" in p.stdout and "complete " in p.stdout, p.stderr
    r = invoke(["--help"], columns=120)
    assert "--install-completion" in r.stdout and "--show-completion" in r.stdout
    env = {**os.environ, "_TRAPCTL_COMPLETE": "complete_bash", "COMP_WORDS": "trapctl com", "COMP_CWORD": "1"}
    p = subprocess.run([sys.executable, "-m", "trapctl"], cwd=tmp_path, capture_output=True, text=True,
                       env=env, timeout=60)
    assert p.returncode == 0 and "compare" in p.stdout.split(), (p.stdout, p.stderr)


TYPER_LABELS = re.compile(r"<(bool|str|int|float|path|list\[[^\]]*\])>|\{[a-z_]+\}")


@pytest.mark.parametrize("command", ["", "run", "validate", "schema", "inspect", "compare", "plot", "clean", "reproduce",
                                     "layout", "sweep", "bound", "import", "export"])
def test_help_shows_plain_metavars(command: str) -> None:
    r = invoke([command, "--help"] if command else ["--help"], columns=200)
    assert r.exit_code == 0, r.output
    assert not TYPER_LABELS.search(r.stdout), TYPER_LABELS.findall(r.stdout)
    assert "\\[" not in r.stdout  # the help is plain text: no markup escapes show
    if command == "plot":
        assert "[default: the folder itself]" in r.stdout
    if command == "layout":  # a "[default: …]" in any option's help survives rich's markup
        assert "[default: print to stdout]" in r.stdout and "[default: 0.55]" in r.stdout
    if command == "run":
        assert "Usage: trapctl run [OPTIONS] SPEC" in r.stdout and "FIELD=VALUE" in r.stdout


# --- item 13: a Ctrl-C right after the temporary folder appears ---------------------------------


@pytest.mark.parametrize("where", ["after mkdir", "before the lock"])
def test_ctrl_c_just_after_the_temporary_folder_is_made_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str
) -> None:
    """The moment `test_ctrl_c_at_any_moment` hit once under load (delay 0.0): the .partial-*
    folder exists, the signal lands before the clean-up can know it. Made deterministic."""
    import trapctl.folders

    if where == "after mkdir":
        real_mkdir = Path.mkdir

        def mkdir(self: Path, *args: Any, **kwargs: Any) -> None:
            real_mkdir(self, *args, **kwargs)
            if self.name.startswith(".partial-"):
                raise KeyboardInterrupt

        monkeypatch.setattr(Path, "mkdir", mkdir)
    else:
        def lock(folder: Path) -> None:
            raise KeyboardInterrupt

        # (the lock of a temporary folder is taken in trapctl.folders since issue 15)
        monkeypatch.setattr(trapctl.folders, "try_flock", lock)
    (tmp_path / "spec.yaml").write_text("name: moment\nduration: 1\nrobot: {model: kinematic}\n")
    r = invoke(["run", "spec.yaml", "-q"], cwd=tmp_path)
    monkeypatch.undo()
    assert r.exit_code == 130 and r.stderr.strip() == "trapctl: interrupted", r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.yaml"]  # not even runs/


def test_ctrl_c_just_after_the_compare_folder_is_made_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_mkdir = Path.mkdir

    def mkdir(self: Path, *args: Any, **kwargs: Any) -> None:
        real_mkdir(self, *args, **kwargs)
        if self.name.startswith(".partial-") and "-compare-" in self.name:
            raise KeyboardInterrupt

    monkeypatch.setattr(Path, "mkdir", mkdir)
    with pytest.raises(KeyboardInterrupt):
        run_comparison(paper_experiment("circle-r2", duration=1.0), ["c1"], out=tmp_path / "cmp", figures=False)
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_unknown_key_message_in_every_union_member_with_list_defaults():
    """The did-you-mean lookup finds the block's model by its tag alone: a member whose other
    defaults are lists (unhashable) or equal some tag must not crash or mislead it."""
    from trapctl.errors import SpecError
    from trapctl.spec import load_spec, union_tags

    for block, (key, tags) in union_tags().items():
        for tag in tags:
            with pytest.raises(SpecError, match=r"unknown key") as info:
                load_spec(ROOT / "configs" / "circle.yaml",
                          [f"{block}.{key}={tag}", f"{block}.zzz_not_a_field=1"])
            assert "internal" not in str(info.value)


def test_sweep_of_an_experiment_spec_says_what_it_is(tmp_path: Path) -> None:
    """Not 'sample_time: unknown key; did you mean sample_time': one line that says the file is
    a spec and what to do with it."""
    r = invoke(["sweep", str(ROOT / "configs" / "circle.yaml")], cwd=tmp_path)
    assert r.exit_code == 2
    assert "an experiment spec, not a sweep file" in r.stderr and "trapctl run" in r.stderr, r.stderr
    assert "unknown key" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("command", ["bound", "compare", "reproduce", "sweep", "run"])
def test_help_keeps_the_extras_in_brackets(command: str, tmp_path: Path) -> None:
    """rich markup ate `[mpc]` in "pip install 'trapctl[mpc]'"."""
    text = " ".join(invoke([command, "--help"], columns=200, cwd=tmp_path).stdout.split())
    assert "trapctl[mpc]" in text or "trapctl[live]" in text, text
    assert "trapctl\\[" not in text


def test_variants_as_the_reports_write_them(tmp_path: Path) -> None:
    """`C1` (as reports and figures write it) is the variant c1, in a spec and in options."""
    (tmp_path / "s.yaml").write_text("name: s\nduration: 2\ncontroller: {variant: C2, k_v: 0.9}\nrobot: {model: kinematic}\n")
    assert load_spec(tmp_path / "s.yaml").controller.variant == "c2"
    assert load_spec(tmp_path / "s.yaml", [("--controller C1", "controller.variant=C1")]).controller.variant == "c1"
    r = invoke(["compare", "s.yaml", "--controllers", "C1,c2", "--no-plots", "-q", "-o", "cmp"], cwd=tmp_path)
    assert r.exit_code == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "cmp").iterdir() if p.is_dir()) == ["c1", "c2"]


def test_a_field_a_switched_block_needs_blames_the_option(tmp_path: Path) -> None:
    """--set trajectory.type=waypoints made trajectory.points required: the option is what to
    fix, not the spec file's line."""
    r = invoke(["validate", str(ROOT / "configs" / "circle.yaml")], cwd=tmp_path)
    assert r.exit_code == 0
    r = invoke(["run", str(ROOT / "configs" / "circle.yaml"), "--set", "trajectory.type=waypoints"], cwd=tmp_path)
    assert r.exit_code == 2
    assert r.stderr.strip() == "trapctl: error: --set trajectory.type=waypoints: trajectory.points: required field is missing"


def test_compare_sets_one_controllers_field_as_reproduce_does(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text("name: s\nduration: 2\nrobot: {model: kinematic}\n")
    r = invoke(["compare", "s.yaml", "--controllers", "c1,c2", "--set", "c2.k_v=0.97", "--set", "c2.k_w=0.96",
                "--no-plots", "-q", "-o", "cmp"], cwd=tmp_path)
    assert r.exit_code == 0, r.stderr
    c2 = load_spec(tmp_path / "cmp" / "c2" / "spec.yaml").controller
    assert (c2.k_v, c2.k_w) == (0.97, 0.96)
    assert load_spec(tmp_path / "cmp" / "c1" / "spec.yaml").controller.variant == "c1"
    for args, said in ((["--set", "c3.k_x=2"], "--set c3.k_x=2: c3 is not among --controllers c1,c2"),
                       (["--set", "c2.k_v=1.5"], "--set c2.k_v=1.5: controller.k_v: must be less than 1")):
        r = invoke(["compare", "s.yaml", "--controllers", "c1,c2", *args, "--no-plots", "-q", "-o", "bad"], cwd=tmp_path)
        assert r.exit_code == 2 and said in r.stderr, r.stderr
        assert not (tmp_path / "bad").exists()
