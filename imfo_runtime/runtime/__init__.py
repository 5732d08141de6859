"""runtime subpackage."""

__all__: list[str] = []
