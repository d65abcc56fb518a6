"""The leaderboard's static site: ``index.html`` (the ranked tables, the unranked ``observation`` reading, the
self-reported entries, then the legacy results), ``style.css``,
one bar chart per table (``charts/<table>.png``, matplotlib, Wilson / bootstrap error bars) and the training curves.

Plain HTML and CSS: no JavaScript, no external URL; every entry name is escaped. Written by ``build.py``.
"""

from __future__ import annotations

import shutil
from html import escape
from pathlib import Path

CHART_ENTRIES = 8  # bars per group: the top of the table
KEEP = {".gitignore", "screenshot.png"}  # in the site folder but not written here

STYLE = """\
:root { --ink: #1d2430; --muted: #5b6573; --rule: #d9dee5; --band: #f5f7fa; }
* { box-sizing: border-box; }
body { margin: 0 auto; max-width: 1240px; padding: 24px 28px 40px; color: var(--ink);
       font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; }
h1 { font-size: 26px; margin: 0 0 4px; }
h2 { font-size: 18px; margin: 34px 0 2px; padding-top: 8px; border-top: 2px solid var(--ink); }
p.lead, p.protocol, figcaption, footer { color: var(--muted); }
p.protocol { margin: 2px 0 4px; font-size: 13px; }
p.ranking { margin: 0 0 10px; font-size: 13px; }
section.unranked p.ranking, section.self-reported p.ranking { color: #7a5a00; }
nav ul { margin: 6px 0; padding-left: 20px; columns: 2; }
table { border-collapse: collapse; width: 100%; font-size: 13px; font-variant-numeric: tabular-nums; }
caption { text-align: left; font-weight: 600; padding: 4px 0; }
th, td { padding: 5px 5px; border-bottom: 1px solid var(--rule); text-align: right; vertical-align: top; }
th { background: var(--band); font-weight: 600; vertical-align: bottom; }
th.entry, td.entry, th.status, td.status { text-align: left; }
td.entry { min-width: 170px; max-width: 280px; }
div.scroll { overflow-x: auto; }
td.rank { text-align: center; font-weight: 700; width: 28px; }
td.rank.floor { font-weight: 400; font-style: italic; color: var(--muted); }
tr.floor td { background: var(--band); }
span.ci, span.note { display: block; color: var(--muted); font-size: 11px; font-weight: 400; white-space: nowrap; }
span.note { white-space: normal; }
td.mean { font-weight: 700; }
td.off { background: #fff3d6; }
td.flagged { color: #a4231a; font-weight: 700; }
sup.off { color: #9a6b00; }
.badge { display: inline-block; padding: 1px 7px; border-radius: 9px; font-size: 11px; font-weight: 600;
         white-space: nowrap; border: 1px solid transparent; }
.badge.verified { background: #e3f5e6; color: #1e6b2f; border-color: #9fd3aa; }
.badge.flagged { background: #fdecea; color: #a4231a; border-color: #f1a8a1; }
.badge.unverified { background: #fff6de; color: #7a5a00; border-color: #ecd38a; }
.badge.self-reported { background: #eef0f3; color: #4a5360; border-color: #cfd4db; }
.badge.legacy { background: #fff; color: #6b7380; border: 1px dashed #aab1bb; }
figure { margin: 12px 0 0; }
figure img { max-width: 100%; height: auto; border: 1px solid var(--rule); }
dl { display: grid; grid-template-columns: max-content 1fr; gap: 6px 14px; }
dt { margin: 0; } dd { margin: 0; }
footer { margin-top: 36px; padding-top: 10px; border-top: 1px solid var(--rule); font-size: 12px; }
code { font-size: 12px; background: var(--band); padding: 0 3px; border-radius: 3px; }
"""

