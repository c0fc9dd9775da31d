"""The tests of t2r-plugin. ``REPO``: the checkout they run in."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
