"""The loop both evaluators' command lines share: each sequence evaluated in turn, its
rows written (one CSV, or one per sequence in a folder), a summary table printed, a bad
sequence a one-line error (exit status 2)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from tracking.errors import ConfigError

# evaluate(path) -> (name, scores, write(csv_path)); summary([(name, scores)]) -> text
Evaluation = tuple[str, Any, Callable[[Path], None]]


def evaluate_all(
    prog: str,
    paths: Sequence[str],
    out: str | None,
    evaluate: Callable[[str], Evaluation],
    summary: Callable[[list[tuple[str, Any]]], str],
) -> int:
    """Run `evaluate` on every path; returns the exit status."""
    results = []
    for p in paths:
        try:
            name, scores, write = evaluate(p)
        except (ConfigError, ValueError) as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        if out:
            target = Path(out)
            if len(paths) > 1:
                target.mkdir(parents=True, exist_ok=True)
                target = target / f"{name}.csv"
            write(target)
        results.append((name, scores))
    print(summary(results))
    return 0
