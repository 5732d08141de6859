"""The project's one error type for bad input.

Every message is one line that names the field, the value, and what is allowed, e.g.
``action 3: field 'has' column 10 (timestamp): value 1.2 at frame 5 is not > 1.4 at frame 4``.
The CLI turns these into exit status 2; the runtime answers them on its error key.
"""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input (file, argument, payload, widget value); the message is one line."""
