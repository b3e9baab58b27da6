"""The reproduction's report (docs/architecture.md#reproduce): ``report.md`` rendered from
``results.json`` alone (the verdicts, each claim's rule and measured numbers as tables, the
figures, the choices the numbers depend on, ``--bound``'s optima, every run), and
``report.html``, the same Markdown as one self-contained page with the figures embedded.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from trapctl.errors import OutputError
from trapctl.reproduce.claims import (
    C4_CLOSE_REL,
    CLOSE_TO_ZERO_M,
    EXCEED_RTOL,
    FOLLOW_BAND_M,
    ONE_STEP_REL,
    VELOCITY_SOURCES,
    number_or_never,
)
from trapctl.reproduce.experiments import PLANTS, variant_label

__all__ = ["RESULTS_FILE", "choices", "command_line", "render_markdown", "render_html"]

RESULTS_FILE = "results.json"


def choices(plants: Sequence[str], overrides: Sequence[str]) -> list[dict[str, str]]:
    return [
        {
            "choice": "plant model",
            "ours": "kinematic: the exact unicycle, command held over the sample (ZOH); pioneer3at: the "
            "unicycle behind the velocity-input model of Martins et al. (2008), RK4, 20 substeps",
            "how": "`--plant kinematic`, `--plant pioneer3at` or `--plant both`",
        },
        {
            "choice": "plant parameter set",
            "ours": "no 3-AT set is published: the Pioneer 3-DX set θ = [0.5338, 0.2168, −0.0134, 0.9560, "
            "−0.0843, 1.0590] (Martins & Brandão 2018); robot limits 0.7 m/s, 140°/s",
            "how": "`--plant pioneer3at --set robot.dynamics=[θ1,θ2,θ3,θ4,θ5,θ6]` "
            "(also `robot.v_limit`, `robot.w_limit`, `robot.delay_samples`, `robot.noise.position_std`)",
        },
        {
            "choice": "infeasible-sample fallback (C1)",
            "ours": "`least_violation`: minimise max(|V|/V_max, |W|/W_max) over the box, then clip",
            "how": "`--set c1.fallback=k_max` (both gains at k_max)",
        },
        {
            "choice": "k bounds (C1)",
            "ours": "[0.94, 0.999] for both gains (the paper: 0.94 < k < 1, eqs. 25–26); NLP solved "
            "exactly (global optimum)",
            "how": "`--set c1.k_bounds=[0.9,0.99]`; `--set c1.solver=slsqp` for the paper's local solver",
        },
        {"choice": "C2 gains", "ours": "k_v = k_w = 0.94 (§V.C)", "how": "`--set c2.k_v=0.9 --set c2.k_w=0.9`"},
        {
            "choice": "our reading of C3 ([18])",
            "ours": "the paper does not identify [18]: Kanayama et al. (ICRA 1990), K_x = 1.2, K_y = 4, "
            "K_θ = 4 (critical damping at 0.3 m/s, ω_n = 0.6 rad/s)",
            "how": "`--set c3.k_x=… --set c3.k_y=… --set c3.k_theta=…`",
        },
        {
            "choice": "our reading of C4 ([3])",
            "ours": "the paper gives no rules: a fuzzy controller built from [3]'s three ingredients, "
            "limits kept by construction, scales E_x = 0.2 m, E_y = 0.1 m, E_θ = 0.15 rad, reserve 0.2",
            "how": "`--set c4.e_x_scale=… --set c4.e_y_scale=… --set c4.e_theta_scale=… --set c4.reserve=…`",
        },
        {
            "choice": "values the paper does not give",
            "ours": "circle and square speed 0.3 m/s, heading 0, ccw; square side 2 m; eight 3 m × 2 m "
            "(Gerono), 60 s per lap; 90 s per run; seed 0",
            "how": "`--set trajectory.speed=…` (circles and square), `trajectory.side=…`, `trajectory.period=…`, "
            "`trajectory.amplitude_x=…` (each where the trajectory has it), `--set duration=…`; per experiment: "
            "`trapctl run configs/<x>.yaml --set …`",
        },
        {
            "choice": "tuning of the compared controllers (claim 5)",
            "ours": "each at its defaults (C2: the paper's gains; C3, C4: ours); a fair ranking tunes every one "
            "with the same budget",
            "how": "`trapctl tune … --controller c2 --out tunes/c2` for each, then `--tuned tunes/c1 --tuned "
            "tunes/c2 …`: claim 5 is judged both ways",
        },
        {
            "choice": "thresholds of the rules",
            "ours": f"close to zero {CLOSE_TO_ZERO_M * 100:g} cm; follows within {FOLLOW_BAND_M * 100:g} cm; "
            f"C4 close within {C4_CLOSE_REL:.0%}; exceeding a limit > (1 + {EXCEED_RTOL:g})·limit; "
            f"one step |e_1| ≤ {ONE_STEP_REL:g}·|e_0|",
            "how": "the constants at the top of `trapctl/reproduce/claims.py`",
        },
    ]


def command_line(
    plants: Sequence[str], fmt: str, overrides: Sequence[str], bound: bool = False, tuned: Sequence[str] = ()
) -> str:
    plant = "both" if tuple(plants) == PLANTS else ",".join(plants)
    parts = ["trapctl reproduce", f"--plant {plant}", f"--format {fmt}"]
    parts += [f"--set {o}" for o in overrides]
    parts += ["--bound"] if bound else []
    parts += [f"--tuned {t}" for t in tuned]
    return " ".join(parts)


def _cell(value: Any) -> str:
    """A Markdown table cell, as comparison.md writes one: numbers to 4 significant digits,
    ``|`` escaped."""
    from trapctl.compare import md_cell
    from trapctl.units import format_value

    return md_cell(format_value(value))


def _table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(_cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return lines + [""]


def _measured_tables(claim_id: str, m: Mapping[str, Any], folders: Mapping[str, str], plant: str) -> list[str]:
    """The measured numbers of one claim on one plant as Markdown tables."""

    def folder(key: str) -> str:
        return f"`{folders[f'{plant}/{key}' if plant != 'appendix' else f'appendix/{key}']}`"

    if claim_id == "circles":
        return _table(
            ["circle", "settles within 5 cm at (s)", "max ‖e‖ after (m)", "max ‖e‖ last 30 s (m)", "run folder"],
            [
                [
                    sc,
                    d["settle_50mm_s"],
                    d["max_error_after_settle_m"],
                    d["steady_state_max_error_m"],
                    folder(f"{sc}/c1"),
                ]
                for sc, d in m.items()
            ],
        )
    if claim_id == "limits":
        rows = []
        for source, _, _ in VELOCITY_SOURCES:
            for key, d in m[source]["runs"].items():
                lim = m["limits"][key]
                rows.append(
                    [
                        source,
                        key.split("/")[0],
                        f"{lim['v_max']:g} / {lim['w_max']:g}",
                        d["max_abs_v"],
                        d["samples_over_v"],
                        d["max_abs_w"],
                        d["samples_over_w"],
                        folder(key),
                    ]
                )
        return _table(
            [
                "velocity",
                "run",
                "V_max / W_max",
                "max |V| (m/s)",
                "samples > V_max",
                "max |W| (rad/s)",
                "samples > W_max",
                "run folder",
            ],
            rows,
        )
    if claim_id == "gains":
        return _table(
            [
                "run",
                "k_v range",
                "k_w range",
                "raised",
                "raised, no limit active",
                "infeasible",
                "feasible, command beyond a limit",
                "run folder",
            ],
            [
                [
                    key.split("/")[0],
                    f"[{d['k_v_min']:.4g}, {d['k_v_max']:.4g}]",
                    f"[{d['k_w_min']:.4g}, {d['k_w_max']:.4g}]",
                    d["raised_samples"],
                    d["raised_without_active_limit"],
                    d["infeasible_samples"],
                    d["feasible_command_over_limit"],
                    folder(key),
                ]
                for key, d in m["runs"].items()
            ],
        )
    if claim_id == "square":
        return _table(
            [
                "below 1 cm first at (s)",
                "max ‖e‖ after (m)",
                "time below 1 cm after",
                "max ‖e‖ last 30 s (m)",
                "infeasible samples",
                "ISE C1",
                "ISE C2",
                "run folders",
            ],
            [
                [
                    m["enter_10mm_s"],
                    m["max_error_after_enter_m"],
                    None
                    if m["fraction_below_10mm_after_enter"] is None
                    else f"{m['fraction_below_10mm_after_enter']:.1%}",
                    m["steady_state_max_error_m"],
                    m["infeasible_samples"],
                    m["ise_c1"],
                    m["ise_c2"],
                    folder("square/c1") + ", " + folder("square/c2"),
                ]
            ],
        )
    if claim_id == "comparison":
        return _table(
            ["rank", "controller", "ISE (m²·s)", "ISE x", "ISE y", "clipped samples", "run folder"],
            [
                [
                    i + 1,
                    variant_label(v) + (" (tuned)" if v in m.get("tuned", ()) else ""),
                    m["controllers"][v]["ise"],
                    m["controllers"][v]["ise_x"],
                    m["controllers"][v]["ise_y"],
                    m["controllers"][v]["clipped_samples"],
                    folder(f"eight/{v}"),
                ]
                for i, v in enumerate(m["ranking_all"])
            ],
        )
    if claim_id == "appendix":
        rows = [
            [
                part,
                d["k"],
                d["expected"],
                d["samples"],
                None if d["max_abs_deviation"] is None else f"{d['max_abs_deviation']:.1e}",
                folder(f"{part}-zoh-k{d['k']:g}"),
            ]
            for part in ("heading", "position")
            for d in m[part].values()
        ]
        f = m["foh"]
        rows.append(
            [
                "position, FOH",
                f["k"],
                f"root {f['dominant_root']:.4g}",
                "—",
                f"measured {number_or_never(f['measured_rate'], 4)}",
                folder(f"position-foh-k{f['k']:g}"),
            ]
        )
        return _table(["error", "k", "expected ratio", "samples", "max deviation", "run folder"], rows)
    if claim_id == "one-step":
        return _table(
            ["error", "e_0", "e_1", "e_1 / e_0", "run folder"],
            [
                [
                    "heading (rad)",
                    m["heading_e0"],
                    m["heading_e1"],
                    m["heading_ratio_first"],
                    folder(f"heading-zoh-k{m['k']:g}"),
                ],
                [
                    "position (m)",
                    m["position_e0"],
                    m["position_e1"],
                    m["position_ratio_first"],
                    folder(f"position-zoh-k{m['k']:g}"),
                ],
            ],
        )
    return []


def render_markdown(results: Mapping[str, Any]) -> str:
    """report.md from results.json alone (so every number of the report is in results.json)."""
    plants = results["plants"]
    folders = {k: r["folder"] for k, r in results["runs"].items()}
    figs = results["figures"]
    L: list[str] = [
        "# Reproducing Serrano, Godoy, Rómoli, Scaglia in simulation",
        "",
        f"Generated by trapctl {results['trapctl_version']} with `{results['command']}`. "
        f"Plants: {', '.join(plants)}. Every number below is in `{RESULTS_FILE}`; each run folder "
        f"holds its resolved spec, summary and MCAP log.",
        "",
        "Each verdict is computed by a rule written in `trapctl/reproduce/claims.py` from the measured numbers "
        "(the rule is quoted with each claim). Limits are judged against the paper's V_max = 0.55 m/s and "
        "W_max = 0.5 rad/s (or a run's own, where tighter) and the gains against its box 0.94 ≤ k < 1, "
        "whatever the runs were given.",
        "",
        "## Verdicts",
        "",
    ]
    head = ["claim", "where"] + [f"{p}" for p in plants] + ["overall"]
    rows = []
    for c in results["claims"]:
        cells = [f"{c['number']}. {c['text']}", c["where"]]
        for p in plants:
            cells.append(c["results"][p]["verdict"] if p in c["results"] else "—")
        cells.append(f"**{c['verdict']}**")
        rows.append(cells)
        t = c.get("tuned")
        if t:
            cells = [f"{c['number']}, tuned. The same, with {_tuned_names(t)}", f"{c['where']}, Fig. 17 tuned"]
            cells += [t["results"][p]["verdict"] if p in t["results"] else "—" for p in plants]
            rows.append([*cells, f"**{t['verdict']}**"])
    L += _table(head, rows)
    L += [
        "Claims 6a and 6b are checked once, on the kinematic plant with the command held over the "
        "sample (ZOH), where the appendix's substitution is exact.",
        "",
    ]
    for c in results["claims"]:
        L += [f"## Claim {c['number']}: {c['where']}", "", f"> {c['text']}", "", f"**Rule.** {c['rule']}", ""]
        for scope, r in c["results"].items():
            label = "kinematic plant, ZOH" if scope == "appendix" else f"{scope} plant"
            L += [f"### Measured: {label}", ""]
            L += _measured_tables(c["id"], r["measured"], folders, scope)
            L += [f"**Verdict ({label}): {r['verdict']}.** {r['reason']}", ""]
        if c.get("tuned"):
            L += _tuned_section(c["tuned"], folders)
        shown = [f for f in figs if f["id"] in c["figures"]]
        if shown:
            L += [
                "Figures: "
                + ", ".join(f"[{f['paper']} ({f['plant'] or 'kinematic, ZOH'})](#{_anchor(f)})" for f in shown)
                + ".",
                "",
            ]
    L += [
        "## Figures",
        "",
        "Named after the paper's figure numbers; one set per plant. Velocity figures show the command "
        "before clipping, the applied command (after the saturator), the robot's achieved velocity and "
        "the limits.",
        "",
    ]
    for f in figs:
        L += [
            f"### {f['paper']} ({f['plant'] or 'kinematic, ZOH'})",
            "",
            f["caption"],
            "",
            f"![{f['paper']}: {f['caption']}]({f['file']})",
            "",
        ]
    L += [
        "## What the numbers depend on",
        "",
        "Our choices, where the paper leaves one open or ours differs; each can be changed and the report regenerated.",
        "",
    ]
    L += _table(["choice", "ours", "how to change"], [[c["choice"], c["ours"], c["how"]] for c in results["choices"]])
    if results["overrides"]:
        L += ["Overrides in this report: " + ", ".join(f"`{o}`" for o in results["overrides"]) + ".", ""]
    optima = results.get("optima")
    if optima:
        L += _optima_section(optima)
    L += [
        "## Every run",
        "",
        "`trapctl run configs/<x>.yaml --controller <variant> --set robot.model=<plant>` gives the same "
        "numbers as the §V runs here"
        + (
            "; a tuned run (`eight/c2*`) is `configs/eight.yaml` with its tune folder's `best.yaml` as the "
            "controller block."
            if any("tuned" in c for c in results["claims"])
            else "."
        ),
        "",
    ]
    gap_head = ["gap to best known", "gap at most"] if optima else []

    def gap(s: Mapping[str, Any]) -> list[Any]:
        if not optima:
            return []
        return ["—" if s.get(k) is None else f"{s[k]:+.2%}" for k in ("gap_to_optimum", "gap_bound")]

    L += _table(
        [
            "run",
            "ISE (m²·s)",
            *gap_head,
            "settle 5 cm (s)",
            "steady max ‖e‖ (m)",
            "max |V| cmd/applied/robot (m/s)",
            "max |W| cmd/applied/robot (rad/s)",
            "clipped",
            "infeasible",
            "folder",
        ],
        [
            [
                k,
                s["ise"],
                *gap(s),
                s["settle_50mm_s"],
                s["steady_state_max_error"],
                f"{s['max_abs_v_cmd']:.4g} / {s['max_abs_v']:.4g} / {s['max_abs_v_robot']:.4g}",
                f"{s['max_abs_w_cmd']:.4g} / {s['max_abs_w']:.4g} / {s['max_abs_w_robot']:.4g}",
                s["clipped_samples"],
                s["infeasible_samples"],
                f"`{r['folder']}`",
            ]
            for k, r in results["runs"].items()
            for s in (r["summary"],)
        ],
    )
    return "\n".join(L).rstrip("\n") + "\n"


def _tuned_names(tuned: Mapping[str, Any]) -> str:
    """``C1*, C2*, C3*, C4* tuned`` or ``C2* tuned (C1, C3, C4 at their defaults)``."""
    names = ", ".join(variant_label(c["label"]) for c in tuned["controllers"])
    rest = [variant_label(v) for v in tuned["at_defaults"] if v in ("c1", "c2", "c3", "c4")]
    return f"{names} tuned" + (f" ({', '.join(rest)} at their defaults)" if rest else "")


def _budget_text(b: Mapping[str, Any]) -> str:
    if not b:
        return "budget not recorded"
    train = ", ".join(b.get("train", [])) or "—"
    return (
        f"{b.get('trials')} trials of {str(b.get('sampler', '?')).upper()} in batches of {b.get('batch')}, "
        f"seed {b.get('seed')}, objective {b.get('objective')} over {train}"
    )


def _param(value: Any) -> str:
    """A tuned block's value, floats to 4 significant digits (lists element by element)."""
    if isinstance(value, list):
        return "[" + ", ".join(_param(v) for v in value) + "]"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _tuned_section(tuned: Mapping[str, Any], folders: Mapping[str, str]) -> list[str]:
    """Claim 5 judged again with the tuned controllers: who was tuned, from where and with what
    budget, then per plant the same table and rule as the defaults'."""
    L = [
        f"### With the controllers tuned: {_tuned_names(tuned)}",
        "",
        "The paper compares C1 with baselines at fixed gains; a ranking is only as fair as the baselines' "
        "tuning. Here the same rule is applied to the eight with each tuned controller (a tune folder's "
        "`best.yaml`, labelled with `*`) in place of its variant at the paper's defaults.",
        "",
    ]
    L += _table(
        ["controller", "tune folder", "budget", "tuned block"],
        [
            [
                variant_label(c["label"]),
                f"`{c['source']}`",
                _budget_text(c["budget"]),
                ", ".join(f"{k} {_param(v)}" for k, v in c["block"].items() if k != "variant"),
            ]
            for c in tuned["controllers"]
        ],
    )
    if len(tuned["controllers"]) > 1:
        L += [
            "Every tuned controller had the same budget."
            if tuned["same_budget"]
            else "**The budgets are not the same** (they differ in "
            + ", ".join(tuned["budget_differs_in"])
            + "): the tuned ranking is not under one budget.",
            "",
        ]
    for plant, r in tuned["results"].items():
        label = f"{plant} plant, tuned"
        L += [f"#### Measured: {label}", ""]
        L += _measured_tables("comparison", r["measured"], folders, plant)
        L += [f"**Verdict ({label}): {r['verdict']}.** {r['reason']}", ""]
    return L