BADGE_TEXT = {
    "verified": "verified",
    "flagged": "flagged",
    "unverified": "not re-run",
    "self-reported": "self-reported",
    "legacy": "legacy",
}
BADGE_MEANING = {
    "verified": "re-run here on seeds from the canonical weights (or the policy and protocol) and a random salt "
    "drawn at verification; the claim and the re-measurement agree within their noise",
    "flagged": "re-run here, and the claim and the re-measurement differ beyond their noise",
    "unverified": "can be re-run (shipped weights-only checkpoint or scripted policy), not re-run yet",
    "self-reported": "nothing this leaderboard can re-run (checkpoint not shipped, or a policy it cannot load): the "
    "numbers are the submitter's, listed apart and never ranked",
    "legacy": "schema-1 results without protocol fields: listed, never ranked",
}


def _count(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else many or one + 's'}"


def _ci(low: float, high: float) -> str:
    return f'<span class="ci">{low:.2f}–{high:.2f}</span>'


def _row_html(table, row) -> str:
    entry, doc = row.entry, row.entry.doc
    status = entry.status
    title = escape(BADGE_MEANING[status], quote=True)
    rank_class = "rank floor" if row.rank == "floor" else "rank"
    cells = [
        f'<td class="{rank_class}">{escape(row.rank)}</td>',
        f'<td class="entry">{escape(entry.name)}'
        + (f'<span class="note">{escape(row.note)}</span>' if row.note else "")
        + f'<span class="note"><code>{escape(entry.file)}</code></span></td>',
        f'<td class="status"><span class="badge {status}" title="{title}">{BADGE_TEXT[status]}</span></td>',
    ]
    for (rate, low, high), inside in zip(row.cells, row.cell_flags):
        if inside is False:
            title = "outside the Wilson interval of its re-measurement"
            cells.append(f'<td class="off" title="{title}">{rate:.2f}<sup class="off">†</sup>{_ci(low, high)}</td>')
        else:
            cells.append(f"<td>{rate:.2f}{_ci(low, high)}</td>")
    mean_ci = "" if table.legacy else _ci(*doc["mean_ci95"])
    cells.append(f'<td class="mean">{doc["mean_success"]:.2f}{mean_ci}</td>')
    if table.remeasured:
        comparison = entry.comparison
        if comparison is None:
            cells.append("<td>–</td>")
        else:
            low, high = comparison["measured_ci95"]
            seeds = entry.verification["seed_start"]
            flagged = "" if comparison["consistent"] else ' class="flagged"'
            cells.append(
                f"<td{flagged}>{comparison['measured_mean']:.2f}{_ci(low, high)}"
                f'<span class="ci">{comparison["episodes"]} per task,</span><span class="ci">seeds {seeds}+</span></td>'
            )
    return ('<tr class="floor">' if row.rank == "floor" else "<tr>") + "".join(cells) + "</tr>"


def _table_html(table, chart: str | None) -> str:
    head = ['<th scope="col">#</th>', '<th scope="col" class="entry">entry</th>', '<th class="status">status</th>']
    head += [f'<th scope="col">{escape(c).replace("_", "_<wbr>").replace("/", "/<wbr>")}</th>' for c in table.columns]
    head.append(f'<th scope="col">mean{"" if table.legacy else " [95% CI]"}</th>')
    if table.remeasured:
        head.append('<th scope="col">re-measured</th>')
    caption = {
        "ranked": ", ranked among the entries that can be re-run, verified first",
        "unranked": ", unranked: this reading does not measure adaptation",
        "self-reported": ", self-reported, not ranked",
        "legacy": "",
    }[table.kind]
    parts = [
        f'<section class="protocol {table.kind}" id="{table.slug}">',
        f"<h2>{escape(table.title)}</h2>",
        f'<p class="protocol">{escape(table.protocol_line)}</p>',
        f'<p class="ranking">{escape(table.ranking_line)}.</p>',
        '<div class="scroll">',
        f'<table id="table-{table.slug}">',
        f"<caption>{len(table.rows)} entr{'y' if len(table.rows) == 1 else 'ies'}{caption}</caption>",
        "<thead><tr>" + "".join(head) + "</tr></thead>",
        "<tbody>",
        *(_row_html(table, row) for row in table.rows),
        "</tbody>",
        "</table>",
        "</div>",
    ]
    if chart:
        what = "per-task success" if table.suite != "assemblies" else "mean step success per assembly"
        shown = f"the top {CHART_ENTRIES} entries" if len(table.rows) > CHART_ENTRIES else "every entry"
        parts += [
            "<figure>",
            f'<img src="{chart}" alt="{escape(what, quote=True)}, {escape(table.title, quote=True)}">',
            f"<figcaption>{escape(what.capitalize())} of {shown}: Wilson 95 % intervals per column"
            + ("" if table.legacy else ", the paired bootstrap interval for the mean")
            + ".</figcaption>",
            "</figure>",
        ]
    parts.append("</section>")
    return "\n".join(parts)


