"""Notebook widgets for IMFO Workbench; they only call imfo_runtime."""

__all__: list[str] = []
