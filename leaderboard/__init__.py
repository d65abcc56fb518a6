"""The leaderboard: ``python leaderboard/build.py`` checks, verifies, audits and ranks the results files."""
