"""A command line built from a config dataclass: one flag per field, its docstring as the help.

Reading order: plumbing for `train_toy.py` (cleanrl's pattern: the config is the CLI's spec).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math


def field_docs(cls) -> dict[str, str]:
    """The docstring under each dataclass field."""
    docs, body = {}, ast.parse(inspect.getsource(cls)).body[0].body
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = nxt.value.value
    return docs


def parser_for(cls, description: str, more: dict[str, str] | None = None) -> argparse.ArgumentParser:
    """--field-name for every field of `cls` (bool: a switch; list[...]: one or more values);
    flags that are not given are absent from the parsed namespace, so defaults stay the class's.
    `more` adds a sentence to a field's help (e.g. the names it takes)."""
    parser = argparse.ArgumentParser(description=description, argument_default=argparse.SUPPRESS)
    docs, more = field_docs(cls), more or {}
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        value = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        doc = " ".join(docs.get(f.name, "").split())
        help_text = doc + (f" ({more[f.name]})" if f.name in more else "")
        if "(default" not in doc and value not in ("", False, []):
            help_text += f" (default: {value})"
        if f.type == "bool":
            parser.add_argument(flag, action="store_true", help=help_text)
        elif f.type.startswith("list"):
            item = {"list[int]": int, "list[float]": float, "list[str]": str}[f.type]
            parser.add_argument(flag, nargs="+", type=item, help=help_text)
        else:
            parser.add_argument(flag, type={"int": int, "float": float, "str": str}[f.type], help=help_text)
    return parser


def flag(name: str) -> str:
    """The command-line spelling of a config field."""
    return "--" + name.replace("_", "-")


def check_at_least(cfg, bounds: dict[str, float], strictly: bool = False) -> None:
    """ValueError naming the flag unless every field in `bounds` is finite and >= (or >) its bound."""
    for name, bound in bounds.items():
        value = getattr(cfg, name)
        if not (math.isfinite(value) and (value > bound if strictly else value >= bound)):
            kind = "an integer" if isinstance(value, int) else "a finite number"
            raise ValueError(f"{flag(name)}: expected {kind} {'>' if strictly else '>='} {bound}, got {value}")
