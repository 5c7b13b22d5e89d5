"""Benchmarks printing one JSON object per line: {"name", "value", "unit"}."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeat", type=int, default=5)


def main(args: argparse.Namespace) -> int:
    raise SystemExit("bench: not written yet")
