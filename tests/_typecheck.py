"""The run-time type checker the jaxtyping import hook applies to the core (tests/conftest.py).

beartype with the PEP 484 numeric tower on: an ``int`` is accepted where ``float`` is annotated,
as mypy accepts it (``Trapezoid(3, 6, 9, 10)``), so the two checkers agree on what a number is.
"""

from __future__ import annotations

from beartype import BeartypeConf, beartype

__all__ = ["typechecked"]

typechecked = beartype(conf=BeartypeConf(is_pep484_tower=True))
