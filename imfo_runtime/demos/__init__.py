"""demos subpackage."""

__all__: list[str] = []
