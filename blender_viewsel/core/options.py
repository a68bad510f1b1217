# SPDX-License-Identifier: GPL-3.0-or-later
"""How an option is described once, for every front end: the command line, the Blender panel, Python.

An options class is a frozen dataclass deriving from ``Options`` whose fields are made with ``option()``:
its name and type come from the field; ``option()`` gives the default, the range, the choices, the label
a person reads and the help. From that one description:

- ``cli.py`` generates the argparse arguments (flag ``--name-with-dashes``, ``Option.cli``);
- ``scene/properties.py`` generates the Blender properties (``Option.panel``), where ``automatic``
  spells None, which a Blender property cannot hold;
- ``Options.check_values`` refuses what is out of range or not a choice, with an ``OptionError``.

An ``OptionError`` names its option as the front end showing it does: ``str()`` gives the command
line's flag (``--partitions``), ``named(spell)`` another front end's name (the panel's label, "Regions").
The option classes themselves are in ``core/settings.py``.
"""

from __future__ import annotations

import functools
import math
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields

from .errors import ViewselError

_KEY = "blender_viewsel.option"
OPTION_MARK = "{option}"  # where an OptionError's message names its option


@dataclass(frozen=True)
class Choice:
    """One value an option may take, with the label and help a person reads."""

    value: str
    label: str
    help: str = ""
    aliases: tuple[str, ...] = ()  # other spellings the command line accepts for it


@dataclass(frozen=True)
class Option:
    """One option: what it is, what it may be, and how people see it."""

    name: str  # the field, the Blender property and (with dashes) the command-line flag
    kind: type  # int, float, str or bool
    default: object  # None: automatic (``automatic_means`` says what that is)
    label: str  # what the panel shows, and its error messages say
    help: str
    minimum: float | None = None
    maximum: float | None = None
    greater_than: float | None = None  # an open lower bound, instead of ``minimum``
    less_than: float | None = None  # an open upper bound, instead of ``maximum``
    unit: str = ""  # said after a range: "bits", "degrees per step"
    choices: tuple[Choice, ...] = ()
    open_choices: bool = False  # the choices are the panel's list; the command line takes any value
    automatic: object = None  # how a Blender property spells None (0, 0.0, "")
    automatic_means: str = ""  # what None resolves to, for the help
    words: tuple[str, ...] = ()  # words the command line takes besides values (``--partitions auto``)
    cli: bool = True  # a command-line flag
    panel: bool = True  # a Blender property
    ui: Mapping = field(default_factory=dict, hash=False)  # extra Blender property arguments: precision, subtype

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def values(self) -> tuple[str, ...]:
        return tuple(choice.value for choice in self.choices)

    def parse_choice(self, text: str) -> str:
        """A command-line value: a choice's value, or the value one of its aliases stands for."""
        for choice in self.choices:
            if text in choice.aliases:
                return choice.value
        return text

    def range_text(self) -> str:
        """The allowed range in words ("at least 2", "in (0, 180]"), or "" when there is none."""
        low = self.minimum if self.greater_than is None else self.greater_than
        high = self.maximum if self.less_than is None else self.less_than
        if low is not None and high is not None:
            opening = "(" if self.greater_than is not None else "["
            closing = ")" if self.less_than is not None else "]"
            return f"in {opening}{low:g}, {high:g}{closing}"
        if low is not None:
            if self.greater_than is not None:
                return f"> {low:g}"
            return f"at least {low:g}" if self.kind is int else f">= {low:g}"
        if high is not None:
            if self.less_than is not None:
                return f"< {high:g}"
            return f"at most {high:g}" if self.kind is int else f"<= {high:g}"
        return ""

    def problem(self, value) -> str | None:
        """Why ``value`` is not allowed (a message naming the option with ``OPTION_MARK``), or None."""
        if value is None or (self.kind in (bool, str) and not self.choices):
            return None
        value = plain(value)
        if self.choices:
            if self.open_choices or value in self.values:
                return None
            return f"{OPTION_MARK} must be one of {', '.join(self.values)}, got {value!r}"
        try:
            number = float(value)
        except (TypeError, ValueError):
            return f"{OPTION_MARK} must be a number, got {value!r}"
        inside = (
            math.isfinite(number)
            and (self.minimum is None or number >= self.minimum)
            and (self.maximum is None or number <= self.maximum)
            and (self.greater_than is None or number > self.greater_than)
            and (self.less_than is None or number < self.less_than)
        )
        if inside:
            return None
        unit = f" {self.unit}" if self.unit else ""
        wanted = self.range_text() or "a finite number"
        return f"{OPTION_MARK} must be {wanted}{unit}, got {value}"


