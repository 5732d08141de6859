"""timing subpackage."""

__all__: list[str] = []