def _optima_section(optima: Mapping[str, Any]) -> list[str]:
    """``--bound``: each §V scenario's best known whole-run optimum and its certified lower bound."""
    L = [
        "## The whole-run optimum of each scenario",
        "",
        "The least ISE that any command sequence within the run's limits |V| ≤ V_max, |W| ≤ W_max reaches "
        "on the scenario (same plant, start pose, reference and duration) is one non-convex NLP per plant and "
        "scenario. CasADi + IPOPT solve it from several starts (a cold start, the runs of C2, C1 and "
        "preview-gn, and every run of the scenario here); each start is a feasible point too. The least ISE "
        "found, the *best known optimum*, is an upper bound on the true optimum, so no run is below it. The "
        "*lower bound* is certified: a relaxation that keeps only the speed limit, solved through its dual. "
        "The true optimum lies between the two. `gap to best known` in the table of every run is ISE / best "
        "known − 1 (the true gap is at least this), `gap at most` ISE / lower bound − 1. The paths figures "
        "(Figs. 2, 7, 14) draw the best known optimum's path. On the pioneer3at plant the optimum is through "
        "the velocity loop, within the robot's own velocity limits.",
        "",
    ]
    L += _table(
        [
            "scenario",
            "best known optimum (m²·s)",
            "lower bound (m²·s)",
            "model",
            "starts agreeing",
            "IPOPT status",
            "source",
        ],
        [
            [
                k,
                o["ise"],
                "—" if o.get("lower_bound") is None else o["lower_bound"],
                o["model"],
                f"{o['starts_agreed']} of {o['n_starts']}",
                o["status"] if o["converged"] else f"**{o['status']} (not converged)**",
                o["source"],
            ]
            for k, o in optima.items()
        ],
    )
    return L


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, spaces to '-', other punctuation dropped."""
    return "".join(ch if ch.isalnum() or ch in "-_" else "-" if ch == " " else "" for ch in heading.lower())


def _anchor(f: Mapping[str, Any]) -> str:
    """The anchor of a figure's heading in report.md (GitHub) and report.html (set by us)."""
    return _slug(f"{f['paper']} ({f['plant'] or 'kinematic, ZOH'})")


