"""report.md and report.html: the protocol run, the tables, the tests, the paper beside."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import numpy as np

from swarm.experiment.protocol import Protocol
from swarm.experiment.results import load_tidy, series, trial_summaries
from swarm.experiment.stats import MeanCI, compare, first_lasting_lead, mean_ci

FIGURES = (
    ("thresholds", "Hybrid thresholds over time"),
    ("lifetime", "Mean lifetime"),
    ("performance", "Mean performance"),
    ("final_performance", "Final performance"),
)


def _fmt(ci: MeanCI, digits: int = 1) -> str:
    if ci.n == 0 or math.isnan(ci.mean):
        return "-"
    return f"{ci.mean:.{digits}f} [{ci.low:.{digits}f}, {ci.high:.{digits}f}]"


def _p(p: float) -> str:
    return "-" if math.isnan(p) else (f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}")


def build_report(protocol: Protocol, out: Path, failed: list[str], wall_s: float) -> str:
    summaries = trial_summaries(protocol, out)
    points = {m: [s["totals"]["task_points"] for s in v] for m, v in summaries.items()}
    deaths = {m: [s["totals"]["deaths"] for s in v] for m, v in summaries.items()}
    lives = {
        m: [float(np.mean([r["mean_lifetime_s"] for r in s["robots"]])) for s in v]
        for m, v in summaries.items()
    }
    lines = [
        f"# Experiment `{protocol.preset}`",
        "",
        "## Protocol run",
        "",
        f"- {protocol.robots} robots, world `{protocol.world}`, {protocol.duration:.0f} simulated "
        f"s per trial, experiment seed {protocol.seed} (trial i of every mode uses seed "
        f"{protocol.seed}*1000+i: the same world draw in every mode).",
        f"- Every trial a `swarm run` over the `{protocol.transport}` transport"
        + (
            " (simulator and agents in one process on the in-memory bus: the same "
            "code and, in lockstep, the same results as over Zenoh, which "
            "`tests/test_integration_transports.py` checks)."
            if protocol.transport == "inproc"
            else " (simulator and agents as separate processes over Zenoh)."
        ),
        "- Trials completed per mode: "
        + ", ".join(f"{m} {len(summaries[m])}/{n}" for m, n in protocol.trials.items())
        + ".",
        f"- Failed trials: {', '.join(failed) if failed else 'none'}.",
        f"- Wall time of this invocation: {wall_s:.0f} s.",
        "",
        "## Results per mode (mean over trials, 95% confidence interval)",
        "",
        "| mode | trials | task points (swarm, final) | mean lifetime (s) | deaths |",
        "|---|---|---|---|---|",
    ]
    for m in protocol.trials:
        lines.append(
            f"| {m} | {len(points[m])} | {_fmt(mean_ci(points[m]))} | "
            f"{_fmt(mean_ci(lives[m]))} | {_fmt(mean_ci(deaths[m]))} |"
        )
    lines += [
        "",
        "## Tests (two-sided; final task points and mean lifetime per trial)",
        "",
        "| comparison | measure | Welch t | p | Mann-Whitney U | p |",
        "|---|---|---|---|---|---|",
    ]
    pairs = [("hybrid", "rl"), ("rl", "random")]
    results = {}
    for a, b in pairs:
        if a in points and b in points:
            for label, data in (("task points", points), ("lifetime", lives)):
                c = compare(a, data[a], b, data[b])
                results[(a, b, label)] = c
                lines.append(
                    f"| {a} vs {b} | {label} | {c.welch_t:.2f} | {_p(c.welch_p)} | "
                    f"{c.mannwhitney_u:.0f} | {_p(c.mannwhitney_p)} |"
                )
    results["means"] = {m: float(np.mean(v)) for m, v in points.items() if v}
    rows = load_tidy(out / "trials.csv")
    leads = {}
    if "hybrid" in points and "rl" in points:
        for column in ("performance", "lifetime"):
            s = series(rows, column)
            if "hybrid" in s.values and "rl" in s.values:
                a = [
                    s.values["hybrid"][:, k][~np.isnan(s.values["hybrid"][:, k])]
                    for k in range(len(s.times))
                ]
                b = [
                    s.values["rl"][:, k][~np.isnan(s.values["rl"][:, k])]
                    for k in range(len(s.times))
                ]
                leads[column] = first_lasting_lead(list(s.times), a, b)
        lines += ["", "## When hybrid pulls ahead of rl", ""]
        for column, t in leads.items():
            lines.append(
                f"- {column}: "
                + (
                    f"significantly ahead (one-sided Welch, p < 0.05) "
                    f"at every time from {t:.0f} s on"
                    if t is not None
                    else "never stays significantly ahead"
                )
            )
    hybrid = summaries.get("hybrid", [])
    per_trial = []  # robots of one trial exchange with each other: one value per trial
    for summary in hybrid:
        robot_thresholds = [r["thresholds"] for r in summary["robots"] if r["thresholds"]]
        if robot_thresholds:
            per_trial.append(np.mean(np.array(robot_thresholds), axis=0))
    if per_trial:
        finals = np.array(per_trial)
        lines += [
            "",
            "## Thresholds reached (hybrid, at the end)",
            "",
            f"- t_R: {_fmt(mean_ci(finals[:, 0]), 3)}, t_B: {_fmt(mean_ci(finals[:, 1]), 3)} "
            f"(mean [95% CI] over {len(finals)} trials of the robots' mean)",
        ]
    lines += [
        "",
        "## The paper beside the measurement",
        "",
        "| the paper reports | measured here | agree? |",
        "|---|---|---|",
    ]
    lines += _claims(results, leads)
    lines += [
        "",
        "This simulator is not the paper's; its numbers differ. Nothing was tuned to",
        "match a figure.",
        "",
        "## Figures",
        "",
    ]
    for name, title in FIGURES:
        lines.append(f"![{title}]({name}.png)")
    return "\n".join(lines) + "\n"


def _gain(results: dict, a: str, b: str) -> float | None:
    means = results.get("means", {})
    if a not in means or b not in means or not means[b]:
        return None
    return means[a] / means[b] - 1.0


def _claims(results: dict, leads: dict) -> list[str]:
    def verdict(key: tuple, greater: bool = True) -> tuple[str, str]:
        c = results.get(key)
        if c is None or math.isnan(c.welch_p):
            return "not measured", "-"
        better = c.welch_t > 0
        sig = c.welch_p < 0.05
        text = f"t = {c.welch_t:.2f}, p = {_p(c.welch_p)}"
        if better == greater and sig:
            return text, "yes"
        if not sig:
            return text, "not significant"
        return text, "no: the other way round"

    rows = []
    for label, key in (
        ("hybrid outperforms rl on performance", ("hybrid", "rl", "task points")),
        ("hybrid outperforms rl on lifetime", ("hybrid", "rl", "lifetime")),
    ):
        text, ok = verdict(key)
        rows.append(f"| {label} | {text} | {ok} |")
    c = results.get(("rl", "random", "task points"))
    gain = _gain(results, "rl", "random")
    if c is None or math.isnan(c.welch_t) or gain is None:
        rows.append("| rl is only a little better than random | not measured | - |")
    else:
        text = f"{gain:+.0%} task points, t = {c.welch_t:.2f}, p = {_p(c.welch_p)}"
        if c.welch_p >= 0.05:
            ok = "no significant difference"
        elif c.welch_t > 0:
            ok = "yes" if gain < 0.5 else "no: much better (> +50%)"
        else:
            ok = "no: rl is worse"
        rows.append(f"| rl is only a little better than random | {text} | {ok} |")
    t = leads.get("performance")
    rows.append(
        "| the difference is significant after about 5000 s (3000-6000 s accepted) | "
        + (f"from {t:.0f} s (performance)" if t is not None else "never lasting")
        + f" | {'yes' if t is not None and 3000 <= t <= 6000 else 'no'} |"
    )
    return rows


def write_reports(protocol: Protocol, out: Path, failed: list[str], wall_s: float) -> list[Path]:
    md = build_report(protocol, out, failed, wall_s)
    (out / "report.md").write_text(md)
    (out / "report.html").write_text(_html(md, out))
    return [out / "report.md", out / "report.html"]


def _html(md: str, out: Path) -> str:
    """A plain HTML page of the markdown report, with the figures embedded."""
    body = []
    table: list[str] = []
    for line in md.splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not set("".join(cells)) <= set("-"):
                tag = "th" if not table else "td"
                table.append(
                    "<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in cells) + "</tr>"
                )
            continue
        if table:
            body.append("<table border='1' cellpadding='4'>" + "".join(table) + "</table>")
            table = []
        if line.startswith("!["):
            name = line[line.index("(") + 1 : line.index(")")]
            data = (
                base64.b64encode((out / name).read_bytes()).decode()
                if (out / name).exists()
                else ""
            )
            body.append(f"<p><img src='data:image/png;base64,{data}' style='max-width:100%'></p>")
        elif line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("- "):
            body.append(f"<li>{html.escape(line[2:])}</li>")
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    return (
        "<!doctype html><html><head><meta charset='utf-8'><title>zenoh-swarm experiment"
        "</title></head><body>" + "\n".join(body) + "</body></html>\n"
    )
