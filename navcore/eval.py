"""Monte-Carlo evaluation (paper Section 7): filled in below."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study", choices=["rocks", "cellsize"])


def main(args: argparse.Namespace) -> int:
    raise SystemExit("eval: not written yet")
