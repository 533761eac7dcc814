"""Shared helpers of the ``robmpc`` subcommands: argument types, tables, figures."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from robmpc.backends import available_solvers


def _format_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """Render rows as a fixed-width plain-text table (also valid GitHub markdown)."""
    cells = [[str(h) for h in header]] + [
        [f"{v:.6g}" if isinstance(v, float) else str(v) for v in row] for row in rows
    ]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in cells]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def _list_of(kind: Callable[[str], Any], what: str, choices: Sequence[str] | None = None) -> Any:
    """argparse type: comma-separated list of ``kind`` values (optionally from ``choices``)."""

    def parse(text: str) -> list[Any]:
        items = [t.strip() for t in text.split(",") if t.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"empty list of {what}")
        out = []
        for t in items:
            try:
                v = kind(t)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{t!r} is not a valid {what}") from None
            if choices is not None and v not in choices:
                raise argparse.ArgumentTypeError(
                    f"unknown {what} {t!r}; choose from {', '.join(choices)}"
                )
            out.append(v)
        return out

    return parse


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise ValueError(text)
    return v


def _nonneg_int(text: str) -> int:
    v = int(text)
    if v < 0:
        raise ValueError(text)
    return v


def _positive_float(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise ValueError(text)
    return v


def _size(text: str) -> tuple[int, int, int]:
    parts = text.lower().split("x")
    if len(parts) != 3:
        raise ValueError(text)
    nx, nu, N = (int(p) for p in parts)
    if min(nx, nu, N) < 1:
        raise ValueError(text)
    return nx, nu, N


def _type(kind: Callable[[str], Any], what: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a valid {what}") from None

    return parse


def _check_solvers(parser: argparse.ArgumentParser, names: Sequence[str]) -> None:
    cv = any(n.startswith("cvxpy:") for n in names)
    installed = available_solvers(cvxpy=cv)
    bad = [n for n in names if n not in installed]
    if bad:
        shown = ", ".join(available_solvers(cvxpy=False)) + ", cvxpy:<SOLVER>"
        parser.error(f"unknown or not installed solver(s) {', '.join(bad)}; installed: {shown}")


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - plot extra not installed
        return None
    return plt


def _save(fig: Any, path: Path, written: list[Path]) -> None:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    written.append(path)
    import matplotlib.pyplot as plt

    plt.close(fig)
