"""The tables: one per protocol and kind (ranked, unranked readings, self-reported, legacy), their rows in rank
order, and the markdown leaderboard (``LEADERBOARD.md``); ``html_site.py`` draws the same tables as a static site."""

from __future__ import annotations

from dataclasses import dataclass, field

from leaderboard.checks import FLAGGED, SELF_REPORTED, UNVERIFIED, VERIFIED, columns, suite_env
from leaderboard.submissions import Entry
from mani_assembly.protocol import (
    ENV_HORIZON_LIMITS,
    NOISE_MODES,
    ROBOTS,
    is_ranked,
    protocol_episodes,
    suite_presets,
    suites,
)

# What a blind push (a 1 cm push along the insertion axis, reading no observation) scores under the observation
# reading where no blind_push entry measures it: (mean success, episodes), measured with evaluate.
BLIND_PUSH_OBSERVATION = {("fmb", "floating_panda_gripper", "paper", "observation"): (0.975, 40)}
OBSERVATION_REASON = (
    "a blind push that reads no observation passes this reading: it does not measure adaptation (rows not audited: "
    "an episode here depends on the episodes run before it)"
)


# ------------------------------------------------------------------------------------------------- tables
RANKED, UNRANKED, SELF_REPORTED_TABLE, LEGACY_TABLE = "ranked", "unranked", "self-reported", "legacy"
TABLE_KINDS = (RANKED, UNRANKED, SELF_REPORTED_TABLE, LEGACY_TABLE)  # the order the tables are shown in
STATUS_TIERS = {VERIFIED: 0, UNVERIFIED: 1, FLAGGED: 2}  # within a ranked table: re-measured first, contradicted last
FLOOR = "floor"


@dataclass
class Row:
    rank: str  # a number in a ranked table, "floor" for a floor, "–" where nothing is ranked
    entry: Entry
    note: str
    cells: list[tuple[float, float, float]]
    cell_flags: list[bool | None]  # per column: claimed rate inside the re-measured interval (None: not re-run)


@dataclass
class Table:
    kind: str  # one of TABLE_KINDS
    key: tuple[str, ...]  # the protocol, (suite,) for legacy
    columns: list[str]
    rows: list[Row] = field(default_factory=list)
    blind_push: str = ""  # unranked (observation) tables: what a blind push scores there

    @property
    def legacy(self) -> bool:
        return self.kind == LEGACY_TABLE

    @property
    def ranked(self) -> bool:
        return self.kind == RANKED

    @property
    def remeasured(self) -> bool:
        """Whether the rows can carry a re-measurement (a column for it)."""
        return self.kind in (RANKED, UNRANKED)

    @property
    def suite(self) -> str:
        return self.key[0]

    @property
    def title(self) -> str:
        if self.legacy:
            return f"{self.suite} (legacy, unranked: no protocol fields)"
        suite, robot, preset, noise_mode = self.key
        title = f"{suite} · {robot} · preset {preset} · noise {noise_mode}"
        return (
            title
            + {RANKED: "", UNRANKED: " (unranked)", SELF_REPORTED_TABLE: " · self-reported (not ranked)"}[self.kind]
        )

    @property
    def slug(self) -> str:
        prefix = () if self.ranked else (self.kind,)
        return "-".join((*prefix, *self.key)).replace("_", "-").replace("/", "-")

    @property
    def protocol_line(self) -> str:
        if self.legacy:
            return "schema 1 results: no preset, noise mode, horizon or seeds recorded, and no per-episode outcomes"
        unit, geometry = ("task", "board") if self.suite == "fmb" else ("step", "joint")
        env = suite_env(self.suite)
        return (
            f"{len(suites()[self.suite])} {unit}s of {env}, {protocol_episodes(self.suite)} seeded episodes per "
            f"{unit}, pose error 4 mm / 4 deg in the {self.key[3].replace('_', '-')} mode, "
            f"{geometry} preset {self.key[2]}, "
            f"horizon up to {ENV_HORIZON_LIMITS[env]} steps, nominal resets, full-horizon episodes"
        )

    @property
    def ranking_line(self) -> str:
        """How the rows are ordered, or why they are not ranked."""
        if self.kind == RANKED:
            return (
                "Ranked by claimed mean success among the entries this leaderboard can re-run: verified rows first, "
                "then rows not re-run yet, then flagged ones; floors (blind push, random) below, unranked"
            )
        if self.kind == UNRANKED:
            return f"Unranked. Blind push: {self.blind_push}; {OBSERVATION_REASON}"
        if self.kind == SELF_REPORTED_TABLE:
            return "Not ranked: nothing here can be re-run by this leaderboard, the numbers are the submitters'"
        return "Not ranked: no protocol recorded"


def _table_kind(entry: Entry) -> str:
    if entry.legacy:
        return LEGACY_TABLE
    if entry.trust.level == SELF_REPORTED:
        return SELF_REPORTED_TABLE
    return RANKED if is_ranked(entry.key[3]) else UNRANKED


def _order(table: Table) -> tuple:
    suite_names = list(suites())
    position = (TABLE_KINDS.index(table.kind), suite_names.index(table.suite))
    if table.legacy:
        return position
    _, robot, preset, noise_mode = table.key
    return (*position, ROBOTS.index(robot), suite_presets(table.suite).index(preset), NOISE_MODES.index(noise_mode))


