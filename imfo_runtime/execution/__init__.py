"""execution subpackage."""

__all__: list[str] = []
