"""The ``imfo`` argument parser class: argparse with one-line errors and exit status 2."""

from __future__ import annotations

import argparse

__all__ = ["OneLineParser"]


class OneLineParser(argparse.ArgumentParser):
    """argparse with its error on one line (``imfo train: error: ...``), exit status 2; the
    subcommands' parsers inherit it (``add_subparsers`` uses the parent's class)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")
