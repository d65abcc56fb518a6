"""The leaderboard: check the results files under ``leaderboard/submissions/``, re-run what can be re-run, rank it
within one protocol, and render ``LEADERBOARD.md`` and the static site ``leaderboard/site/``.

    python leaderboard/build.py                      # check everything, write LEADERBOARD.md and site/
    python leaderboard/build.py --check FILE         # check one results file, exit 1 with one line per problem
    python leaderboard/build.py --verify [FILE ...]  # re-evaluate on fresh salted seeds (default: every verifiable
                                                     # entry not verified yet), write verified/<name>.json, rebuild
        --episodes N   episodes per task of a verification (recorded; default: the protocol's, at least half of it)
        --backend ray [--address auto]  run the re-evaluation's tasks as Ray tasks (docs/scaling.md)
    python leaderboard/build.py --audit K            # re-run K random episodes of every claim and every verified
                                                     # record; any outcome that differs refuses the board
        --audit-seed S fix the choice of episodes (default: drawn at random each time, and printed)

A submission is the JSON that ``mani-assembly evaluate ... --out FILE`` writes (``schema_version`` 2), unchanged, with
an optional top-level ``"name"`` (what the tables call it) and ``"zero_shot": true`` for a checkpoint evaluated under
another robot or protocol than the one it was trained with. One table per protocol (suite x robot x preset x noise
mode); only entries this leaderboard can re-run are ranked, verified ones first; self-reported entries are listed
apart, unranked, and so is every entry under the ``observation`` reading. Anything off-protocol is rejected (exit 1,
one line per reason, naming the file). Schema-1 files carry no protocol fields: they are listed, unranked, as legacy.
See leaderboard/README.md for the protocol, the verification records, the audit and what the badges mean.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from functools import partial
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:  # run as a script: the leaderboard package is this file's folder
    sys.path.insert(0, str(ROOT))

from leaderboard.audit import audit, run_episode  # noqa: E402
from leaderboard.checks import UNVERIFIED, check_submission, read_json  # noqa: E402
from leaderboard.submissions import load_submissions  # noqa: E402
from leaderboard.tables import render_markdown, tables  # noqa: E402
from leaderboard.trust import VerificationRefused, verify  # noqa: E402
from mani_assembly.distributed import add_backend_arguments  # noqa: E402
from mani_assembly.evaluation.evaluate import evaluate  # noqa: E402


# ------------------------------------------------------------------------------------------------- the command
def build(
    submissions: Path,
    verified: Path,
    out: Path | None,
    site: Path | None,
    root: Path = ROOT,
    load_checkpoints: bool = True,
    audit_episodes: int = 0,
    audit_seed: int | None = None,
    run: Callable[[str, dict, str, int], int] = run_episode,
) -> int:
    """Check every submission (and audit ``audit_episodes`` episodes of each claim and record), then write the
    markdown and the site; 1, and nothing written, if any file is rejected or any audited outcome differs."""
    entries, errors = load_submissions(submissions, verified, root, load_checkpoints or audit_episodes > 0)
    if not errors and audit_episodes > 0:
        errors = audit(entries, audit_episodes, audit_seed, root, run)
    for e in errors:
        print(e, file=sys.stderr)
    if errors:
        return 1
    board = tables(entries)
    if out is not None:
        out.write_text(render_markdown(board))
        print(f"wrote {out} ({len(entries)} entries, {len(board)} tables)")
    if site is not None:
        from leaderboard import html_site

        curves = root / "baselines" / "checkpoints" / "learning_curves.png"
        html_site.write_site(board, site, learning_curves=curves if curves.is_file() else None)
        print(f"wrote {site}/index.html")
    return 0


def _check_one(path: Path, root: Path) -> int:
    doc, problem = read_json(path)
    problems, trust = ([problem], None) if problem else check_submission(doc, root)
    for p in problems:
        print(f"{path}: {p}", file=sys.stderr)
    if problems:
        print(f"{path}: invalid")
        return 1
    print(f"{path}: valid, {trust.level if trust.level != UNVERIFIED else 'verifiable'} ({trust.reason})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", type=Path, default=None, help="check one results file and exit")
    parser.add_argument("--verify", type=Path, nargs="*", default=None, metavar="FILE", help="re-run submissions")
    parser.add_argument("--episodes", type=int, default=None, help="--verify: episodes per task (default: protocol)")
    parser.add_argument("--workers", type=int, default=2, help="--verify: worker processes")
    add_backend_arguments(parser)
    parser.add_argument("--force", action="store_true", help="--verify (no FILE): also re-run verified entries")
    parser.add_argument("--audit", type=int, default=0, metavar="K", help="re-run K episodes of each claim and record")
    parser.add_argument("--audit-seed", type=int, default=None, help="--audit: fix the choice of episodes")
    parser.add_argument("--submissions", type=Path, default=HERE / "submissions")
    parser.add_argument("--verified", type=Path, default=HERE / "verified")
    parser.add_argument("--out", type=Path, default=HERE / "LEADERBOARD.md")
    parser.add_argument("--site", type=Path, default=HERE / "site")
    parser.add_argument("--root", type=Path, default=ROOT, help="the checkpoint paths are relative to it")
    args = parser.parse_args(argv)
    if args.audit < 0:
        parser.error(f"--audit {args.audit}: the number of episodes per claim must be >= 0")
    if args.check:
        return _check_one(args.check, args.root)
    refused = 0
    if args.verify is not None:
        files = args.verify
        if not files:
            entries, _ = load_submissions(args.submissions, args.verified, args.root)
            files = [
                args.submissions / e.file
                for e in entries
                if e.trust.level == UNVERIFIED and (args.force or e.verification is None or e.stale)
            ]
            print(f"verifying {len(files)} submission(s)" + ("" if files else ": none left to verify"))
        on_backend = partial(evaluate, backend=args.backend, address=args.address)
        for path in files:
            try:
                record = verify(path, args.verified, args.root, args.episodes, args.workers, evaluate_fn=on_backend)
            except VerificationRefused as error:
                print(f"refused: {error}", file=sys.stderr)
                refused += 1
                continue
            c = record["comparison"]
            print(
                f"{path.name}: claimed {c['claimed_mean']:.3f}, re-measured {c['measured_mean']:.3f} "
                f"[{c['measured_ci95'][0]:.3f}, {c['measured_ci95'][1]:.3f}] on {record['episodes']} episodes per "
                f"task from seed {record['seed_start']}: {'consistent' if c['consistent'] else 'FLAGGED'}"
            )
    # The plain build leaves the weights-only loads to --check, --verify, --audit and the tests: it stays free of torch.
    status = build(
        args.submissions,
        args.verified,
        args.out,
        args.site,
        args.root,
        load_checkpoints=args.verify is not None,
        audit_episodes=args.audit,
        audit_seed=args.audit_seed,
    )
    return 1 if refused else status


if __name__ == "__main__":
    sys.exit(main())
