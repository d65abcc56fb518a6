"""The static site (``leaderboard/site/``): built from fixture submissions into a temporary folder and read back with
the standard library's HTML parser: balanced tags, one table per protocol and kind (ranked, the unranked observation
reading, self-reported, legacy) with one row per entry, floors marked, every image and stylesheet a file of the site,
nothing external, under 1 MB."""

from __future__ import annotations

import json
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest
from test_leaderboard import MIXED, board, v1_results, v2_results, write
from test_leaderboard_trust import FakeEvaluate, save_checkpoint

from leaderboard import submissions, tables, trust

VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}
PNG = b"\x89PNG\r\n\x1a\n"


class SiteParser(HTMLParser):
    """Tag balance, tables (id -> [cells per body row], header cells), and every referenced file."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.problems: list[str] = []
        self.tables: dict[str, dict] = {}
        self.refs: list[str] = []
        self.scripts = 0
        self.text: list[str] = []
        self._table = self._section = None
        self._row: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "script":
            self.scripts += 1
        if tag == "img":
            self.refs.append(attrs.get("src", ""))
            if not attrs.get("alt"):
                self.problems.append(f"img {attrs.get('src')} has no alt text")
        if tag == "link":
            self.refs.append(attrs.get("href", ""))
        if tag == "a" and not attrs.get("href", "").startswith("#"):
            self.refs.append(attrs.get("href", ""))
        if tag in VOID:
            return
        self.stack.append(tag)
        if tag == "table":
            self._table = {"head": 0, "rows": []}
            self.tables[attrs.get("id", f"unnamed-{len(self.tables)}")] = self._table
        elif tag in ("thead", "tbody"):
            self._section = tag
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._row.append(tag)

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if tag not in VOID:
            self.handle_endtag(tag)

    def handle_endtag(self, tag):
        if tag in VOID:
            self.problems.append(f"end tag for void element <{tag}>")
            return
        if not self.stack or self.stack[-1] != tag:
            self.problems.append(f"</{tag}> closes <{self.stack[-1] if self.stack else 'nothing'}>")
            return
        self.stack.pop()
        if tag == "tr" and self._row is not None:
            if self._section == "thead":
                self._table["head"] = len(self._row)
            else:
                self._table["rows"].append(len(self._row))
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        self.text.append(data)


def parse_site(site: Path) -> SiteParser:
    parser = SiteParser()
    parser.feed((site / "index.html").read_text())
    parser.close()
    assert parser.problems == [] and parser.stack == [], (parser.problems, parser.stack)
    assert parser.scripts == 0
    for ref in parser.refs:
        assert "://" not in ref and not ref.startswith("//"), f"external reference {ref}"
        assert not Path(ref).is_absolute() and ".." not in Path(ref).parts, ref
        assert (site / ref).is_file(), f"{ref} is not in the site"
    total = sum(p.stat().st_size for p in site.rglob("*") if p.is_file())
    assert total < 1_000_000, f"site is {total} bytes"
    return parser


@pytest.fixture
def fixture_board(tmp_path):
    """A repo root with submissions in three protocols, a verified and a flagged entry, a floor, a self-reported
    one, one under the unranked observation reading, a legacy one, a hostile name, and the learning curves."""
    root = tmp_path / "repo"
    subs, verified = root / "leaderboard" / "submissions", root / "leaderboard" / "verified"
    good = save_checkpoint(root, "ckpt/good.pt")
    bad = save_checkpoint(root, "ckpt/bad.pt", {"note": "different weights"})
    write(subs, "good", v2_results([80] * 8, policy="ppo:ckpt/good.pt", checkpoint_sha256=good, name="Good PPO"))
    write(subs, "bad", v2_results([97] * 8, policy="hybrid:ckpt/bad.pt", checkpoint_sha256=bad, name="Too good"))
    write(subs, "mt", v2_results(MIXED, name="<script>alert(1)</script> & co"))
    write(subs, "private", v2_results([60] * 8, policy="ppo:private/x.pt", checkpoint_sha256="0" * 64))
    write(subs, "observed", v2_results([30] * 8, noise_mode="observation", name="observed"))
    write(subs, "push", v2_results([20] * 8, policy="blind_push", name="blind push"))
    write(subs, "steps", v2_results(lambda t: 20, suite="assemblies", robot="floating_panda_gripper", name="steps"))
    write(subs, "old", v1_results([10] * 8))
    for name, rate in (("good", 0.8), ("bad", 0.4)):
        trust.verify(subs / f"{name}.json", verified, root, episodes=50, evaluate_fn=FakeEvaluate(rate))
    curves = root / "baselines" / "checkpoints" / "learning_curves.png"
    curves.parent.mkdir(parents=True)
    shutil.copyfile(board.ROOT / "baselines" / "checkpoints" / "learning_curves.png", curves)
    return root, subs, verified


def test_the_site_parses_with_one_table_per_protocol_and_a_row_per_entry(fixture_board):
    root, subs, verified = fixture_board
    site = root / "leaderboard" / "site"
    assert board.build(subs, verified, root / "LEADERBOARD.md", site, root) == 0
    parser = parse_site(site)
    width = 3 + 8 + 2  # rank, entry, status, the pegs, mean, re-measured
    assert parser.tables == {
        "table-fmb-panda-paper-in-hand": {"head": width, "rows": [width] * 4},
        "table-assemblies-floating-panda-gripper-plan-in-hand": {"head": 3 + 6 + 2, "rows": [3 + 6 + 2]},
        "table-unranked-fmb-panda-paper-observation": {"head": width, "rows": [width]},
        "table-self-reported-fmb-panda-paper-in-hand": {"head": width - 1, "rows": [width - 1]},  # no re-measure
        "table-legacy-fmb": {"head": 3 + 8 + 1, "rows": [3 + 8 + 1]},
    }
    charts = sorted(p.name for p in (site / "charts").iterdir())
    assert charts == [f"{t[len('table-') :]}.png" for t in sorted(parser.tables)]
    assert all((site / "charts" / c).read_bytes().startswith(PNG) for c in charts)
    assert "learning_curves.png" in parser.refs and "style.css" in parser.refs
    text = " ".join(" ".join(parser.text).split())
    assert "<script>alert(1)</script> & co" in text  # shown as text, escaped in the markup
    html = (site / "index.html").read_text()
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; co" in html
    for badge in ("verified", "flagged", "self-reported", "not re-run", "legacy"):
        assert f">{badge}</span>" in html
    assert '<td class="rank floor">floor</td>' in html and "Blind push: not measured for this protocol" in html
    assert "self-reported (not ranked)</h2>" in html and "noise observation (unranked)</h2>" in html
    md = (root / "LEADERBOARD.md").read_text()
    assert "| 1 | Good PPO | verified |" in md and "| 2 | <script>alert(1)</script> & co | not re-run |" in md
    assert "| 3 | Too good | **flagged**" in md and "| floor | blind push (floor: " in md
    assert "| – | private (checkpoint private/x.pt is not shipped) | self-reported" in md


def test_a_rebuild_replaces_its_files_but_keeps_the_screenshot_and_gitignore(fixture_board):
    root, subs, verified = fixture_board
    site = root / "site"
    site.mkdir()
    for name in ("screenshot.png", ".gitignore", "stale.html"):
        (site / name).write_text("x")
    (site / "charts").mkdir()
    (site / "charts" / "old-table.png").write_text("x")
    (root / "baselines" / "checkpoints" / "learning_curves.png").unlink()
    assert board.build(subs, verified, None, site, root) == 0
    names = sorted(p.relative_to(site).as_posix() for p in site.rglob("*") if p.is_file())
    assert ".gitignore" in names and "screenshot.png" in names
    assert "stale.html" not in names and "charts/old-table.png" not in names and "learning_curves.png" not in names
    parse_site(site)


def test_the_committed_submissions_build_a_valid_site(tmp_path):
    site = tmp_path / "site"
    assert board.build(board.HERE / "submissions", board.HERE / "verified", None, site) == 0
    parser = parse_site(site)
    entries, _ = submissions.load_submissions(board.HERE / "submissions", board.HERE / "verified")
    for table in tables.tables(entries):
        assert len(parser.tables[f"table-{table.slug}"]["rows"]) == len(table.rows)
    assert sum(len(r) for r in (t["rows"] for t in parser.tables.values())) == len(entries)


def test_the_site_folder_is_gitignored_but_for_its_gitignore():
    assert (board.HERE / "site" / ".gitignore").read_text().splitlines()[1:] == ["*", "!.gitignore"]
    verified = board.HERE / "verified"
    for record in verified.glob("*.json") if verified.is_dir() else ():
        assert json.loads(record.read_text())["verification_schema"] == trust.VERIFICATION_SCHEMA_VERSION