def _note(entry: Entry) -> str:
    if entry.legacy:
        episodes = min(t["episodes"] for t in entry.doc["tasks"].values())
        noise = entry.doc.get("pose_noise", {}).get("position_m", 0.0) * 1000
        return f"{entry.doc.get('robot', '?')}, {episodes} episodes per task, {noise:.0f} mm noise"
    notes = []
    if entry.floor:
        notes.append("floor: a scripted controller no benchmark should let pass")
    if entry.doc.get("zero_shot") is True:
        notes.append("zero-shot transfer: trained under another robot or protocol")
    protocol = entry.doc["protocol"]
    if protocol["horizon"] < protocol["env_horizon_limit"]:
        notes.append(f"horizon {protocol['horizon']} of {protocol['env_horizon_limit']}")
    if entry.trust.level == SELF_REPORTED:
        notes.append(entry.trust.reason)
    elif entry.stale:
        notes.append("verification is of an earlier version of this file")
    return "; ".join(notes)


def _blind_push_line(key: tuple[str, ...], entries: list[Entry]) -> str:
    pushes = [e for e in entries if e.key == key and e.doc.get("policy") == "blind_push"]
    if pushes:
        best = max(pushes, key=lambda e: e.doc["mean_success"])
        return f"{best.doc['mean_success']:.3f} mean success (entry {best.name})"
    if key in BLIND_PUSH_OBSERVATION:
        mean, episodes = BLIND_PUSH_OBSERVATION[key]
        return f"{mean:.3f} mean success (measured over {episodes} episodes)"
    return "not measured for this protocol (submit a blind_push entry)"


def _rank_rows(table: Table) -> None:
    """Order the rows; number them in a ranked table (equal tier and mean share a rank), floors last."""
    if not table.ranked:
        table.rows.sort(key=lambda r: (-r.entry.doc["mean_success"], r.entry.name))
        for row in table.rows:
            row.rank = "–"
        return
    table.rows.sort(
        key=lambda r: (r.entry.floor, STATUS_TIERS[r.entry.status], -r.entry.doc["mean_success"], r.entry.name)
    )
    previous, rank = None, 0
    for i, row in enumerate(table.rows, 1):
        if row.entry.floor:
            row.rank = FLOOR
            continue
        place = (STATUS_TIERS[row.entry.status], row.entry.doc["mean_success"])
        if place != previous:
            rank, previous = i, place
        row.rank = str(rank)


def tables(entries: list[Entry]) -> list[Table]:
    """One table per protocol and kind: the ranked readings (``in_hand`` first, then ``hidden``), then the unranked
    ``observation`` tables, then the self-reported entries, then one legacy table per suite."""
    out: dict[tuple, Table] = {}
    for entry in entries:
        kind = _table_kind(entry)
        if (kind, entry.key) not in out:
            blind_push = _blind_push_line(entry.key, entries) if kind == UNRANKED else ""
            out[kind, entry.key] = Table(kind, entry.key, list(columns(entry.doc)), blind_push=blind_push)
        out[kind, entry.key].rows.append(Row("", entry, _note(entry), [], []))
    for table in out.values():
        _rank_rows(table)
        for row in table.rows:
            cols = columns(row.entry.doc)
            row.cells = [cols[c] for c in table.columns]
            comparison = row.entry.comparison
            flags = comparison["columns"] if comparison else {}
            row.cell_flags = [flags[c]["inside"] if c in flags else None for c in table.columns]
    return sorted(out.values(), key=_order)


def _md(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _badge_md(entry: Entry) -> str:
    status = entry.status
    if status == FLAGGED:
        return "**flagged**: claim and re-measurement differ beyond their noise"
    return "not re-run" if status == UNVERIFIED else status


def _remeasured(entry: Entry) -> str:
    comparison = entry.comparison
    if comparison is None:
        return "–"
    low, high = comparison["measured_ci95"]
    seeds = entry.verification["seed_start"]
    return f"{comparison['measured_mean']:.2f} [{low:.2f}, {high:.2f}] ({comparison['episodes']}/task, seeds {seeds}+)"


def render_markdown(board: list[Table]) -> str:
    """The markdown leaderboard: the ranked tables, the unranked readings, the self-reported entries, legacy."""
    lines = [
        "# Leaderboard",
        "",
        "Generated by `python leaderboard/build.py` from `leaderboard/submissions/` (and `leaderboard/verified/`);",
        "the same tables with charts: `leaderboard/site/index.html`. What the protocol is and what the status",
        "column means: [README.md](README.md). Only entries this leaderboard can re-run are ranked, verified ones",
        "first; the `observation` reading and self-reported entries are listed apart, never ranked.",
        "",
    ]
    if not board:
        lines += ["No submissions yet.", ""]
    for table in board:
        lines += [f"## {table.title}", "", table.protocol_line + ".", "", table.ranking_line + ".", ""]
        cols = table.columns
        head = "| # | entry | status | " + " | ".join(cols)
        if table.legacy:
            lines += [head + " | mean |", "|---" * (len(cols) + 4) + "|"]
        elif table.remeasured:
            lines += [head + " | mean [95% CI] | re-measured |", "|---" * (len(cols) + 5) + "|"]
        else:
            lines += [head + " | mean [95% CI] |", "|---" * (len(cols) + 4) + "|"]
        for row in table.rows:
            doc = row.entry.doc
            name = _md(row.entry.name) + (f" ({_md(row.note)})" if row.note else "")
            cells = [
                f"{rate:.2f}" + ("" if flag is not False else " ⚠")
                for (rate, *_), flag in zip(row.cells, row.cell_flags)
            ]
            line = f"| {row.rank} | {name} | {_badge_md(row.entry)} | " + " | ".join(cells)
            if table.legacy:
                line += f" | **{doc['mean_success']:.2f}** |"
            else:
                low, high = doc["mean_ci95"]
                line += f" | **{doc['mean_success']:.2f}** [{low:.2f}, {high:.2f}] |"
                if table.remeasured:
                    line += f" {_remeasured(row.entry)} |"
            lines.append(line)
        lines.append("")
    return "\n".join(lines)