def plain(value):
    """A numpy scalar as the Python number it holds, so that a message shows 11.5, not np.float64(11.5)."""
    return value.item() if getattr(value, "shape", None) == () and hasattr(value, "item") else value


class OptionError(ViewselError):
    """A bad value of one option. ``str()`` names it by its command-line flag; ``named()`` as another front end does.

    ``message`` says where the name goes with ``OPTION_MARK`` ("{option} must be at least 1, got 0").
    """

    def __init__(self, option: Option, message: str, path=None):
        self.option = option
        self.template = message
        super().__init__(message.replace(OPTION_MARK, option.flag if option.cli else option.label), path)

    def named(self, spell: Callable[[Option], str]) -> ViewselError:
        """The same error with the option called ``spell(option)``: its label in the panel, its name in Python."""
        return ViewselError(self.template.replace(OPTION_MARK, spell(self.option)), self.path)


def option(default, label: str, help: str, **description):
    """A field of an ``Options`` dataclass, described for every front end (see ``Option`` for the keywords)."""
    return field(default=default, metadata={_KEY: dict(label=label, help=help, **description)})


def _base_type(hint) -> type:
    """int for ``int | None``: the type a value has when it is not automatic."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        (hint,) = (arg for arg in typing.get_args(hint) if arg is not type(None))
    return hint


class Options:
    """Base of the option dataclasses: their ``option()`` fields are their description."""

    @classmethod
    @functools.cache
    def described(cls) -> tuple[Option, ...]:
        """The class's options, in field order (fields not made with ``option()`` are internal)."""
        hints = typing.get_type_hints(cls)
        return tuple(
            Option(name=f.name, kind=_base_type(hints[f.name]), default=f.default, **f.metadata[_KEY])
            for f in fields(cls)
            if _KEY in f.metadata
        )

    @classmethod
    def described_option(cls, name: str) -> Option:
        for described in cls.described():
            if described.name == name:
                return described
        raise KeyError(f"{cls.__name__} has no option {name!r}")

    @classmethod
    def from_options(cls, source, *, properties: bool = False):
        """The options from any object with attributes named like them: parsed arguments, a PropertyGroup.

        Options it lacks keep their defaults. ``properties``: the source holds Blender properties, which
        cannot hold None (an option's ``automatic`` value stands for it there) and keep floats in single
        precision (read back as the 7 significant digits they hold, so 0.001 stays 0.001).
        """
        values = {}
        for described in cls.described():
            if hasattr(source, described.name):
                value = getattr(source, described.name)
                if properties and described.automatic is not None and value == described.automatic:
                    value = None
                elif properties and described.kind is float:
                    value = float(f"{value:.7g}")
                values[described.name] = value
        return cls(**values)

    def check_values(self) -> None:
        """Refuse a value out of its option's range, or not one of its choices."""
        for described in self.described():
            problem = described.problem(getattr(self, described.name))
            if problem is not None:
                raise OptionError(described, problem)


def choices_of(values: Iterable[str], labels: Mapping[str, tuple[str, str]]) -> tuple[Choice, ...]:
    """Choices for ``values`` (a list the core keeps), with their (label, help) where ``labels`` has them."""
    return tuple(Choice(value, *labels.get(value, (value.title(), ""))) for value in values)
