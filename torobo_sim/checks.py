"""One validator for every value a user sets: the fields of a task file's sections and the
``--set SECTION.KEY=VALUE`` overrides go through ``Field.check`` / ``check_section``.

A ``Field`` states a value's type, whether it must be given, its default and its range; the five
value sections' tables, and the frozen dataclass of each, live in ``torobo_sim.params``; the
``[task]`` table's in ``torobo_sim.env.task``. Numbers must be finite; a violation is a one-line ``UserError`` naming the
place (file or override), the section, the field and the value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from torobo_sim.errors import UserError

REQUIRED = object()  # a field without a default must be given


@dataclass(frozen=True)
class Field:
    """One field: ``kind`` float, int, str or bool; ``low``/``high`` bounds (``*_open``: excluded);
    ``choices`` for strings; ``default`` (``REQUIRED``: must be given; None: off)."""

    kind: type
    default: object = REQUIRED
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    unit: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def expected(self) -> str:
        """What a valid value is, in words: 'a finite number in (0, 4]'."""
        if self.kind is str:
            return f"one of {', '.join(self.choices)}" if self.choices else "a string"
        if self.kind is bool:
            return "true or false"
        what = "a finite number" if self.kind is float else "an integer"
        lo, hi = (_bound(b, self.kind) for b in (self.low, self.high))
        if lo is not None and hi is not None:
            return f"{what} in {'(' if self.low_open else '['}{lo}, {hi}{')' if self.high_open else ']'}"
        if lo is not None:
            return f"{what} {'>' if self.low_open else '>='} {lo}"
        if hi is not None:
            return f"{what} {'<' if self.high_open else '<='} {hi}"
        return what

    def convert(self, value):
        """``value`` as this field's type, or ValueError (an int is a valid float; an
        integral float a valid int; None where the default is None, "off")."""
        if value is None and self.default is None:
            return None
        if self.kind is str:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ValueError
            return value
        if self.kind is bool:
            if not isinstance(value, bool):
                raise ValueError
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError
        if self.kind is int:
            if not float(value).is_integer():
                raise ValueError
            value = int(value)
        else:
            value = float(value)
        lo, hi = self.low, self.high
        if lo is not None and (value < lo or (self.low_open and value == lo)):
            raise ValueError
        if hi is not None and (value > hi or (self.high_open and value == hi)):
            raise ValueError
        return value


def check_section(where: str, section: str, values: dict, fields: dict[str, Field]) -> dict:
    """The section ``values`` checked against ``fields`` and completed with the defaults.

    ``where``: the place named in errors, e.g. ``"tasks/my.toml: "`` or ``"override "``.
    Unknown, missing and invalid fields are one-line UserErrors:
    ``tasks/my.toml: [human] stiffness = nan: expected a finite number in [0, 5000]``."""
    if not isinstance(values, dict):
        raise UserError(f"{where}[{section}]: expected a table of fields")
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise UserError(f"{where}[{section}] unknown field {unknown[0]!r}: expected one of {', '.join(fields)}")
    out = {}
    for name, f in fields.items():
        if name not in values:
            if f.required:
                raise UserError(f"{where}[{section}] missing field {name!r}")
            out[name] = f.default
            continue
        try:
            out[name] = f.convert(values[name])
        except ValueError:
            raise UserError(f"{where}[{section}] {name} = {_show(values[name])}: expected {f.expected()}") from None
    return out


def defaults(fields: dict[str, Field]) -> dict:
    """The defaults of a section whose every field has one."""
    return {k: f.default for k, f in fields.items()}


def _bound(b, kind) -> str | None:
    """A range bound as written in messages: integers in full, numbers in %g."""
    if b is None:
        return None
    return str(int(b)) if kind is int else f"{b:g}"


def _show(value) -> str:
    return repr(value) if isinstance(value, str) else str(value).lower() if isinstance(value, bool) else str(value)
