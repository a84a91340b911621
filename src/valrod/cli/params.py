"""Parameter types and the command class: real numbers, whole numbers and twist angles as
written on a command line (valrod.io.numbers, imported when a value is read), options that take
one value (given once) or, named in ``many``, several (``--st 1.2 2 3``)."""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import click

_INTEGER = re.compile(r"[+-]?[0-9]+")


class Real(click.ParamType):
    """A real number (see parse_real)."""

    name = "number"

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        if isinstance(value, float):
            return value
        from valrod.io.numbers import parse_real

        try:
            return parse_real(str(value))
        except ValueError:
            self.fail(f"{value!r} is not a number (write e.g. 2, 1.5, 1e-10)", param, ctx)


class Count(click.ParamType):
    """A whole number in [lo, hi], written in decimal digits only (no 1_0, 1e3, 2.0)."""

    name = "integer"

    def __init__(self, lo: int, hi: int) -> None:
        self.lo, self.hi = lo, hi

    def convert(self, value: Any, param: Any, ctx: Any) -> int:
        if isinstance(value, int) and not isinstance(value, bool):
            n = value
        elif _INTEGER.fullmatch(str(value).strip()):
            n = int(str(value).strip())
        else:
            self.fail(f"{value!r} is not a whole number", param, ctx)
        if not self.lo <= n <= self.hi:
            self.fail(f"{n} is not in the range {self.lo}..{self.hi}", param, ctx)
        return n


REAL = Real()


class Angle(click.ParamType):
    """A twist angle in radians: a number, or a multiple of pi written as 4pi, -2.5pi, pi/2."""

    name = "angle"

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        if isinstance(value, float):
            return value
        from valrod.io.numbers import parse_angle

        try:
            return parse_angle(str(value))
        except ValueError:
            self.fail(f"{value!r} is not an angle (a number of radians, or e.g. 4pi, -2pi, pi/2)",
                      param, ctx)


ANGLE = Angle()


def _is_value(token: str) -> bool:
    """True if a command-line token is a value, not an option: it does not start with '-',
    or it is a negative number."""
    if not token.startswith("-"):
        return True
    from valrod.io.numbers import parse_real

    try:
        parse_real(token)
    except ValueError:
        return False
    return True


def is_sweep_value(token: str) -> bool:
    """A value of a sweep axis: also a negative angle (-2pi) or range (-1:1:0.5)."""
    return _is_value(token) or bool(re.match(r"-(\.?[0-9]|pi)", token))


def spread_values(args: list[str], many: tuple[str, ...],
                  is_value: Callable[[str], bool] | None = None) -> list[str]:
    """Rewrite ``--st 1.2 2 3`` as ``--st 1.2 --st 2 --st 3`` for the options in ``many``
    (click options take one value each); the values run up to the next option or ``--``."""
    is_value = is_value or _is_value
    out: list[str] = []
    i = 0
    while i < len(args):
        tok = args[i]
        if tok == "--":
            return out + args[i:]
        name = tok.split("=", 1)[0]
        out.append(tok)
        i += 1
        if name not in many:
            continue
        if "=" not in tok and i < len(args):  # the first value, whatever it looks like
            out.append(args[i])
            i += 1
        while i < len(args) and args[i] != "--" and is_value(args[i]):
            out += [name, args[i]]
            i += 1
    return out


def _refuse_repeats(order: list[click.Parameter], ctx: click.Context) -> None:
    """A usage error if an option that takes one value (or a flag) was given twice, as in
    ``solve --st 2 --st 3``: click would silently keep the last. Options that take several
    values (multiple) may repeat; --help and --version (eager) are left to click."""
    seen: set[str | None] = set()
    for param in order:
        if not isinstance(param, click.Option) or param.multiple or param.count or param.is_eager:
            continue
        if param.name in seen:
            spelled = "/".join(param.opts + param.secondary_opts)
            raise click.UsageError(f"{spelled} is given twice: give each option once", ctx)
        seen.add(param.name)


def _value_missing(cmd: click.Command, ctx: click.Context, args: list[str]) -> str | None:
    """'--st needs a value before --out' when an option that takes a value is followed by
    another of the command's options (click would take the option's name as the value)."""
    opts = [p for p in cmd.get_params(ctx) if isinstance(p, click.Option)]
    names = {n for p in opts for n in (*p.opts, *p.secondary_opts)}
    takes = {n for p in opts if not p.is_flag and not p.count for n in p.opts}
    for tok, nxt in zip(args, args[1:]):
        if tok == "--":
            break
        if tok in takes and nxt.split("=", 1)[0] in names:
            return f"{tok} needs a value before {nxt}"
    return None


class Command(click.Command):
    """A valrod command: the options named in ``many`` take one or more values, every
    other option exactly one and only once; a stray value is an error that says so, never
    an st."""

    def __init__(self, *args: Any, many: tuple[str, ...] = (),
                 is_value: Callable[[str], bool] | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.many = many
        self.is_value = is_value

    def make_parser(self, ctx: click.Context) -> Any:
        """click's parser, which also refuses an option given twice (``_refuse_repeats``)."""
        parser = super().make_parser(ctx)
        parse = parser.parse_args

        def parse_once(args: list[str]) -> Any:
            opts, rest, order = parse(args)
            _refuse_repeats(order, ctx)
            return opts, rest, order

        parser.parse_args = parse_once  # type: ignore[method-assign]  # click 8.1-8.4: one parser per call
        return parser

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        missing = _value_missing(self, ctx, list(args))
        if missing is not None:
            raise click.UsageError(missing, ctx)
        try:
            return super().parse_args(ctx, spread_values(list(args), self.many, self.is_value))
        except click.UsageError as exc:
            if exc.ctx is None:  # click's parser leaves some errors without their command
                exc.ctx = ctx
            found = re.search(r"unexpected extra arguments? \((.*)\)", exc.message)
            if found is None:
                raise
            extra = found.group(1)
            several = (f"; only {' and '.join(self.many)} take{'s' if len(self.many) == 1 else ''} "
                       f"several, as in {self.many[0]} A B C" if self.many else "")
            raise click.UsageError(f"unexpected value{'s' if ' ' in extra else ''} {extra}: every "
                                   f"option takes one value{several}", ctx) from None
