"""Parameters declared once: a settings dataclass (pydantic, a docstring per field, its limits in its type) gives
the validation, the ROS parameter descriptors of a node (:func:`config_specs` -> :class:`ParamSpec`) and the
command line's help; the nodes' own parameters are ParamSpecs (no rclpy here)."""
from __future__ import annotations

import argparse
import ast
import contextlib
import functools
import inspect
import io
import re
import sys
import textwrap
from dataclasses import dataclass, fields
from typing import Literal, get_args, get_origin

import annotated_types
import tyro
from pydantic import ConfigDict, TypeAdapter, ValidationError

SETTINGS = ConfigDict(use_attribute_docstrings=True, extra="forbid")
"""How every settings dataclass of the project validates: field docstrings as descriptions, unknown names refused."""


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default (its type is the parameter's type), description, limits."""

    name: str
    default: object
    description: str
    choices: tuple = ()
    min: float | None = None
    max: float | None = None
    read_only: bool = False
    group: str = ""
    """The heading ``--help`` lists it under (a group's parameters together, the groups in order)."""
    when: tuple[tuple[str, tuple], ...] = ()
    """``(parameter, values)`` pairs under which it matters, e.g. ``(("task", ("pick",)),)``: ``--help`` leaves it
    out when the command line sets one of those parameters to another value."""

    def check(self, value) -> str | None:
        """None when ``value`` is acceptable, else the reason it is refused."""
        expected = type(self.default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
            return f"{self.name} must be {expected.__name__}, got {type(value).__name__}"
        if self.choices and value not in self.choices:
            return f"{self.name} must be one of {list(self.choices)}, got {value!r}"
        if isinstance(value, float) and value != value:
            return f"{self.name} must not be NaN"
        if self.min is not None and value < self.min:
            return f"{self.name} must be >= {self.min}, got {value}"
        if self.max is not None and value > self.max:
            return f"{self.name} must be <= {self.max}, got {value}"
        return None


def matters(spec: ParamSpec, values: dict[str, str]) -> bool:
    """Whether ``spec`` matters with the parameters ``values`` (name -> text) that a command line sets."""
    return all(name not in values or values[name] in {str(v) for v in allowed} for name, allowed in spec.when)


def _spec_line(s: ParamSpec) -> str:
    limits = []
    if s.choices:
        limits.append("one of " + "|".join(str(c) for c in s.choices))
    if s.min is not None or s.max is not None:
        limits.append(f"range [{s.min if s.min is not None else '-inf'}, {s.max if s.max is not None else 'inf'}]")
    if s.read_only:
        limits.append("read-only")
    extra = f" ({'; '.join(limits)})" if limits else ""
    return f"    {s.name} ({type(s.default).__name__}, default {s.default!r}){extra}\n        {s.description}"


def help_text(specs: list[ParamSpec], values: dict[str, str] | None = None) -> str:
    """The ``--help`` listing of ``specs`` by group; with ``values`` (what the command line sets, e.g.
    ``{"task": "place"}``) only the parameters that matter then (:func:`matters`)."""
    groups, keys, left_out = by_group(specs, values or {})
    lines = ["ROS parameters (set with --ros-args -p name:=value):"]
    if left_out:
        chosen = ", ".join(f"{k}:={v}" for k, v in (values or {}).items() if k in keys)
        lines.append(f"  (those that matter with {chosen}; {left_out} others left out)")
    elif keys:
        lines.append(f"  (--help --ros-args -p NAME:=VALUE lists only those that matter then, for NAME one of "
                     f"{', '.join(keys)})")
    for group, members in groups.items():
        lines += [f"\n  {group}:" if group else ""] + [_spec_line(s) for s in members]
    return "\n".join(lines)


def by_group(specs: list[ParamSpec], values: dict[str, str]) -> tuple[dict[str, list[ParamSpec]], list[str], int]:
    """What a grouped ``--help`` lists: the specs that matter with ``values`` (:func:`matters`) by group, in order;
    the names whose values narrow the listing (those of the specs' ``when``); how many specs were left out."""
    shown = [s for s in specs if matters(s, values)]
    groups: dict[str, list[ParamSpec]] = {}
    for s in shown:
        groups.setdefault(s.group, []).append(s)
    return groups, sorted({name for s in specs for name, _ in s.when}), len(specs) - len(shown)


def attribute_docs(cls) -> dict[str, str]:
    """Field name -> the docstring written under it in the class body (for a plain dataclass, as tyro reads them)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    out = {}
    for field, doc in zip(body, body[1:]):
        if isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant):
            out[field.target.id] = " ".join(str(doc.value.value).split())
    return out


def flag_help(specs: list[ParamSpec], values: dict[str, str] | None = None, width: int = 118,
              metavars: dict[str, str] | None = None) -> str:
    """A command's ``--help`` listing of ``specs`` as ``--flag-name`` options, by group, each described by the first
    sentence of its text (the rest is in docs/training.md and the dataclass); with ``values`` (the flags that the
    command line sets, name -> text) only the options that matter then (:func:`matters`)."""
    groups, keys, left_out = by_group(specs, values or {})
    lines = []
    if left_out:
        chosen = ", ".join(f"--{k.replace('_', '-')} {v}" for k, v in (values or {}).items() if k in keys)
        lines.append(f"(the options that matter with {chosen}; {left_out} others left out)")
    elif keys:
        lines.append("(with --" + ", --".join(k.replace("_", "-") for k in keys) + " given, --help lists only the "
                     "options that matter then)")
    for group, members in groups.items():
        lines += ["", f"{group}:"] + [_flag_line(spec, width, (metavars or {}).get(spec.name)) for spec in members]
    return "\n".join(lines)


def _flag_line(s: ParamSpec, width: int, metavar: str | None = None) -> str:
    kind = "{" + ",".join(str(c) for c in s.choices) + "}" if s.choices else _metavar(s.default)
    kind = kind if metavar is None else metavar
    default = (" ".join(map(str, s.default)) if isinstance(s.default, tuple)
               else str(s.default).lower() if isinstance(s.default, bool) else s.default)
    head = f"  --{s.name.replace('_', '-')} {kind}".rstrip()
    text = f"{first_sentence(s.description.replace('``', ''))} (default: {default if default != '' else 'none'})"
    body = [" " * 30 + b for b in textwrap.wrap(text, width - 30)]
    if len(head) < 30:
        return "\n".join([head + body[0][len(head):]] + body[1:])
    return "\n".join([head] + body)


ABBREVIATIONS = ("eq", "e.g", "i.e", "fig", "vs", "etc", "cf")


def first_sentence(text: str) -> str:
    """``text`` up to the end of its first sentence: a full stop outside parentheses, followed by a space and a
    capital letter, that does not end an abbreviation (``eq. 3.8``, ``e.g.``)."""
    depth = 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == "." and depth == 0 and text[i + 1:i + 3][:1] == " " and text[i + 2:i + 3].isupper():
            word = text[:i].rsplit(" ", 1)[-1].lower()
            if word not in ABBREVIATIONS:
                return text[:i]
    return text.rstrip(".")


def _metavar(default) -> str:
    if isinstance(default, bool):
        return "{true,false}"
    if isinstance(default, tuple):
        return "INT [INT ...]"
    return {int: "INT", float: "FLOAT"}.get(type(default), "STR")


def set_parameters(ros_args: list[str]) -> dict[str, str]:
    """The ``-p name:=value`` (``--param``) settings of a ``--ros-args`` section, name -> value text."""
    out = {}
    for flag, arg in zip(ros_args, ros_args[1:]):
        if flag in ("-p", "--param") and ":=" in arg:
            name, value = arg.split(":=", 1)
            out[name] = value
    return out


def spin_spec(hot_path: str) -> ParamSpec:
    """The ``spin`` parameter of a node whose lockstep loop gains from cell_base.ros.fast_spin (bench/spin_speed.py)."""
    return ParamSpec("spin", "fast", f"fast: {hot_path} taken straight from one wait set (cell_base.ros.fast_spin; "
                     "bench/spin_speed.py measures the gain); rclpy: rclpy.spin, the SingleThreadedExecutor",
                     choices=("fast", "rclpy"), read_only=True)


def busy_wait_spec(waits_for: str) -> ParamSpec:
    """The ``busy_wait_us`` parameter of a node spun by cell_base.ros.fast_spin (FastSpinner's ``busy_wait``)."""
    return ParamSpec("busy_wait_us", 0, f"poll for {waits_for} this many microseconds before sleeping (latency for "
                     "CPU: keeps the core awake for a peer that answers fast; 0: sleep at once)",
                     min=0, max=100_000, read_only=True)


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's formatter that appends each option's default to its help, but not a default of None: such an
    option says in its own help what it falls back to (``--out``: a run directory named after the run)."""

    def _get_help_string(self, action):
        if action.default is None:
            return action.help
        return super()._get_help_string(action)


def settings(cls) -> tuple[str, ...]:
    """The field names of a settings dataclass, in declaration order."""
    return tuple(f.name for f in fields(cls))


def field_docs(cls) -> dict[str, str]:
    """Field name -> its docstring (pydantic's ``use_attribute_docstrings``), on one line."""
    return {name: " ".join((info.description or name).split()) for name, info in cls.__pydantic_fields__.items()}


def _limits(info) -> dict:
    """ParamSpec keywords (choices, min, max) from a pydantic field's type and constraints."""
    out = {}
    if get_origin(info.annotation) is Literal:
        out["choices"] = get_args(info.annotation)
    for m in info.metadata:
        if isinstance(m, annotated_types.Ge | annotated_types.Gt):
            out["min"] = m.ge if isinstance(m, annotated_types.Ge) else m.gt
        elif isinstance(m, annotated_types.Le | annotated_types.Lt):
            out["max"] = m.le if isinstance(m, annotated_types.Le) else m.lt
    return out


def config_specs(cls, note: str = "", groups: tuple = ()) -> list[ParamSpec]:
    """One ParamSpec per field of the settings dataclass ``cls``: its default, docstring (+ ``note``) and limits
    (a ``Literal``'s values as choices, ``ge``/``gt``/``le``/``lt`` as the range). The dataclass itself still
    judges a whole set of values (its rules across fields). ``groups``: ``(heading, when, field names)`` for
    ``--help`` (:attr:`ParamSpec.group`, :attr:`ParamSpec.when`), which then must name every field once; the
    specs come in the groups' order."""
    place = {name: (heading, when) for heading, when, names in groups for name in names}
    if groups and sorted(n for _, _, names in groups for n in names) != sorted(cls.__pydantic_fields__):
        raise ValueError(f"the help groups of {cls.__name__} must name each of its fields once")
    specs = []
    for name, info in cls.__pydantic_fields__.items():
        doc = " ".join((info.description or name).split())
        heading, when = place.get(name, ("", ()))
        specs.append(ParamSpec(name, info.default, doc + note, group=heading, when=when, **_limits(info)))
    order = {name: i for i, name in enumerate(n for _, _, names in groups for n in names)}
    return sorted(specs, key=lambda s: order.get(s.name, 0))


class SettingsError(ValueError):
    """A settings dataclass refused its values; the message is one line: ``field: what is wrong (got value)``."""


def one_line_errors(cls):
    """Class decorator for a pydantic settings dataclass: its constructor (and so ``dataclasses.replace``) raises
    :class:`SettingsError` with :func:`problem`'s one line instead of pydantic's multi-line report."""
    init = cls.__init__

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        try:
            init(self, *args, **kwargs)
        except ValidationError as exc:
            raise SettingsError(problem(exc)) from None

    cls.__init__ = __init__
    return cls


def problem(exc: ValidationError | ValueError) -> str:
    """One line for a rejected setting: ``field: what is wrong (got value)``; other errors as they read."""
    if not isinstance(exc, ValidationError):
        return str(exc)
    e = exc.errors()[0]
    where = ".".join(str(x) for x in e["loc"])
    msg = e["msg"].removeprefix("Value error, ")
    got = f" (got {e['input']!r})" if where and not isinstance(e.get("input"), dict) else ""
    return f"{where}: {msg}{got}" if where else msg


def field_problem(cls, name: str, value) -> str | None:
    """Why ``value`` cannot be field ``name`` of the settings dataclass ``cls`` (by that field's own declaration,
    alone), or None."""
    info = cls.__pydantic_fields__[name]
    try:
        TypeAdapter(info.rebuild_annotation()).validate_python(value)
    except ValidationError as exc:
        return problem(exc).removeprefix(": ")
    return None


_BOOL = tyro.constructors.PrimitiveConstructorSpec(
    nargs=1, metavar="BOOL", instance_from_str=lambda a: a[0].lower() in ("1", "true", "yes"),
    is_instance=lambda x: isinstance(x, bool), str_from_instance=lambda b: [str(b).lower()],
    choices=("true", "false", "1", "0", "yes", "no"))
_BOOLS = tyro.constructors.ConstructorRegistry()


@_BOOLS.primitive_rule
def _bool_rule(info):
    return _BOOL if info.type is bool else None


@contextlib.contextmanager
def cli_bools():
    """While active, tyro reads a bool setting as ROS and YAML write it: ``--normalize false`` (also 1/0, yes/no)."""
    with _BOOLS:
        yield


class CommandLineError(ValueError):
    """A command line that tyro or a settings dataclass refused; the message is one line."""


def parse_command(cls, argv: list[str], prog: str, description: str):
    """``tyro.cli(cls)`` for a command line built from settings dataclasses: bools read as ``true``/``false``,
    ``--help`` as tyro prints it (SystemExit 0), and any refusal (a bad value, an unknown flag, a setting its
    dataclass rejects) as a CommandLineError with one line, for the command to print and exit 2."""
    helping = any(a in ("-h", "--help") for a in argv)
    err = io.StringIO()
    try:
        with cli_bools(), contextlib.redirect_stderr(sys.stderr if helping else err):
            return tyro.cli(cls, args=argv, prog=prog, description=description, use_underscores=False)
    except ValueError as exc:
        raise CommandLineError(problem(exc)) from None
    except SystemExit as exc:
        if exc.code:
            raise CommandLineError(one_line(err.getvalue())) from None
        raise


def one_line(text: str) -> str:
    """tyro's boxed error message as one line (the box drawing and its title removed)."""
    text = re.sub(r"[\u2500-\u257f]+", " ", text)  # box drawing characters
    text = re.sub(r"\s+", " ", text).strip()
    return re.sub(r"^(Invalid choice|Parsing error|Unrecognized options|Required options)\s*", "", text)