_CSS = """
body{font-family:system-ui,sans-serif;max-width:72rem;margin:2rem auto;padding:0 1rem;line-height:1.45;color:#222}
table{border-collapse:collapse;margin:0.5rem 0 1rem;font-size:0.9rem}
th,td{border:1px solid #ccc;padding:0.25rem 0.5rem;vertical-align:top}
th{background:#f3f3f3}
blockquote{border-left:4px solid #ccc;margin:0.5rem 0;padding:0.1rem 1rem;color:#444}
img{max-width:100%;border:1px solid #eee}
code{background:#f6f6f6;padding:0 0.2rem}
"""


def render_html(markdown: str, folder: Path) -> str:
    """report.html: the Markdown rendered by markdown-it-py, every figure embedded as a base64
    PNG data URI, inline CSS, no external reference."""
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    tokens = md.parse(markdown)
    seen: dict[str, int] = {}
    for i, tok in enumerate(tokens):
        if tok.type == "heading_open":
            # GitHub's heading slugs, made unique with -1, -2 … as GitHub does
            slug = _slug(tokens[i + 1].content)
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            tok.attrSet("id", slug if n == 0 else f"{slug}-{n}")
        for child in tok.children or ():
            if child.type == "image":
                src = str(child.attrGet("src") or "")
                path = folder / src
                try:
                    data = path.read_bytes()
                except OSError as exc:
                    raise OutputError(f"{path}: cannot embed the figure ({exc.strerror or exc})") from None
                child.attrSet("src", "data:image/png;base64," + base64.b64encode(data).decode("ascii"))
    body = md.renderer.render(tokens, md.options, {})
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        "<title>trapctl reproduce: claims and verdicts</title>\n"
        f"<style>{_CSS}</style>\n</head>\n<body>\n{body}</body>\n</html>\n"
    )
