"""The project's one error type for bad input.

Every message is one line that names the field, the value, and what is allowed, e.g.
``action 3: field 'has' column 10 (timestamp): value 1.2 at frame 5 is not > 1.4 at frame 4``.
The CLI turns these into exit status 2; the runtime answers them on its error key.
"""

from __future__ import annotations

__all__ = ["FrameError", "InputError", "TooFastError"]


class InputError(ValueError):
    """Bad input (file, argument, payload, widget value); the message is one line."""


class FrameError(InputError):
    """Bad input found at one frame of a recording or demonstration; the frame is a field.

    Attributes:
        frame: the frame index (0-based) the message names first.
    """

    def __init__(self, message: str, *, frame: int) -> None:
        super().__init__(message)
        self.frame = frame


class TooFastError(InputError):
    """A requested duration the JACO cannot physically do: the refusal, with its figures as fields.

    Code that acts on the refusal (retry at the fastest feasible duration, report it) reads the
    fields, never the message text.

    Attributes:
        duration_s: the duration asked for (s).
        fastest_s: the fastest feasible duration (s, on the search's 0.01 s grid, as the
            message states it), or None when no slower duration is feasible either.
    """

    def __init__(self, message: str, *, duration_s: float, fastest_s: float | None) -> None:
        super().__init__(message)
        self.duration_s = duration_s
        self.fastest_s = fastest_s
