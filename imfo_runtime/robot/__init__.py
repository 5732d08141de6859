"""robot subpackage."""

__all__: list[str] = []
