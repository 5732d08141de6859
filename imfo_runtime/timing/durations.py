"""Fuzzy action durations learned from demonstrations (the planner's prior knowledge, Sec. 3.2).

The paper's ``T_A = (3, 4, 7, 9)`` is "what the system knows by experience" about an action's
duration. Here it is built from the demonstrated durations of each (action kind, speed class):
the support spans the outer quantiles (by default min and max) and the core the inner ones (by
default the quartiles), so a class with more spread demonstrations gets a wider trapezoid.
Hand-set values enter only as explicit overrides.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np

from imfo_runtime.timing.errors import TimingError, format_number
from imfo_runtime.timing.fuzzy import Trapezoid

__all__ = ["SPEED_ORDER", "DurationTable", "fuzzy_duration"]

# Slowest first: the order tables list speed classes in.
SPEED_ORDER = ("low", "normal", "high")

DurationKey = tuple[str, str]


def _check_quantiles(name: str, pair: tuple[float, float]) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in pair)
    except (TypeError, ValueError):
        raise TimingError(f"fuzzy_duration: {name} {pair!r}: need two numbers") from None
    if not 0.0 <= lo <= hi <= 1.0:
        raise TimingError(f"fuzzy_duration: {name} ({format_number(lo)}, {format_number(hi)}): "
                          "need 0 <= lo <= hi <= 1")
    return lo, hi


def fuzzy_duration(samples: np.ndarray | Sequence[float], *,
                   core_quantiles: tuple[float, float] = (0.25, 0.75),
                   support_quantiles: tuple[float, float] = (0.0, 1.0)) -> Trapezoid:
    """A fuzzy duration ``(p, m, n, q)`` from demonstrated durations, by quantiles.

    Args:
        samples: durations in seconds, shape ``(N,)`` (finite, > 0); one sample gives a crisp
            number.
        core_quantiles: quantiles for ``m`` and ``n`` (linear interpolation).
        support_quantiles: quantiles for ``p`` and ``q``; must enclose the core quantiles.

    Returns:
        A normal trapezoid.

    Raises:
        TimingError: no samples, a sample not finite or not positive, quantiles out of order.
    """
    try:
        values = np.asarray(samples, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TimingError(f"fuzzy_duration: samples {samples!r}: need numbers") from None
    if values.size == 0:
        raise TimingError("fuzzy_duration: samples: empty: need at least one duration")
    bad = np.flatnonzero(~np.isfinite(values) | (values <= 0))
    if bad.size:
        i = int(bad[0])
        raise TimingError(f"fuzzy_duration: samples[{i}] = {format_number(values[i])}: "
                          "need a finite duration > 0")
    core = _check_quantiles("core_quantiles", core_quantiles)
    support = _check_quantiles("support_quantiles", support_quantiles)
    if not (support[0] <= core[0] and core[1] <= support[1]):
        raise TimingError(f"fuzzy_duration: support_quantiles {support} must enclose "
                          f"core_quantiles {core}")
    p, m, n, q = np.quantile(values, [support[0], core[0], core[1], support[1]])
    # np.quantile is monotone in the level up to rounding; keep the order exact.
    m, n, q = max(m, p), max(n, m), max(q, n)
    return Trapezoid(float(p), float(m), float(n), float(q))


def _as_trapezoid(key: DurationKey, value: object) -> Trapezoid:
    if isinstance(value, Trapezoid):
        return value
    try:
        numbers = tuple(float(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise TimingError(f"duration table: override {key}: {value!r}: need a Trapezoid or "
                          "four numbers p, m, n, q") from None
    if len(numbers) != 4:
        raise TimingError(f"duration table: override {key}: {len(numbers)} numbers: need four "
                          "(p, m, n, q)")
    return Trapezoid(*numbers)


def _speed_rank(speed: str) -> tuple[int, str]:
    return (SPEED_ORDER.index(speed) if speed in SPEED_ORDER else len(SPEED_ORDER), speed)


def _check_key(key: object) -> DurationKey:
    if (not isinstance(key, tuple) or len(key) != 2
            or not all(isinstance(k, str) and k for k in key)):
        raise TimingError(f"duration table: key {key!r}: need (kind, speed), two non-empty strings")
    return key


@runtime_checkable
class _HasActions(Protocol):
    """A demonstration set: anything with an ``actions`` iterable (``demos.DemoSet``)."""

    @property
    def actions(self) -> Iterable[Any]: ...


@dataclass(frozen=True, slots=True)
class DurationTable:
    """Immutable map ``(kind, speed) -> Trapezoid``, e.g. ``("reach", "low")``.

    Build it with :meth:`from_samples`, :meth:`from_records` or :meth:`from_actions` (learned from
    demonstrations), then :meth:`with_overrides` for hand-set entries.
    """

    entries: tuple[tuple[DurationKey, Trapezoid], ...]
    _index: dict[DurationKey, Trapezoid] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        index: dict[DurationKey, Trapezoid] = {}
        for key, value in self.entries:
            key = _check_key(key)
            if not isinstance(value, Trapezoid):
                raise TimingError(f"duration table: entry {key}: {type(value).__name__}: "
                                  "need a Trapezoid")
            index[key] = value
        ordered = tuple(sorted(index.items(), key=lambda kv: (kv[0][0], _speed_rank(kv[0][1]))))
        object.__setattr__(self, "entries", ordered)
        object.__setattr__(self, "_index", index)

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_samples(cls, samples: Mapping[DurationKey, Sequence[float]], *,
                     core_quantiles: tuple[float, float] = (0.25, 0.75),
                     support_quantiles: tuple[float, float] = (0.0, 1.0),
                     overrides: Mapping[DurationKey, Any] | None = None) -> DurationTable:
        """One :func:`fuzzy_duration` per ``(kind, speed)`` from its duration samples."""
        entries = []
        for key, values in samples.items():
            key = _check_key(key)
            try:
                trap = fuzzy_duration(values, core_quantiles=core_quantiles,
                                      support_quantiles=support_quantiles)
            except TimingError as exc:
                raise TimingError(f"duration table {key}: {exc}") from None
            entries.append((key, trap))
        return cls(tuple(entries)).with_overrides(overrides or {})

    @classmethod
    def from_records(cls, records: Iterable[tuple[str, str, float]], **kwargs: Any) -> DurationTable:
        """From ``(kind, speed, duration)`` triples; keyword options as :meth:`from_samples`."""
        grouped: dict[DurationKey, list[float]] = {}
        for i, record in enumerate(records):
            try:
                kind, speed, duration = record
            except (TypeError, ValueError):
                raise TimingError(f"duration table: record {i}: {record!r}: need "
                                  "(kind, speed, duration)") from None
            grouped.setdefault(_check_key((kind, speed)), []).append(duration)
        if not grouped:
            raise TimingError("duration table: records: empty: need at least one duration")
        return cls.from_samples(grouped, **kwargs)

    @classmethod
    def from_actions(cls, actions: Iterable[Any] | _HasActions, **kwargs: Any) -> DurationTable:
        """From demonstrated actions: anything with ``.kind``, ``.speed`` and ``.duration``.

        A demonstration set (``.actions``) is accepted as well. Keyword options as
        :meth:`from_samples`.
        """
        items = actions.actions if isinstance(actions, _HasActions) else actions
        return cls.from_records(((a.kind, a.speed, float(a.duration)) for a in items), **kwargs)

    @classmethod
    def from_dict(cls, data: Mapping[str, Mapping[str, Sequence[float]]]) -> DurationTable:
        """Inverse of :meth:`to_dict`: ``{kind: {speed: [p, m, n, q]}}``."""
        entries = []
        for kind, per_speed in data.items():
            for speed, value in per_speed.items():
                key = _check_key((kind, speed))
                entries.append((key, _as_trapezoid(key, value)))
        return cls(tuple(entries))

    def with_overrides(self, overrides: Mapping[DurationKey, Any]) -> DurationTable:
        """A new table where ``overrides`` (Trapezoid or ``(p, m, n, q)``) replace or add entries."""
        merged = dict(self._index)
        for key, value in overrides.items():
            key = _check_key(key)
            merged[key] = _as_trapezoid(key, value)
        return DurationTable(tuple(merged.items()))

    # -- queries -----------------------------------------------------------------------------
    @property
    def kinds(self) -> tuple[str, ...]:
        """The action kinds, sorted."""
        return tuple(sorted({kind for (kind, _), _ in self.entries}))

    def __len__(self) -> int:
        return len(self.entries)

    def __contains__(self, key: object) -> bool:
        return key in self._index

    def __getitem__(self, key: DurationKey) -> Trapezoid:
        return self.get(*key)

    def get(self, kind: str, speed: str) -> Trapezoid:
        """The fuzzy duration of ``kind`` at ``speed``.

        Raises:
            TimingError: no such entry (the message lists what the table has for ``kind``).
        """
        try:
            return self._index[(kind, speed)]
        except KeyError:
            have = ", ".join(self.speeds(kind)) or "none"
            raise TimingError(f"duration table: no entry for ({kind!r}, {speed!r}); speeds for "
                              f"{kind!r}: {have}") from None

    def speeds(self, kind: str) -> dict[str, Trapezoid]:
        """``{speed: Trapezoid}`` for one kind, slowest class first (empty if unknown)."""
        return {speed: trap for (k, speed), trap in self.entries if k == kind}

    def task(self, kinds: Sequence[str]) -> tuple[Mapping[str, Trapezoid], ...]:
        """The planner's ``remaining`` argument for a sequence of action kinds.

        Raises:
            TimingError: a kind the table does not know.
        """
        out = []
        shared: dict[str, Mapping[str, Trapezoid]] = {}
        for i, kind in enumerate(kinds):
            per_speed = shared.get(kind)
            if per_speed is None:
                speeds = self.speeds(kind)
                if not speeds:
                    raise TimingError(f"duration table: task action {i} kind {kind!r}: unknown;"
                                      f" known kinds: {', '.join(self.kinds) or 'none'}")
                # Read-only and shared by the actions of one kind (the planner converts it once).
                per_speed = shared[kind] = MappingProxyType(speeds)
            out.append(per_speed)
        return tuple(out)

    def to_dict(self) -> dict[str, dict[str, list[float]]]:
        """Plain data ``{kind: {speed: [p, m, n, q]}}`` (heights are 1 for learned entries)."""
        out: dict[str, dict[str, list[float]]] = {}
        for (kind, speed), trap in self.entries:
            out.setdefault(kind, {})[speed] = list(trap.as_tuple())
        return out