def write_chart(table, path: Path) -> None:
    """Grouped bars: one group per column (and the mean), one bar per entry, with their 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = table.rows[:CHART_ENTRIES]
    groups = [*table.columns, "mean"]
    width = 0.8 / max(len(rows), 1)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.95 * len(groups) + 2.5), 3.1), dpi=90)
    colors = plt.get_cmap("tab10").colors
    measured_labelled = False
    ax.axvline(len(groups) - 1.5, color="#999", lw=0.6, ls=":")  # the mean is not a task
    for i, row in enumerate(rows):
        doc = row.entry.doc
        values = [c[0] for c in row.cells] + [doc["mean_success"]]
        low = [c[1] for c in row.cells] + [doc["mean_ci95"][0] if "mean_ci95" in doc else doc["mean_success"]]
        high = [c[2] for c in row.cells] + [doc["mean_ci95"][1] if "mean_ci95" in doc else doc["mean_success"]]
        errors = [[max(v - lo, 0.0) for v, lo in zip(values, low)], [max(hi - v, 0.0) for v, hi in zip(values, high)]]
        xs = [g + (i - (len(rows) - 1) / 2) * width for g in range(len(groups))]
        label = row.entry.name if len(row.entry.name) <= 40 else row.entry.name[:39] + "…"
        status = "" if table.legacy else f" [{BADGE_TEXT[row.entry.status]}]"
        bar_style = {"capsize": 1.5, "error_kw": {"elinewidth": 0.7, "ecolor": "#333"}}
        ax.bar(xs, values, width * 0.92, yerr=errors, color=colors[i % 10], label=label + status, **bar_style)
        comparison = row.entry.comparison
        if comparison is not None:  # the re-measured mean beside the claimed one
            m, (lo, hi) = comparison["measured_mean"], comparison["measured_ci95"]
            marker = {"fmt": "D", "ms": 3.5, "mfc": "white", "mec": "black", "ecolor": "black", "capsize": 2}
            key = None if measured_labelled else "re-measured mean"
            ax.errorbar([xs[-1]], [m], yerr=[[m - lo], [hi - m]], elinewidth=0.9, zorder=5, label=key, **marker)
            measured_labelled = True
    ax.set_xticks(range(len(groups)), [g.replace("_", "\n") for g in groups], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success", fontsize=8)
    ax.tick_params(axis="y", labelsize=8)
    ax.grid(axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda j: labels[j] == "re-measured mean")  # the marker's key last
    ax.legend(
        [handles[j] for j in order],
        [labels[j] for j in order],
        fontsize=7.5,
        loc="upper left",
        bbox_to_anchor=(1.0, 1.0),
        frameon=False,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata={"Software": None})  # no version stamp: the same tables give the same bytes
    plt.close(fig)


def render_index(board, charts: dict[str, str], learning_curves: str | None) -> str:
    entries = [row.entry for t in board for row in t.rows]
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        "<title>mani_assembly leaderboard</title>",
        '<link rel="stylesheet" href="style.css">',
        "</head>",
        "<body>",
        "<header>",
        "<h1>mani_assembly leaderboard</h1>",
        _lead_html(board, entries),
        "</header>",
    ]
    if board or learning_curves:
        out += _nav_html(board, learning_curves)
    if not entries:
        out.append("<p>No submissions yet.</p>")
    out += [_table_html(t, charts.get(t.slug)) for t in board]
    if learning_curves:
        out += [
            '<section id="training">',
            "<h2>Training curves of the baselines</h2>",
            "<figure>",
            f'<img src="{learning_curves}" alt="PPO learning curves of the shipped baselines">',
            "<figcaption>PPO success rate during training (baselines/checkpoints/learning_curves.png).</figcaption>",
            "</figure>",
            "</section>",
        ]
    out += _status_html()
    out += [
        "<footer>Generated by <code>python leaderboard/build.py</code> from <code>leaderboard/submissions/</code> "
        "and <code>leaderboard/verified/</code>; protocol and submission steps in <code>leaderboard/README.md</code>."
        "</footer>",
        "</body>",
        "</html>",
        "",
    ]
    return "\n".join(out)


def _lead_html(board, entries: list) -> str:
    """The header's paragraph: how many entries of each status, in how many tables of each kind, and the ranking
    rule."""
    ranked = [t for t in board if t.ranked]
    apart = [t for t in board if not t.ranked and not t.legacy]
    legacy = [t for t in board if t.legacy]
    counts = {s: sum(e.status == s for e in entries) for s in BADGE_TEXT}
    summary = ", ".join(f"{n} {BADGE_TEXT[s]}" for s, n in counts.items() if n)
    return (
        f'<p class="lead">{_count(len(entries), "entry", "entries")}'
        + (f" ({summary})" if summary else "")
        + f" in {_count(len(ranked), 'ranked table')}"
        + (f", {_count(len(apart), 'unranked table')}" if apart else "")
        + (f" and {_count(len(legacy), 'legacy table')}" if legacy else "")
        + ". Entries are ranked only against entries of the same suite, robot, board preset and noise mode, and "
        "only when this leaderboard can re-run them, verified ones first; the observation reading and "
        "self-reported entries are listed apart, never ranked"
        + ("; nothing is ranked yet" if not ranked and entries else "")
        + ".</p>"
    )


def _nav_html(board, learning_curves: str | None) -> list[str]:
    """The links to every table, the training curves (if any) and the status legend."""
    out = ["<nav><ul>"]
    out += [f'<li><a href="#{t.slug}">{escape(t.title)}</a></li>' for t in board]
    if learning_curves:
        out.append('<li><a href="#training">training curves</a></li>')
    out.append('<li><a href="#status">what the status means</a></li>')
    out.append("</ul></nav>")
    return out


def _status_html() -> list[str]:
    """The legend: what each status badge means, and the row and cell marks."""
    out = ['<section id="status">', "<h2>What the status means</h2>", "<dl>"]
    for status, text in BADGE_TEXT.items():
        out.append(f'<dt><span class="badge {status}">{text}</span></dt><dd>{escape(BADGE_MEANING[status])}</dd>')
    return out + [
        "</dl>",
        "<p>A row marked <em>floor</em> is a scripted controller no benchmark should let pass (a blind push that "
        "reads no observation, uniform random actions): listed below the ranked entries, never ranked.</p>",
        "<p>A cell shaded amber (†) lies outside the Wilson interval of its re-measurement (informative: with eight "
        "columns one falls outside by chance about a third of the time; only the mean flags a row).</p>",
        "</section>",
    ]


def write_site(board, site: Path, learning_curves: Path | None = None) -> None:
    """Write ``index.html``, ``style.css``, ``charts/*.png`` and a copy of ``learning_curves`` into ``site``,
    after removing what an earlier build wrote there (``screenshot.png`` and ``.gitignore`` stay)."""
    site.mkdir(parents=True, exist_ok=True)
    for old in site.iterdir():
        if old.name in KEEP:
            continue
        shutil.rmtree(old) if old.is_dir() else old.unlink()
    charts = {}
    for table in board:
        name = f"charts/{table.slug}.png"
        write_chart(table, site / name)
        charts[table.slug] = name
    curves = None
    if learning_curves is not None:
        shutil.copyfile(learning_curves, site / "learning_curves.png")
        curves = "learning_curves.png"
    (site / "style.css").write_text(STYLE)
    (site / "index.html").write_text(render_index(board, charts, curves))
