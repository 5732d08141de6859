"""learning subpackage."""

__all__: list[str] = []
